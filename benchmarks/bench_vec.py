"""The batched vector env and PPO training against one WairHusky-v0 env, side by side in one run.

Prints, as steps per second and as ratios to the single env measured in the same round:

* one ``gymnasium.make("WairHusky-v0")`` env stepping alone, zero and random actions;
* bare ``mj_step`` replaying the single env's own episodes (the same physics, contacts
  included; no controller, rewards or observation): the single env's ratio to it (target >= 0.8);
* the native vector env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
  at N = 1, 2, 8, 32, 64, 128 robots, zero and random actions (target: N >= 8 at least 1.7x),
  and at N = 64 on the robust task, resets included (every episode there is a new ramp, so a
  reset moves the scene's ground and builds a gait);
  at N = 32 also stepping through the bindings instead of MuJoCo's C step from compiled code,
  which is what the native step's private-attribute access buys;
* PPO training throughput with ``wair-train``'s defaults (the batched env, checkpoints and the
  seeded evaluation every ``eval_every_steps``; env steps per second, updates included), the
  same without any evaluation (PPO's own loop; target at least 1.2x), with evaluations every
  10,000 steps (the previous default), and the previous defaults (one env in SB3's
  DummyVecEnv, rollouts of 1024, minibatches of 64, 10 epochs). A PPO measurement runs
  ``--ppo-steps`` steps (50 rollouts by default: evaluations at about 25,000, 50,000 and
  75,000 steps and at the end, about as often as in a whole 200,000-step default run);
* PPO's speed also against one env of the task it trains on (``wair-train``'s env at its
  defaults, 30 degrees, random actions, the resets that PPO's steps include timed too).

Each round measures everything once, in this order; the figures are medians over rounds.

    python benchmarks/bench_vec.py [--rounds 3] [--steps 3000] [--ppo-steps 102400]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_env import _record, _time_env, _warm_up, bare_rate

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli.flags import command_summary
from wair_gym.training.config import TrainConfig

SLOPE_DEG = 10.0
"""The trot walks episodes out on 10 degrees with zero thrust (on 30 it falls within a second)."""
VECTOR_SIZES = (1, 2, 8, 32, 64, 128)
ACTION_SCALE = 0.3
"""Random actions are uniform in [-0.3, 0.3] (about 5 N of thrust per axis), resampled per step."""


def _actions(kind: str, shape: tuple[int, ...], rng: np.random.Generator) -> Callable[[], np.ndarray]:
    zero = np.zeros(shape, dtype=np.float32)
    if kind == "zero":
        return lambda: zero
    return lambda: rng.uniform(-ACTION_SCALE, ACTION_SCALE, shape).astype(np.float32)


def single_rate(kind: str, steps: int, training_task: bool = False) -> float:
    """Steps per second of one env; ``training_task``: ``wair-train``'s env at its defaults (the
    headline's 30 degrees, where random thrust falls within a few seconds) with the resets timed
    too, as PPO's steps include them; otherwise ``WairHusky-v0`` on 10 degrees, steps only."""
    if training_task:
        env = gym.make(TrainConfig.env_id)
    else:
        env = gym.make("WairHusky-v0", slope_deg=SLOPE_DEG)
    next_action = _actions(kind, env.action_space.shape, np.random.default_rng(0))
    _warm_up(env, np.zeros(env.action_space.shape, dtype=np.float32))
    env.reset(seed=1)
    elapsed = 0.0
    for _ in range(steps):
        a = next_action()
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        ended = term or trunc
        if ended and training_task:
            env.reset()
        elapsed += time.perf_counter() - t0
        if ended and not training_task:
            env.reset()
    env.close()
    return steps / elapsed


def vector_rate(n: int, kind: str, steps: int, native: bool = True, robust: bool = False) -> float:
    """Steps per second of the native vector env; ``robust``: on the robust task, robots reset
    as their episodes end (``SameStep``, as in training), so each reset's new ramp is built."""
    task = (
        {"domain_randomization": "robust", "autoreset_mode": "SameStep"}
        if robust else {"slope_deg": SLOPE_DEG}
    )
    venv = gym.make_vec("WairHusky-v0", num_envs=n, vectorization_mode="vector_entry_point", **task)
    venv.unwrapped.batch.native = native and venv.unwrapped.batch.native
    next_action = _actions(kind, venv.action_space.shape, np.random.default_rng(0))
    venv.reset(seed=1)
    for _ in range(max(2, 400 // n)):  # warm-up: kernels loaded, threads started
        venv.step(next_action())
    calls = max(4, steps // n)
    elapsed = 0.0
    for _ in range(calls):
        a = next_action()
        t0 = time.perf_counter()
        venv.step(a)
        elapsed += time.perf_counter() - t0
    venv.close()
    return calls * n / elapsed


def ppo_rate(total_steps: int, previous_defaults: bool, eval_every_steps: int | None = None) -> float:
    """Env steps per second of ``wair-train``'s PPO loop: checkpoints and the seeded evaluation
    callback, every ``eval_every_steps`` (none: the default's; 0: no evaluations)."""
    import torch as th

    from wair_gym.training.config import PPOConfig, TrainConfig
    from wair_gym.training.envs import frozen_normalizer, make_vec_env, observation_stats
    from wair_gym.training.monitoring import EpisodeMetricsCallback, Evaluator, SeededEvalCallback
    from wair_gym.training.ppo import build_ppo, finetune

    th.set_num_threads(TrainConfig().torch_threads)
    ppo = PPOConfig()
    if previous_defaults:
        ppo = dataclasses.replace(
            ppo, n_envs=1, n_steps=1024, batch_size=64, n_epochs=10, vec_env="dummy"
        )
    # Observation statistics from a short rollout stand in for the expert dataset's.
    env = gym.make("WairHusky-v1")
    obs = [env.reset(seed=0)[0]]
    for _ in range(200):
        obs.append(env.step(env.action_space.sample())[0])
    env.close()
    stats = observation_stats(np.array(obs), 1e-3)
    ppo = dataclasses.replace(ppo, total_timesteps=total_steps, progress_every_steps=0)
    if eval_every_steps is not None:
        ppo = dataclasses.replace(ppo, eval_every_steps=eval_every_steps)
    with tempfile.TemporaryDirectory() as run_dir:
        config = TrainConfig(out_dir=run_dir, ppo=ppo)
        venv = frozen_normalizer(make_vec_env(config.env_id, {}, ppo.n_envs, ppo.vec_env), stats, ppo.gamma)
        model = build_ppo(venv, ppo, seed=0)
        # What wair-train runs during PPO: the seeded evaluations and the episode metrics (the
        # reference controllers are evaluated once before PPO and are not part of its loop).
        evaluator = Evaluator(config.env_id, {}, ppo.eval_episodes, 1_000_003)
        monitors: list = [EpisodeMetricsCallback()]
        if ppo.eval_every_steps:
            monitors.insert(0, SeededEvalCallback(evaluator, venv, ppo.eval_every_steps))
        t0 = time.perf_counter()
        finetune(model, venv, config, run_dir, monitors)
        elapsed = time.perf_counter() - t0
        venv.close()
        evaluator.close()
    return total_steps / elapsed


def _med(values: list[float]) -> float:
    return float(np.median(values))


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=3000, help="env steps per measurement")
    ap.add_argument("--ppo-steps", type=int, default=102400, help="PPO env steps per measurement")
    args = ap.parse_args()
    for name in ("rounds", "steps", "ppo_steps"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")

    env = gym.make("WairHusky-v0", slope_deg=SLOPE_DEG)
    _warm_up(env, np.zeros(env.action_space.shape, dtype=np.float32))
    episodes = _record(env, args.steps, first_seed=100)
    rows: dict[str, list[float]] = {}
    ratios: dict[str, list[float]] = {}

    def put(key: str, rate: float, ref: float | None) -> None:
        rows.setdefault(key, []).append(rate)
        if ref is not None:
            ratios.setdefault(key, []).append(rate / ref)

    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        env_rate, _ = _time_env(env, episodes)
        bare, worst = bare_rate(env, episodes)
        put("single env, zero action (replayed episodes)", env_rate, None)
        put("bare mj_step, same physics", bare, None)
        ratios.setdefault("single / bare", []).append(env_rate / bare)
        single = {kind: single_rate(kind, args.steps) for kind in ("zero", "random")}
        for kind, rate in single.items():
            put(f"single env, {kind} actions", rate, None)
        task = single_rate("random", args.steps, training_task=True)
        put("single env, training task, resets timed", task, None)
        for n in VECTOR_SIZES:
            for kind in ("zero", "random"):
                put(f"vector env N={n:<3d} {kind}", vector_rate(n, kind, args.steps), single[kind])
        put("vector env N=32  zero, bindings step", vector_rate(32, "zero", args.steps, native=False),
            single["zero"])
        put("vector env N=64  random, robust task", vector_rate(64, "random", 4 * args.steps, robust=True),
            single["random"])
        put("PPO, wair-train defaults", ppo_rate(args.ppo_steps, False), single["random"])
        ppo_default = rows["PPO, wair-train defaults"][-1]
        ratios.setdefault("PPO / training-task env", []).append(ppo_default / task)
        put("PPO, defaults, evaluations every 10,000",
            ppo_rate(args.ppo_steps, False, eval_every_steps=10_000), single["random"])
        put("PPO, defaults without evaluations", ppo_rate(args.ppo_steps, False, eval_every_steps=0),
            single["random"])
        put("PPO, previous defaults", ppo_rate(args.ppo_steps // 4, True), single["random"])

    print(f"WairHusky-v0, {SLOPE_DEG:g} deg; {args.rounds} rounds, medians (steps/s; ratio to the "
          "single env of the same round and action kind; PPO against random actions)")
    for key, values in rows.items():
        ratio = f"{_med(ratios[key]):6.2f}x" if key in ratios else ""
        print(f"  {key:42s} {_med(values):9.0f}  {ratio}")
    print(f"  {'single env / bare mj_step (target >= 0.8)':42s} {_med(ratios['single / bare']):9.2f}"
          f"   (replay end-state difference {worst:.1e})")
    n8 = min(_med(ratios[f'vector env N={n:<3d} zero']) for n in VECTOR_SIZES if n >= 8)
    print(f"  {'vector env N >= 8, worst (target >= 1.7x)':42s} {n8:9.2f}x")
    native = _med(rows["vector env N=32  zero"]) / _med(rows["vector env N=32  zero, bindings step"])
    print(f"  {'native step over bindings step at N=32':42s} {native:9.2f}x  (kept if >= 1.10)")
    # An evaluation's episodes are env steps that train nothing: PPO's own loop is the target's
    # measure, and what the default evaluations cost is printed beside it.
    no_eval = _med(ratios["PPO, defaults without evaluations"])
    print(f"  {'PPO loop, no evaluations (target >= 1.2x)':42s} {no_eval:9.2f}x")
    print(f"  {'PPO defaults, evaluations included':42s} {_med(ratios['PPO, wair-train defaults']):9.2f}x")
    same_task = _med(ratios["PPO / training-task env"])
    print(f"  {'PPO defaults / one env of the same task':42s} {same_task:9.2f}x")


if __name__ == "__main__":
    main()
