"""``wair-experts``: roll the collocation and MPC experts out and save the dataset.

The command line is derived from :class:`~wair_gym.experts.generate.ExpertGenConfig` by
:class:`~wair_gym.cli.flags.Flags`; the work is :func:`~wair_gym.experts.generate.generate`.
An existing dataset is replaced only when its own metadata says this command wrote it with the
same settings, or with ``--overwrite``; so is its ``.summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from wair_gym.cli.flags import Flags, add_flag, add_overwrite_flag, report
from wair_gym.core.config_hash import to_jsonable
from wair_gym.core.validation import check_choice
from wair_gym.envs.randomization import TASKS
from wair_gym.experts.generate import EXPERTS, ExpertGenConfig, generate
from wair_gym.runs.atomic import atomic_write_json
from wair_gym.runs.output_dir import OutputDirError, OutputFile

FLAGS = Flags(
    ExpertGenConfig,
    names={"env_id": "--env"},
    aliases={"slope_deg_range": ("--slope-range",), "action_noise_std": ("--action-noise",)},
    choices={"experts": EXPERTS},
    metavars={"out": "PATH", "env_id": "ID"},
    help_extra={"env_kwargs": " As a JSON object, e.g. '{\"reward_weights\": "
                "{\"thrust_effort\": -40}}'; merged over --task."},
)
"""The config's flags (``episodes`` -> ``--episodes``; the older ``--slope-range`` and
``--action-noise`` still work)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="wair-experts", description="Roll out the collocation and MPC experts and save "
        "observations, clean expert actions, rewards and episode boundaries. The dataset file "
        "is locked while a run writes it."
    )
    FLAGS.add_to(ap)
    add_flag(ap, "--task", default="nominal", metavar="{" + ",".join(TASKS) + "}",
             help="named domain randomisation of the environment (the experts are not told "
             "its draws)")
    add_overwrite_flag(ap, "the --out dataset and its .summary.json")
    add_flag(ap, "--quiet", action="store_true", default=False, help="no progress bar")
    return ap


def summary_path(cfg: ExpertGenConfig) -> Path:
    return Path(cfg.out).with_suffix(".summary.json")


def recognise_dataset(cfg: ExpertGenConfig) -> Callable[[Path], str | None]:
    """None when an existing file is a dataset this command wrote with ``cfg``'s settings (its
    metadata's ``generator``), else why it may not be replaced; nothing is unpickled."""
    settings = to_jsonable(cfg)

    def why(path: Path) -> str | None:
        try:
            with np.load(path, allow_pickle=False) as z:
                generator = json.loads(str(z["metadata"])).get("generator")
        except Exception:  # not an npz, no metadata: not a dataset of this command
            return "is not an expert dataset wair-experts wrote"
        if generator != settings:
            return "is an expert dataset of other settings"
        return None

    return why


def recognise_summary(cfg: ExpertGenConfig) -> Callable[[Path], str | None]:
    """None when an existing file is the summary this command wrote of ``cfg.out``."""

    def why(path: Path) -> str | None:
        try:
            written = json.loads(path.read_text()).get("out")
        except (OSError, ValueError, AttributeError):
            written = None
        return None if written == str(Path(cfg.out)) else "is not a summary wair-experts wrote"

    return why


def config_from_args(args: argparse.Namespace) -> ExpertGenConfig:
    """The run's config; ValueError naming the flag that is wrong."""
    check_choice("--task", args.task, tuple(TASKS))
    values = FLAGS.values(args)
    task = {} if args.task == "nominal" else {"domain_randomization": args.task}
    values["env_kwargs"] = {**task, **values["env_kwargs"]}
    try:
        return ExpertGenConfig(**values)
    except ValueError as exc:
        raise ValueError(FLAGS.name_flags(str(exc))) from exc


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg = config_from_args(args)
        out = OutputFile(cfg.out, overwrite=args.overwrite, recognise=recognise_dataset(cfg),
                         also=((summary_path(cfg), recognise_summary(cfg)),)).open()
    except (ValueError, OutputDirError) as exc:
        return report(parser.prog, str(exc))
    with out:
        ds = generate(cfg, progress=not args.quiet)
        summary = {
            "transitions": len(ds),
            "episodes": ds.n_episodes,
            "success_rate": float(np.mean([e["is_success"] for e in ds.metadata["episodes"]])),
            "out": str(Path(cfg.out)),
        }
        atomic_write_json(summary_path(cfg), summary)
    print(f"wair-experts: {summary['transitions']} transitions in {summary['episodes']} episodes "
          f"(expert success {summary['success_rate']:.0%}) -> {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
