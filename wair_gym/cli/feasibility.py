"""``wair-feasibility``: the feasibility map over slope x friction.

    wair-feasibility --out results/feasibility [--slope-steps 7 --mu-steps 5 --episodes 1]
                     [--thrust-to-weight 0.3] [--policy RUN --policy-kind final] [--no-mujoco]

writes ``OUT/cells/<hash>.json`` (one per cell, as it is done), ``OUT/feasibility.json`` (the
settings, the counts and every cell), ``OUT/cells.csv`` and ``OUT/feasibility.png``. A rerun
reuses the cells of the same settings and computes the others; SIGINT or SIGTERM stops after
the current cell (exit status 128 + the signal's number) and the same command continues the map.
Bad flags exit with status 2. The default grid has 35 cells, with one episode of the trot, the
collocation plan and the MPC in each.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wair_gym.cli.flags import Flags, add_flag, add_overwrite_flag, command_summary, fail
from wair_gym.controllers.base import Controller
from wair_gym.evaluation.feasibility import (
    MAP_CONTROLLERS,
    FeasibilityConfig,
    policy_identity,
    run_map,
)
from wair_gym.runs.output_dir import OutputDir
from wair_gym.runs.run_folder import POLICY_KIND_METAVAR

FLAGS = Flags(
    FeasibilityConfig,
    names={"policy_dir": "--policy", "controllers": "--controller", "env_id": "--env"},
    choices={"controllers": MAP_CONTROLLERS},
    metavars={"out": "DIR", "policy_dir": "RUN", "env_id": "ID", "policy_kind": POLICY_KIND_METAVAR},
)
"""The config's flags (``slope_steps`` -> ``--slope-steps``)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="wair-feasibility",
        description=command_summary(__doc__) + " The output folder is locked while a run writes it.",
    )
    FLAGS.add_to(ap)
    add_overwrite_flag(ap, "a folder of files no wair-feasibility run wrote")
    add_flag(ap, "--quiet", action="store_true", default=False,
             help="no progress bar or per-cell lines")
    return ap


def config_from_args(args: argparse.Namespace) -> FeasibilityConfig:
    config: FeasibilityConfig = FLAGS.build(args)
    return config


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
        # The policy is loaded before anything is created: a bad one is one line here.
        policy = (policy_identity(config.policy_dir, config.policy_kind)
                  if "policy" in config.run_controllers and config.policy_dir else None)
        # Held for the whole run: the cells are shared by reruns, never by two runs at once.
        lock = OutputDir(config.out, command="wair-feasibility", overwrite=args.overwrite).open()
    except (ValueError, FileNotFoundError) as exc:  # OutputDirError included
        fail(parser, f"--policy {config.policy_dir!r}: {exc}" if isinstance(
            exc, FileNotFoundError) else str(exc))
    with lock:
        lock.claim()
        return _run(config, args.quiet, policy)


def _run(config: FeasibilityConfig, quiet: bool,
         policy: tuple[Controller, dict[str, Any]] | None = None) -> int:
    from wair_gym.training.interrupt import Interrupted, StopSignals

    n = config.slope_steps * config.mu_steps
    print(f"wair-feasibility: {config.slope_steps} slopes x {config.mu_steps} frictions = {n} "
          f"cells, controllers {', '.join(config.run_controllers) or 'none (statics and plans)'}"
          f", {config.episodes if config.run_controllers else 0} episode(s) each; "
          f"results in {config.out}", flush=True)
    signals = StopSignals()
    try:
        with signals.installed(), signals.deferred():
            res = run_map(config, progress=not quiet, should_stop=lambda: signals.requested,
                          policy_of_run=policy)
    except Interrupted as exc:
        print(f"wair-feasibility: {exc}; the finished cells are kept, rerun to continue",
              file=sys.stderr)
        return exc.exit_code
    from wair_gym.evaluation.feasibility_plot import plot_feasibility

    figure = plot_feasibility(res, Path(config.out) / "feasibility.png")
    counts = res.counts()
    print(f"wair-feasibility: {res.computed} cells computed, {res.reused} reused, "
          f"{res.elapsed_s:.1f} s", flush=True)
    print("  " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if res.interrupted:
        assert signals.signum is not None
        print(f"wair-feasibility: stopped by {signals.signum.name} after "
              f"{counts['cells_done']} of {counts['cells']} cells; rerun the same command to "
              f"continue (figure {figure} shows the cells done)", file=sys.stderr)
        return 128 + int(signals.signum)
    print(f"wair-feasibility: figure {figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
