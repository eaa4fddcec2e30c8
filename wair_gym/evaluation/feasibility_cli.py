"""``wair-feasibility``: the feasibility map over slope x friction.

    wair-feasibility --out results/feasibility [--slope-steps 7 --mu-steps 5 --episodes 1]
                     [--thrust-to-weight 0.3] [--policy RUN --policy-kind final] [--no-mujoco]

writes ``OUT/cells/<hash>.json`` (one per cell, as it is done), ``OUT/feasibility.json`` (the
settings, the counts and every cell), ``OUT/cells.csv`` and ``OUT/feasibility.png``. A rerun
reuses the cells of the same settings and computes the others; SIGINT or SIGTERM stops after
the current cell (exit status 128 + the signal's number) and the same command continues the map.
Bad flags exit with status 2. The default grid (35 cells, one episode of the trot, the
collocation plan and the MPC in each) costs about 150 s of CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wair_gym.evaluation.feasibility import MAP_CONTROLLERS, FeasibilityConfig, run_map
from wair_gym.field_docs import field_docs

_FLAGS: dict[str, str] = {"policy_dir": "--policy", "controllers": "--controller"}


def _flag(name: str) -> str:
    return _FLAGS.get(name, "--" + name.replace("_", "-"))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wair-feasibility", description=__doc__.splitlines()[0])
    docs = field_docs(FeasibilityConfig)
    defaults = FeasibilityConfig()
    for f in dataclasses.fields(FeasibilityConfig):
        default = getattr(defaults, f.name)
        help_text = f"{docs.get(f.name, '')} (default: {default})".replace("%", "%%")
        kind = str(f.type)
        if kind == "bool":
            ap.add_argument(_flag(f.name), dest=f.name, action=argparse.BooleanOptionalAction,
                            default=default, help=help_text)
        elif f.name == "controllers":
            ap.add_argument(_flag(f.name), dest=f.name, nargs="*", default=list(default), metavar="NAME",
                            choices=MAP_CONTROLLERS, help=help_text)
        else:
            conv: Any = int if kind == "int" else float if "float" in kind else str
            ap.add_argument(_flag(f.name), dest=f.name, type=conv, default=default, help=help_text)
    ap.add_argument("--quiet", action="store_true", help="no progress bar or per-cell lines")
    return ap


def config_from_args(args: argparse.Namespace) -> FeasibilityConfig:
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(FeasibilityConfig)}
    values["controllers"] = tuple(values["controllers"])
    try:
        return FeasibilityConfig(**values)
    except ValueError as exc:
        message = str(exc)
        for f in sorted(dataclasses.fields(FeasibilityConfig), key=lambda f: -len(f.name)):
            if message.startswith(f.name):
                message = _flag(f.name) + message[len(f.name):]
                break
        raise ValueError(message) from exc


def main(argv: Sequence[str] | None = None) -> int:
    from wair_gym.training.interrupt import Interrupted, StopSignals

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    n = config.slope_steps * config.mu_steps
    print(f"wair-feasibility: {config.slope_steps} slopes x {config.mu_steps} frictions = {n} "
          f"cells, controllers {', '.join(config.run_controllers) or 'none (statics and plans)'}"
          f", {config.episodes if config.run_controllers else 0} episode(s) each; "
          f"results in {config.out}", flush=True)
    signals = StopSignals()
    try:
        with signals.installed(), signals.deferred():
            res = run_map(config, progress=not args.quiet, should_stop=lambda: signals.requested)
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
