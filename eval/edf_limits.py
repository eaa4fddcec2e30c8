"""The planners when the EDFs saturate: weaker fans (lower thrust-to-weight) on the headline ramp,
each controller through the wrench action (least-norm split, each EDF cut to its limit), through
per-EDF actions (the within-limits allocation of the same plan) and through per-EDF actions of a
plan that keeps every EDF within its limit (``edf_limits``).

    python eval/edf_limits.py --out results/edf_limits --episodes 5

writes ``DIR/<case>/metrics.json`` (per variant: every metric's mean, std, min and max),
``DIR/<case>/episodes.json`` and the case's settings ``DIR/<case>/config.json``, and prints one
line per variant.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from wair_gym.cli.flags import command_summary
from wair_gym.controllers.base import Controller
from wair_gym.controllers.collocation import CollocationController
from wair_gym.controllers.mpc import MPCConfig, MPCController
from wair_gym.evaluation.runner import run_episodes
from wair_gym.runs.atomic import atomic_write_json

VARIANTS: dict[str, tuple[str, bool]] = {
    "wrench": ("WairHusky-v1", False),
    "edf": ("WairHuskyEDF-v1", False),
    "edf+limited_plan": ("WairHuskyEDF-v1", True),
}
"""Variant name -> (environment id, plan with the EDF limits)."""

SHOWN = ("success_rate", "distance_along_slope_m", "falls", "thrust_energy",
         "edf_peak_command_frac", "thrust_saturation_frac", "foot_slip_m")


def controller(name: str, edf_limits: bool) -> Controller:
    if name == "collocation":
        return CollocationController(edf_limits=edf_limits)
    return MPCController(replace(MPCConfig(), edf_limits=edf_limits))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--out", default="results/edf_limits")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--thrust-to-weight", type=float, nargs="+", default=[0.3, 0.25],
                    help="EDF thrust-to-weight ratios to run (the default robot has 1.0)")
    ap.add_argument("--controller", nargs="+", default=["collocation", "mpc"],
                    choices=("collocation", "mpc"))
    ap.add_argument("--slope-deg", type=float, default=30.0)
    ap.add_argument("--mu", type=float, default=0.35)
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes must be at least 1, got {args.episodes}")
    for ttw in args.thrust_to_weight:
        if not 0.0 < ttw <= 10.0:
            ap.error(f"--thrust-to-weight must be in (0, 10], got {ttw}")
    out = Path(args.out)
    for ttw in args.thrust_to_weight:
        case = f"thrust_to_weight_{ttw:g}"
        kwargs = {"slope_deg": args.slope_deg, "mu": args.mu, "thrust_to_weight": ttw}
        summaries, episodes = {}, {}
        print(f"== {case}", flush=True)
        for name in args.controller:
            for variant, (env_id, limited) in VARIANTS.items():
                key = f"{name}/{variant}"
                try:
                    r = run_episodes(controller(name, limited), env_id, kwargs, args.episodes,
                                     args.seed, progress=False)
                except (ValueError, RuntimeError) as exc:  # a refused or failed plan
                    print(f"{key:28s} no plan: {exc}", flush=True)
                    summaries[key] = {"error": str(exc)}
                    continue
                summaries[key], episodes[key] = r.summary, r.episodes
                print(f"{key:28s} " + "  ".join(
                    f"{m} {r.summary[m]['mean']:.3f}" for m in SHOWN), flush=True)
        atomic_write_json(out / case / "config.json", {**vars(args), "thrust_to_weight": ttw})
        atomic_write_json(out / case / "metrics.json", summaries)
        atomic_write_json(out / case / "episodes.json", episodes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
