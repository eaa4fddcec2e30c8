"""``wair-collocate``: solve the paper's WAIR collocation problem and write results and figures.

Exit codes: 0 converged; 1 the solver failed (summary.json says why); 2 bad command-line values;
3 the scenario was refused before solving (statics); 4 an unexpected error (also in summary.json).
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from wair_gym.cli.flags import Flags, add_flag, add_overwrite_flag, fail
from wair_gym.collocation.body import BODIES
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.output import config_document, save_result
from wair_gym.collocation.problem import InfeasibleScenarioError, solve_collocation
from wair_gym.runs.atomic import atomic_write_report_json
from wair_gym.runs.output_dir import OutputDir, OutputDirError

EXIT_OK = 0
EXIT_SOLVER_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_REFUSED = 3
EXIT_ERROR = 4

_CLI_PRINT_LEVEL = 5
"""The command line prints IPOPT's iteration lines unless told otherwise."""


FLAGS = Flags(CollocationConfig, defaults={"print_level": _CLI_PRINT_LEVEL},
              choices={"body": BODIES}, metavars={"body": "{" + ",".join(BODIES) + "}"})
"""The config's flags (``slope_deg`` -> ``--slope-deg``)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wair-collocate",
        description=(
            "Hermite-Simpson collocation of thruster-assisted incline walking on the sagittal "
            "or the 3-D HROM (defaults: the paper's sagittal 30 deg, mu 0.35, 6 s scenario). "
            "The output folder is locked while a run writes it, and its files appear there "
            "together when the run ends; a folder of another scenario's results, or of files "
            "no wair-collocate run wrote, is refused unless --overwrite."
        ),
    )
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="output folder, created (required)")
    add_flag(parser, "--no-figures", action="store_true", default=False,
             help="skip the matplotlib figures (faster)")
    add_overwrite_flag(parser, "the results in --out")
    FLAGS.add_to(parser)
    return parser


def config_from_args(args: argparse.Namespace) -> CollocationConfig:
    """The frozen config of parsed flags; a bad value raises ValueError naming its flag."""
    config: CollocationConfig = FLAGS.build(args)
    return config


def _failure_summary(config: CollocationConfig | None, reason: str, **extra: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"converged": False, "reason": reason}
    if config is not None:
        out.update(
            {
                "body": config.body,
                "slope_deg": config.slope_deg,
                "mu": config.mu,
                "ramp_yaw_deg": config.ramp_yaw_deg,
                "f_min_N": config.f_min_N,
            }
        )
    out.update(extra)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
        out = OutputDir(args.out, command="wair-collocate", overwrite=args.overwrite).open()
    except (ValueError, OutputDirError) as exc:
        fail(parser, str(exc))
    with out:
        try:
            out.check_config(config_document(config, config.husky_params()),
                             ignore=("collocation.print_level",))
        except OutputDirError as exc:
            out.close()
            fail(parser, str(exc))
        return _solve_and_write(config, out, figures=not args.no_figures)


def _solve_and_write(config: CollocationConfig, out: OutputDir, figures: bool) -> int:
    """Solve, stage the results in ``out`` and publish them (a failure's summary too)."""
    params = config.husky_params()
    document = config_document(config, params)
    staged = out.staging
    try:
        yawed = (
            f" (fall line {config.ramp_yaw_deg:g} deg from the walk)" if config.ramp_yaw_deg else ""
        )
        print(
            f"wair-collocate: {config.body} HROM, slope {config.slope_deg:g} deg{yawed}, "
            f"mu {config.mu:g}, "
            f"{config.duration_s:g} s, ~{config.n_intervals} intervals; building and solving",
            flush=True,
        )
        result = solve_collocation(config, params=params)
    except InfeasibleScenarioError as exc:
        print(f"wair-collocate: refused before solving: {exc}", file=sys.stderr)
        atomic_write_report_json(staged / "summary.json",
                                 _failure_summary(config, str(exc), refused=True))
        out.commit(document)
        return EXIT_REFUSED
    except Exception as exc:  # report, never a bare traceback
        print(f"wair-collocate: error: {exc}", file=sys.stderr)
        atomic_write_report_json(
            staged / "summary.json",
            _failure_summary(config, f"{type(exc).__name__}: {exc}",
                             traceback=traceback.format_exc()),
        )
        out.commit(document)
        return EXIT_ERROR

    sys.stdout.flush()
    print(
        f"wair-collocate: {result.return_status} after {result.iterations} iterations, "
        f"solve {result.solve_time_s:.3f} s (build {result.build_time_s:.3f} s), "
        f"max defect {result.max_defect:.2e}",
        flush=True,
    )
    try:
        summary = save_result(result, staged, figures=figures)
    except Exception as exc:
        print(f"wair-collocate: error while writing results: {exc}", file=sys.stderr)
        for p in staged.iterdir():  # nothing half-written is published beside the summary
            if p.is_file():
                p.unlink()
        atomic_write_report_json(
            staged / "summary.json",
            _failure_summary(config, f"writing results failed: {type(exc).__name__}: {exc}",
                             solver_status=result.return_status),
        )
        out.commit(document)
        return EXIT_ERROR
    out.commit(document)
    if not result.converged:
        print(f"wair-collocate: solver failed: {result.message}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    ts = summary["thrust_mean_slope_frame_N"]
    lateral = f" lateral {ts['lateral']:.3f} N" if "lateral" in ts else ""
    print(
        f"wair-collocate: max mu_eff {summary['max_mu_eff']:.4f} (mu {config.mu:g}), min normal "
        f"{summary['min_normal_force_N']:.3f} N; thrust flat {summary['thrust_mean_flat_N']:.3f} N,"
        f" slope parallel {ts['parallel']:.3f} N into {ts['into_slope']:.3f} N{lateral} "
        f"({summary['thrust_slope_ratio_to_analytic_min'] or 0:.3f} x analytic minimum); "
        f"results in {out.path}",
        flush=True,
    )
    return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
