"""Behaviour-cloning throughput: transitions per second for 1 torch thread against all cores.

    python benchmarks/bench_bc.py [--epochs 20] [--episodes 20]

Clones the Pendulum-v1 expert onto PPO's default-size policy (two 64-unit layers per head) and
prints the transitions/s of each thread count and their ratio in one run, so the numbers compare
on the same machine under the same load. ``TrainConfig.torch_threads`` defaults to 1: for
networks this small a second thread buys little on an idle machine and costs a lot when another
process competes for the cores, since the threads then wait for each other at every small
operation.
"""

from __future__ import annotations

import argparse
import time

import torch as th

from wair_gym.cli.flags import command_summary
from wair_gym.training.bc import behaviour_clone
from wair_gym.training.config import BCConfig, PPOConfig
from wair_gym.training.envs import frozen_normalizer, make_vec_env, observation_stats
from wair_gym.training.pendulum_expert import PENDULUM_ID, record_pendulum_dataset
from wair_gym.training.ppo import build_ppo


def transitions_per_s(threads: int, epochs: int, episodes: int, repeats: int) -> float:
    th.set_num_threads(threads)
    dataset = record_pendulum_dataset(episodes, seed=0, action_noise_std=0.2)
    config = BCConfig(epochs=epochs, batch_size=128, learning_rate=3e-3)
    best = float("inf")
    for _ in range(repeats):
        venv = make_vec_env(PENDULUM_ID, {}, 1)
        normalizer = frozen_normalizer(venv, observation_stats(dataset.observations, 1e-3), 0.99)
        model = build_ppo(normalizer, PPOConfig(n_steps=64, batch_size=64), seed=0)
        t0 = time.perf_counter()
        result = behaviour_clone(model, normalizer, dataset, config, gamma=0.99, seed=0)
        # Best of several: the least disturbed by other load on the machine.
        best = min(best, time.perf_counter() - t0)
        venv.close()
    return result.n_train * epochs / best


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    n_all = th.get_num_threads()
    one = transitions_per_s(1, args.epochs, args.episodes, args.repeats)
    many = transitions_per_s(n_all, args.epochs, args.episodes, args.repeats)
    print(f"BC, 1 torch thread:   {one:10.0f} transitions/s")
    print(f"BC, {n_all} torch threads: {many:10.0f} transitions/s")
    print(f"ratio {n_all} threads / 1 thread: {many / one:.2f}")


if __name__ == "__main__":
    main()
