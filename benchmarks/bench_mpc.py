"""Receding-horizon re-solve time against the re-planning period, measured in one run.

Runs the MPC controller through WairHusky-v0 episodes at its default horizon and rate and prints
the median and 95th-percentile re-solve time, the period, and their ratio. Target: the median
re-solve takes at most half the period (so the controller could run in real time).

    python benchmarks/bench_mpc.py [--slope-deg 30] [--mu 0.35] [--episodes 2] [--edf-limits]

``--edf-limits`` plans with every EDF within its limit (``MPCConfig.edf_limits``) and drives
the per-EDF action mode.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from wair_gym.cli.flags import command_summary
from wair_gym.controllers.mpc import MPCConfig, MPCController
from wair_gym.envs.wair_husky import WairHuskyEnv


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--slope-deg", type=float, default=30.0)
    ap.add_argument("--mu", type=float, default=0.35)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--edf-limits", action="store_true",
                    help="plan within the EDF limits, per-EDF actions")
    args = ap.parse_args()
    cfg = replace(MPCConfig(), edf_limits=args.edf_limits)
    times: list[float] = []
    iters: list[int] = []
    failures = 0
    for ep in range(args.episodes):
        env = WairHuskyEnv(slope_deg=args.slope_deg, mu=args.mu,
                           action_mode="edf" if args.edf_limits else "wrench")
        obs, _ = env.reset(seed=ep)
        ctl = MPCController(cfg)
        ctl.reset(env)
        for _ in range(400):
            obs, _, term, trunc, info = env.step(ctl.act(obs, env))
            if term or trunc:
                break
        times += ctl.stats.solve_times_s
        iters += ctl.stats.iterations
        failures += ctl.stats.failures
        print(f"episode {ep}: {len(ctl.stats.solve_times_s)} re-solves, distance "
              f"{info['distance_along_slope_m']:.2f} m, fell {info['fell']}")
    t = np.asarray(times)
    med, p95 = float(np.median(t)), float(np.percentile(t, 95))
    print(f"horizon {cfg.horizon_s:g} s, {cfg.intervals_per_s:g} intervals/s, "
          f"re-plan period {cfg.replan_period_s:g} s, {len(t)} re-solves, {failures} failed, "
          f"median {int(np.median(iters))} iterations")
    print(f"{'median re-solve [s]':28s} {med:8.4f}")
    print(f"{'95th percentile [s]':28s} {p95:8.4f}")
    print(f"{'median / period':28s} {med / cfg.replan_period_s:8.2f}  (target <= 0.5)")
    print(f"{'p95 / period':28s} {p95 / cfg.replan_period_s:8.2f}")


if __name__ == "__main__":
    main()
