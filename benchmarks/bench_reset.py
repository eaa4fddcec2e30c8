"""Cost of a reset on the robust tasks against a nominal reset, and of the two ways a new ramp
reaches the scene (compiled anew, or the ground moved in place), side by side in one run.

On the robust tasks every episode draws its own slope (and, under ``robust3d``, the ramp's yaw),
so every reset meets a new ramp. Two tasks: the sagittal ``WairHusky-v1`` under
``domain_randomization="robust"`` and the 3-D ``WairHusky3D-v3`` under ``"robust3d"``; each
against the same id's nominal reset (the same ramp every episode: no scene work).

Where this checkout has ``wair_gym.envs.wair_husky.MOVE_GROUND_IN_PLACE``, the robust resets run
both ways in every round, the switch flipped between them: ``compile`` (the whole scene compiled
for the new ramp and everything tied to the model rebuilt) and ``in place`` (the ground geoms of
the env's own model replaced, the same model to the bit); on a checkout without the switch,
``compile`` only. Both ways draw the same episodes from the same seeds; the run checks that their
observations are identical.

Each round measures, for each task: ``--resets`` nominal resets, then ``--resets`` robust resets
each way (the order of the ways alternating between rounds), then ``--episodes`` whole robust
episodes with zero actions each way (reset and steps until the episode ends or its time limit).
The machine is shared and noisy: the figures are medians over rounds, and each ratio is the
median of the rounds' ratios.

    python benchmarks/bench_reset.py [--rounds 5] [--resets 20] [--episodes 20] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import gymnasium as gym
import numpy as np

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli.flags import command_summary
from wair_gym.envs import wair_husky
from wair_gym.runs.atomic import atomic_write_report_json

TASKS: tuple[tuple[str, str], ...] = (("WairHusky-v1", "robust"), ("WairHusky3D-v3", "robust3d"))
"""(env id, robust task) pairs measured."""
SWITCH = "MOVE_GROUND_IN_PLACE"
"""The module-level switch of :mod:`wair_gym.envs.wair_husky` that picks the way."""
WAYS: dict[str, bool] = {"compile": False, "in place": True}
"""The two ways a new ramp reaches the scene, by the switch's value."""


def available_ways() -> list[str]:
    """The ways this checkout has (``compile`` only where the switch does not exist)."""
    return list(WAYS) if hasattr(wair_husky, SWITCH) else ["compile"]


@contextmanager
def way(name: str) -> Iterator[None]:
    """Run the block with the switch set for ``name`` (untouched where it does not exist)."""
    if not hasattr(wair_husky, SWITCH):
        yield
        return
    before = getattr(wair_husky, SWITCH)
    setattr(wair_husky, SWITCH, WAYS[name])
    try:
        yield
    finally:
        setattr(wair_husky, SWITCH, before)


def time_resets(env: gym.Env, seed: int, n: int) -> tuple[float, list[np.ndarray]]:
    """Mean ms per reset over ``n`` resets after one seeded with ``seed`` (untimed), and their
    observations."""
    env.reset(seed=seed)
    obs, elapsed = [], 0.0
    for _ in range(n):
        t0 = time.perf_counter()
        o, _ = env.reset()
        elapsed += time.perf_counter() - t0
        obs.append(o)
    return 1e3 * elapsed / n, obs


def time_episodes(env: gym.Env, seed: int, n: int) -> tuple[float, int, list[np.ndarray]]:
    """Seconds for ``n`` whole episodes with zero actions (the first reset seeded with
    ``seed``), their total steps and every episode's last observation."""
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    steps, last = 0, []
    t0 = time.perf_counter()
    for k in range(n):
        obs, _ = env.reset(seed=seed if k == 0 else None)
        done = False
        while not done:
            obs, _, term, trunc, _ = env.step(zero)
            done = term or trunc
            steps += 1
        last.append(obs)
    return time.perf_counter() - t0, steps, last


def _warm_up(env: gym.Env) -> None:
    """Load the compiled kernels and fill the caches before anything is timed."""
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        env.reset()


def _same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--resets", type=int, default=20, help="resets per measurement")
    ap.add_argument("--episodes", type=int, default=20, help="whole episodes per measurement (0: none)")
    ap.add_argument("--out", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()
    if args.rounds < 1 or args.resets < 1 or args.episodes < 0:
        raise SystemExit(
            f"--rounds and --resets must be positive and --episodes at least 0, got "
            f"{args.rounds}, {args.resets}, {args.episodes}"
        )
    ways = available_ways()
    envs = {}
    for env_id, task in TASKS:
        envs[env_id] = (gym.make(env_id), gym.make(env_id, domain_randomization=task))
        for env in envs[env_id]:
            for name in ways:
                with way(name):
                    _warm_up(env)
    reset_ms: dict[str, dict[str, list[float]]] = {
        env_id: {k: [] for k in ("nominal", *ways)} for env_id, _ in TASKS
    }
    episode_s: dict[str, dict[str, list[float]]] = {env_id: {k: [] for k in ways} for env_id, _ in TASKS}
    episode_steps: dict[str, int] = {}
    identical = True
    for r in range(args.rounds):
        order = ways if r % 2 == 0 else ways[::-1]
        seed = 1000 * (r + 1)
        for env_id, _ in TASKS:
            nominal, robust = envs[env_id]
            reset_ms[env_id]["nominal"].append(time_resets(nominal, seed, args.resets)[0])
            seen = []
            for name in order:
                with way(name):
                    ms, obs = time_resets(robust, seed, args.resets)
                reset_ms[env_id][name].append(ms)
                seen.append(obs)
            identical &= _same(seen[0], seen[-1])
            if args.episodes:
                seen = []
                for name in order:
                    with way(name):
                        s, steps, last = time_episodes(robust, seed, args.episodes)
                    episode_s[env_id][name].append(s)
                    episode_steps[env_id] = steps
                    seen.append(last)
                identical &= _same(seen[0], seen[-1])

    med = lambda xs: float(np.median(xs))  # noqa: E731
    ratio = lambda a, b: med(np.array(a) / np.array(b))  # noqa: E731
    print(f"{args.rounds} rounds of {args.resets} resets per task and way"
          + (f", {args.episodes} zero-action robust episodes per task and way" if args.episodes else ""))
    report: dict[str, Any] = {"rounds": args.rounds, "resets": args.resets,
                              "episodes": args.episodes, "ways": ways, "tasks": {}}
    head = "".join(f"{'robust, ' + w:>20s}" for w in ways)
    print(f"{'reset, ms (median)':28s}{'nominal':>10s}{head}")
    for env_id, task in TASKS:
        ms = reset_ms[env_id]
        print(f"{env_id + ' ' + task:28s}{med(ms['nominal']):10.2f}"
              + "".join(f"{med(ms[w]):20.2f}" for w in ways))
        entry: dict[str, Any] = {
            "task": task, "reset_ms": {k: med(v) for k, v in ms.items()},
            "reset_ms_rounds": ms,
            "robust_over_nominal": {w: ratio(ms[w], ms["nominal"]) for w in ways},
        }
        if args.episodes:
            entry["episode_s"] = {w: med(episode_s[env_id][w]) for w in ways}
            entry["episode_steps"] = episode_steps[env_id]
        if len(ways) == 2:
            entry["reset_compile_over_in_place"] = ratio(ms["compile"], ms["in place"])
            if args.episodes:
                entry["episodes_compile_over_in_place"] = ratio(
                    episode_s[env_id]["compile"], episode_s[env_id]["in place"]
                )
        report["tasks"][env_id] = entry
    print()
    for env_id, task in TASKS:
        e = report["tasks"][env_id]
        over = ", ".join(f"{w} {v:.1f}x" for w, v in e["robust_over_nominal"].items())
        print(f"{env_id + ' ' + task:28s} robust / nominal reset: {over}")
        if len(ways) == 2:
            print(f"{'':28s} reset compile / in place: {e['reset_compile_over_in_place']:.2f}x")
        if args.episodes:
            times = ", ".join(f"{w} {v:.2f} s" for w, v in e["episode_s"].items())
            line = f"{'':28s} {args.episodes} episodes ({e['episode_steps']} steps): {times}"
            if len(ways) == 2:
                line += f"; compile / in place {e['episodes_compile_over_in_place']:.3f}x"
            print(line)
    if len(ways) == 2:
        print(f"observations of the two ways identical: {'yes' if identical else 'NO'}")
        report["identical"] = identical
    else:
        print(f"(this checkout has no wair_husky.{SWITCH}: the compile way only)")
    if args.out:
        atomic_write_report_json(args.out, report)
        print(f"wrote {args.out}")
    if not identical:
        raise SystemExit("the two ways gave different observations")


if __name__ == "__main__":
    main()
