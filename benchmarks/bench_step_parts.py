"""Where one WairHusky-v0 step's time goes, against bare ``mj_step``, side by side in one run.

On the single env's own replayed episodes (as ``bench_env.py`` and ``bench_vec.py``: 10 degrees,
zero thrust, the same start states), each round measures, in this order:

* the env's step, split by timing its two compiled calls inside it (``StepBatch.run``: trot,
  thrusters, physics, contacts and observation; ``StepBatch.finish``: the reward terms) and
  taking the rest as Python;
* the two compiled calls alone, driven step by step without the env's Python (only they are
  timed): the env's rate if it had no Python at all;
* the env's Python alone: its steps with both compiled calls replaced by no-ops, back to back
  and then with an untimed ``mj_step`` of another MjData between two steps (what the Python
  costs after the physics has had the CPU's caches, as in a real step);
* bare ``mj_step`` replaying the same episodes.

The ratios to bare are the single-env target's measure (at least 0.8).

    python benchmarks/bench_step_parts.py [--rounds 5] [--steps 3000]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_env import Episode, _record, _time_env, _warm_up, bare_rate, physics_state

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli.flags import command_summary

SLOPE_DEG = 10.0


class _Timed:
    """A callable that runs ``fn`` and adds its wall time to ``total_s``."""

    def __init__(self, fn: Any) -> None:
        self.fn, self.total_s = fn, 0.0

    def __call__(self, lo: int, hi: int) -> None:
        t0 = time.perf_counter()
        self.fn(lo, hi)
        self.total_s += time.perf_counter() - t0


def split_step(env: gym.Env, episodes: list[Episode]) -> tuple[float, float, float]:
    """(step, compiled step, reward terms) in us per step, the compiled calls timed inside the
    env's own steps."""
    batch = env.unwrapped._batch
    run, finish = _Timed(batch.run), _Timed(batch.finish)
    batch.run, batch.finish = run, finish
    try:
        rate, _ = _time_env(env, episodes)
    finally:
        del batch.run, batch.finish  # the class's methods again
    steps = sum(len(ctrls) for _, _, ctrls, _, _ in episodes)
    return 1e6 / rate, 1e6 * run.total_s / steps, 1e6 * finish.total_s / steps


def compiled_alone(env: gym.Env, episodes: list[Episode]) -> tuple[float, float]:
    """us per step of the two compiled calls driven without the env's Python (each step's
    inputs written and its outputs taken in untimed), and the largest difference of the final
    states from the episodes' (0: these are the env's own steps)."""
    base = env.unwrapped
    batch, row = base._batch, base._row
    zero = np.zeros(env.action_space.shape)
    steps, elapsed, worst = 0, 0.0, 0.0
    for seed, _, ctrls, _, final in episodes:
        env.reset(seed=seed)
        for _ in range(len(ctrls)):
            batch.action[row], batch.active[row] = zero, True
            batch.time_s[row], batch.distance_m[row] = base.time_s, base._distance_now_m
            t0 = time.perf_counter()
            batch.run(row, row + 1)
            batch.finish(row, row + 1)
            elapsed += time.perf_counter() - t0
            base._advance(int(batch.status[row]), float(batch.slip_m[row]), batch.obs[row],
                          float(batch.distance_after_m[row]))
        steps += len(ctrls)
        end = physics_state(base.model, base.data)
        worst = max(worst, float(np.max(np.abs(end - final))))
    return 1e6 * elapsed / steps, worst


def python_alone(env: gym.Env, steps: int, physics_between: bool = False) -> float:
    """us per step of the env's Python with both compiled calls replaced by no-ops (the state
    does not move, so no episode ends); ``physics_between``: an untimed ``mj_step`` of another
    MjData of the same model (a control step's worth) before each step."""
    base = env.unwrapped
    batch = base._batch
    other = mujoco.MjData(base.model)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    env.reset(seed=0)
    env.step(zero)
    mujoco.mj_setState(base.model, other, physics_state(base.model, base.data),
                      mujoco.mjtState.mjSTATE_INTEGRATION)
    batch.run = batch.finish = lambda lo, hi: None
    elapsed = 0.0
    try:
        for _ in range(steps):
            if physics_between:
                mujoco.mj_step(base.model, other, nstep=base.frame_skip)
            t0 = time.perf_counter()
            env.step(zero)
            elapsed += time.perf_counter() - t0
    finally:
        del batch.run, batch.finish
    return 1e6 * elapsed / steps



def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3000, help="replayed env steps per measurement")
    args = ap.parse_args()
    for name in ("rounds", "steps"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} must be a positive integer, got {getattr(args, name)}")

    env = gym.make("WairHusky-v0", slope_deg=SLOPE_DEG)
    _warm_up(env, np.zeros(env.action_space.shape, dtype=np.float32))
    episodes = _record(env, args.steps, first_seed=100)
    print(f"WairHusky-v0, {SLOPE_DEG:g} deg, {args.steps} replayed steps a measurement (us per step)")
    print(f"  {'round':5s} {'step':>7s} {'compiled':>9s} {'rewards':>8s} {'Python':>7s} "
          f"{'Python alone':>13s} {'after mj_step':>14s} {'compiled alone':>15s} {'bare':>7s} "
          f"{'step/bare':>10s} {'compiled alone/bare':>20s}")
    worst = 0.0
    for r in range(args.rounds):
        step_us, compiled_us, rewards_us = split_step(env, episodes)
        alone_us, diff = compiled_alone(env, episodes)
        python_us = python_alone(env, args.steps)
        python_after_us = python_alone(env, args.steps, physics_between=True)
        bare, _ = bare_rate(env, episodes)
        bare_us = 1e6 / bare
        worst = max(worst, diff)
        print(f"  {r + 1:5d} {step_us:7.1f} {compiled_us:9.1f} {rewards_us:8.1f} "
              f"{step_us - compiled_us - rewards_us:7.1f} {python_us:13.1f} {python_after_us:14.1f} "
              f"{alone_us:15.1f} {bare_us:7.1f} {bare_us / step_us:10.2f} "
              f"{bare_us / alone_us:20.2f}", flush=True)
    print(f"  (compiled alone replays the episodes to a final-state difference of {worst:.1e}; "
          "target: step/bare at least 0.8)")
    env.close()


if __name__ == "__main__":
    main()
