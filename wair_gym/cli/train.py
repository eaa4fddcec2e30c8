"""``wair-train``: behaviour cloning on an expert dataset, optionally DAgger, then PPO fine-tuning.

    wair-train --env WairHusky-v1 --experts results/experts.npz --out results/train
               --seed 0 --bc-epochs 50 --dagger-rounds 3 --ppo-timesteps 200000

writes ``DIR/config.yaml``, ``DIR/bc_policy.zip``, ``DIR/final_policy.zip``,
``DIR/vecnormalize.pkl``, ``DIR/checkpoints/``, ``DIR/tb/`` and ``DIR/train_summary.json``; with
``--dagger-rounds`` above 0 also ``DIR/dagger_dataset.npz``, ``DIR/dagger_summary.json`` and
``DIR/dagger_policy.zip``. Beside every policy zip (checkpoints included) the same policy is
written as a safe artefact, ``*_policy.json`` and ``*_policy.safetensors``, which wair-eval and
wair-export load without unpickling anything (``wair_gym.runs.policy_artefact``). Every field of the BC, PPO and DAgger configs is a flag
(``--bc-<field>``, ``--ppo-<field>``, ``--dagger-<field>``); values come from the defaults, then
``--config YAML``, then the flags. Paths are stored absolute.

``--bc-epochs 0`` trains PPO from scratch and writes nothing about cloning; without ``--experts``
(or with ``--experts none``) it needs no dataset and normalises observations with running
statistics, with one it uses the dataset's frozen statistics.

SIGINT (Ctrl-C) or SIGTERM stops PPO at the next step with a checkpoint of its last completed
update; the exit status is then 128 + the signal's number (130, 143). ``--resume`` continues the
run in ``--out`` (however the folder is spelled) from its last checkpoint, re-using its
``config.yaml`` unless ``--config`` is given; only ``--ppo-timesteps``, ``--torch-threads`` and
``--ppo-progress-every-steps`` may differ from it. Bad flags exit with status 2 and create
nothing. A folder that holds files but no run (no ``config.yaml``) is refused unless
``--overwrite``; a folder that holds a run is continued with ``--resume`` or refused.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from wair_gym.cli.flags import Flags, add_flag, add_overwrite_flag, fail, plain_text, report
from wair_gym.core.field_docs import field_docs
from wair_gym.envs.registration import check_env_kwargs
from wair_gym.runs.output_dir import OutputDir, OutputDirError
from wair_gym.runs.run_folder import CONFIG_FILE, read_config_file
from wair_gym.training.config import (
    ACTIVATIONS,
    DAGGER_EXPERTS,
    DEVICES,
    KEEP_BEST_ORDERS,
    LOSSES,
    SECTIONS,
    VEC_ENV_KINDS,
    TrainConfig,
)

if TYPE_CHECKING:
    from wair_gym.training.run import TrainResult

_CHOICES: dict[str, tuple[str, ...]] = {
    "loss": LOSSES, "activation": ACTIVATIONS, "vec_env": VEC_ENV_KINDS, "device": DEVICES,
    "expert": DAGGER_EXPERTS, "keep_best_by": KEEP_BEST_ORDERS,
}
"""Names of the str fields, shown in --help (the config's rules check them)."""
_SECTION_TITLES: dict[str, str] = {"bc": "behaviour cloning", "ppo": "PPO", "dagger": "DAgger"}


def _section_flags(section: str, cls: type) -> Flags:
    names = {n: n for n in _CHOICES if any(f.name == n for f in dataclasses.fields(cls))}
    return Flags(
        cls, prefix=section, title=_SECTION_TITLES[section],
        choices={n: _CHOICES[n] for n in names},
        # The spelling of the task description and the README.
        names={"total_timesteps": "--ppo-timesteps"} if section == "ppo" else {},
    )


FLAGS: dict[str, Flags] = {
    "": Flags(
        TrainConfig,
        names={"env_id": "--env", "experts_path": "--experts", "out_dir": "--out"},
        skip=frozenset({*SECTIONS, "resume"}),
        metavars={"env_id": "ID", "experts_path": "PATH|none", "out_dir": "DIR",
                  "init_policy": "RUN|none"},
        help_extra={"env_kwargs": " As a JSON object.",
                    "experts_path": " Without --experts and with --bc-epochs 0: none.",
                    "init_policy": " With it, --bc-epochs defaults to 0."},
    ),
    **{section: _section_flags(section, cls) for section, cls in SECTIONS.items()},
}
"""The flags of the run's fields (``--seed``) and of every section's (``--bc-epochs``,
``--ppo-n-steps``, ``--dagger-rounds``)."""


def flag_for(section: str, name: str) -> str:
    """The command-line flag of a config field (``section`` is a key of ``SECTIONS`` or '' for
    the top)."""
    return FLAGS[section].flag(name)


def build_parser() -> argparse.ArgumentParser:
    """The ``wair-train`` argument parser (help texts are the config fields' docstrings)."""
    ap = argparse.ArgumentParser(
        prog="wair-train",
        description=plain_text(__doc__ or ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    FLAGS[""].add_to(ap)
    add_flag(ap, "--resume", action="store_true", default=False,
             help=field_docs(TrainConfig)["resume"])
    add_flag(ap, "--config", default=None, metavar="YAML",
             help="start from this config file (flags override it)")
    add_overwrite_flag(ap, "a --out folder of files that hold no run")
    add_flag(ap, "--quiet", action="store_true", default=False, help="no progress lines")
    for section in SECTIONS:
        FLAGS[section].add_to(ap)
    return ap


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Defaults, then ``--config`` (or the run's own config on ``--resume``), then flags. With
    ``bc.epochs`` 0 and no dataset named (by ``--experts`` or the config file) there is none.

    Every flag value is checked with its field's rule under the flag's name, so an error says
    which flag is wrong and what it allows; raises ValueError.
    """
    top_overrides = FLAGS[""].given(args)
    section_overrides = {section: FLAGS[section].given(args) for section in SECTIONS}

    out = top_overrides.get("out_dir")
    saved = Path(out) / CONFIG_FILE if out else None
    if args.config is not None:
        source = read_config_file(args.config)
    elif args.resume and saved is not None and saved.is_file():
        source = read_config_file(saved)
    else:
        source = {}
    # The file on its own must be valid (a flag must not hide a bad value in it).
    base = TrainConfig.from_dict(source).to_dict()
    base.update(top_overrides)
    for section, overrides in section_overrides.items():
        base[section] = {**base.get(section, {}), **overrides}
    base["resume"] = bool(args.resume)
    # The environment's rules under the flag's name (the config checks them again).
    check_env_kwargs(FLAGS[""].flag("env_kwargs"), base.get("env_id", TrainConfig.env_id),
                     base.get("env_kwargs") or {})
    explicit_epochs = "epochs" in section_overrides["bc"] or "epochs" in source.get("bc", {})
    if base.get("init_policy") is not None and not explicit_epochs:
        base["bc"]["epochs"] = 0  # PPO starts from that policy: nothing to clone
    if base["bc"]["epochs"] == 0 and "experts_path" not in top_overrides | source:
        # No cloning and no dataset named: PPO from scratch, not the default dataset's stats.
        base["experts_path"] = None
    return TrainConfig.from_dict(base)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = config_from_args(args)
    except ValueError as exc:
        fail(parser, str(exc))  # exits with status 2
    if config.experts_path is not None and not Path(config.experts_path).is_file():
        # Before the output folder is made or locked.
        return report(parser.prog, f"--experts {config.experts_path!r} does not exist "
                      "(experts_path)")
    if config.init_policy is not None:
        from wair_gym.training.run import INIT_POLICY_FILES, init_policy_weights

        missing = [n for n in INIT_POLICY_FILES if not (Path(config.init_policy) / n).is_file()]
        if missing:
            return report(parser.prog, f"--init-policy {config.init_policy!r} is not a finished "
                          f"run folder (no {', '.join(missing)})")
        try:
            init_policy_weights(config)  # its environment and network, before any work
        except ValueError as exc:
            return report(parser.prog, str(exc))
    if config.resume:
        from wair_gym.runs.run_folder import latest_checkpoint

        try:  # its manifest, before the folder is locked or anything in it moved
            latest_checkpoint(config.out_dir)
        except ValueError as exc:
            return report(parser.prog, str(exc))
    try:
        # A folder the run created and left empty (refused before it wrote anything) is removed
        # again when the lock is let go.
        lock = OutputDir(config.out_dir, command="wair-train", marker=CONFIG_FILE,
                         overwrite=args.overwrite).open()
    except OutputDirError as exc:
        fail(parser, str(exc))
    with lock:
        return _train_and_report(config, args)


def _train_and_report(config: TrainConfig, args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(asctime)s %(message)s",
        datefmt="%H:%M:%S",
    )
    from wair_gym.runs.run_folder import latest_checkpoint
    from wair_gym.training.interrupt import Interrupted
    from wair_gym.training.run import SUMMARY, train

    try:
        result = train(config)
    except (ValueError, FileNotFoundError) as exc:
        print(f"wair-train: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        interrupted = exc if isinstance(exc, Interrupted) else Interrupted(signal.SIGINT)
        try:
            ckpt = latest_checkpoint(config.out_dir)
        except ValueError:
            ckpt = None
        where = f"the last checkpoint is at {ckpt.num_timesteps} steps" if ckpt else "no checkpoint yet"
        print(
            f"wair-train: {interrupted}; {where}; continue with --resume --out {config.out_dir}",
            file=sys.stderr,
        )
        return interrupted.exit_code
    lines = [f"run: {result.run_dir}", f"PPO steps: {result.num_timesteps}"]
    if result.bc is not None:
        lines.append(
            f"BC val action MSE: {result.bc.final_val_action_mse:.4g} "
            f"(mean-action baseline {result.bc.mean_action_val_mse:.4g})"
        )
    if result.dagger is not None and result.dagger.rounds:
        last = result.dagger.rounds[-1]
        lines.append(
            f"DAgger: {len(result.dagger.rounds)} rounds, {last.labelled_states_total} labelled "
            f"states; last round's agreement: action MSE {last.action_mse:.4g}, "
            f"{last.within_tolerance:.0%} within {result.dagger.tolerance:g}, policy success "
            f"{last.success_rate:.0%}"
        )
    table = comparison_table(result)
    if table:
        lines.append(f"on the run's seeded evaluation episodes (final policy: the weights of "
                     f"step {result.final_policy_steps}):")
        lines.append(table)
    lines.append(
        f"environment steps: {result.expert_env_steps} expert + {result.dagger_env_steps} DAgger "
        f"+ {result.num_timesteps} PPO"
    )
    lines.append(f"wrote {Path(result.run_dir) / SUMMARY}")
    print("\n".join(lines))
    return 0


def comparison_table(result: TrainResult) -> str:
    """The cloned, starting and final policies and the references, on the same episodes."""
    rows: list[tuple[str, dict[str, float]]] = []
    if result.bc_eval is not None:
        rows.append(("cloned", result.bc_eval))
    if result.dagger is not None and result.start_eval is not None:
        rows.append(("DAgger", result.start_eval))
    if result.final_eval is not None:
        rows.append(("final", result.final_eval))
    rows.extend(result.references.items())
    if not rows:
        return ""
    keys = [k for k in ("success_rate", "thrust_energy", "min_normal_force_N",
                        "cone_saturation_frac", "return") if k in rows[0][1]]
    head = f"  {'policy':12s}" + "".join(f"{k:>22s}" for k in keys)
    body = [f"  {name:12s}" + "".join(f"{m[k]:>22.3f}" for k in keys) for name, m in rows]
    return "\n".join([head, *body])


if __name__ == "__main__":
    sys.exit(main())
