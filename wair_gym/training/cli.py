"""``wair-train``: behaviour cloning on an expert dataset, optionally DAgger, then PPO fine-tuning.

    wair-train --env WairHusky-v0 --experts results/experts/dataset.npz --out runs/bc_ppo
               --seed 0 --bc-epochs 50 --dagger-rounds 3 --ppo-timesteps 200000

writes ``DIR/config.yaml``, ``DIR/bc_policy.zip``, ``DIR/final_policy.zip``,
``DIR/vecnormalize.pkl``, ``DIR/checkpoints/``, ``DIR/tb/`` and ``DIR/train_summary.json``; with
``--dagger-rounds`` above 0 also ``DIR/dagger_dataset.npz``, ``DIR/dagger_summary.json`` and
``DIR/dagger_policy.zip``. Beside every policy zip (checkpoints included) the same policy is
written as a safe artefact, ``*_policy.json`` and ``*_policy.safetensors``, which wair-eval and
wair-export load without unpickling anything (``wair_gym.policy_artefact``). Every field of the BC, PPO and DAgger configs is a flag
(``--bc-<field>``, ``--ppo-<field>``, ``--dagger-<field>``); values come from the defaults, then
``--config YAML``, then the flags. Paths are stored absolute.

``--bc-epochs 0`` trains PPO from scratch and writes nothing about cloning; without ``--experts``
(or with ``--experts none``) it needs no dataset and normalises observations with running
statistics, with one it uses the dataset's frozen statistics.

SIGINT (Ctrl-C) or SIGTERM stops PPO at the next step with a checkpoint of its last completed
update; the exit status is then 128 + the signal's number (130, 143). ``--resume`` continues the
run in ``--out`` (however the folder is spelled) from its last checkpoint, re-using its
``config.yaml`` unless ``--config`` is given; only ``--ppo-timesteps``, ``--torch-threads`` and
``--ppo-progress-every-steps`` may differ from it. Bad flags exit with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import signal
import sys
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wair_gym.field_docs import field_docs
from wair_gym.training.config import (
    ACTIVATIONS,
    DAGGER_EXPERTS,
    DEVICES,
    LOSSES,
    SECTIONS,
    VEC_ENV_KINDS,
    TrainConfig,
    check_field,
    read_config_file,
)

if TYPE_CHECKING:
    from wair_gym.training.pipeline import TrainResult

# Shown in --help; the config's rules do the checking.
_CHOICES: dict[str, tuple[str, ...]] = {
    "loss": LOSSES, "activation": ACTIVATIONS, "vec_env": VEC_ENV_KINDS, "device": DEVICES,
    "expert": DAGGER_EXPERTS,
}
_SECTION_TITLES: dict[str, str] = {"bc": "behaviour cloning", "ppo": "PPO", "dagger": "DAgger"}
# Flags the task description spells differently from the field name.
_FLAG_ALIASES: dict[tuple[str, str], str] = {("ppo", "total_timesteps"): "--ppo-timesteps"}
_TOP_FLAGS: dict[str, str] = {
    "env_id": "--env",
    "env_kwargs": "--env-kwargs",
    "experts_path": "--experts",
    "out_dir": "--out",
    "seed": "--seed",
    "torch_threads": "--torch-threads",
}


def flag_for(section: str, name: str) -> str:
    """The command-line flag of a config field (``section`` is a key of ``SECTIONS`` or '' for
    the top)."""
    if not section:
        return _TOP_FLAGS.get(name, "--" + name.replace("_", "-"))
    return _FLAG_ALIASES.get((section, name), f"--{section}-{name.replace('_', '-')}")


def _optional_parser(inner: type) -> Any:
    def parse(text: str) -> Any:
        return None if text.lower() in ("none", "null") else inner(text)

    parse.__name__ = inner.__name__
    return parse


class _OptionalPairAction(argparse.Action):
    """Two numbers, or a lone 'none' for None (the field's rule checks the numbers)."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        if len(values) == 1 and values[0].lower() in ("none", "null"):
            setattr(namespace, self.dest, None)
            return
        try:
            setattr(namespace, self.dest, [float(v) for v in values])
        except ValueError:
            parser.error(f"argument {option_string}: expected two numbers or none, got {values}")


def _add_field(group: argparse._ArgumentGroup, cls: type, section: str, f: dataclasses.Field) -> None:
    hints = typing.get_type_hints(cls)
    tp = hints[f.name]
    flag = flag_for(section, f.name)
    dest = f"{section}__{f.name}"
    default = f.default
    help_text = f"{field_docs(cls).get(f.name, '')} (default: {default})".replace("%", "%%")
    kwargs: dict[str, Any] = {"dest": dest, "default": argparse.SUPPRESS, "help": help_text}
    args = typing.get_args(tp)
    is_optional = typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args
    if tp is bool:
        kwargs["action"] = argparse.BooleanOptionalAction
    elif typing.get_origin(tp) is tuple:
        # A list of names may be empty (no reference controllers); a list of sizes may not.
        kwargs.update(nargs="*" if args[0] is str else "+", type=args[0],
                      metavar="NAME" if args[0] is str else "N")
    elif is_optional:
        inner = next(a for a in args if a is not type(None))
        if typing.get_origin(inner) is tuple:
            kwargs.update(nargs="+", action=_OptionalPairAction, metavar="LOW HIGH|none")
        else:
            kwargs.update(type=_optional_parser(inner), metavar=f"{inner.__name__.upper()}|none")
    elif f.name in _CHOICES:
        kwargs.update(type=tp, metavar="{" + ",".join(_CHOICES[f.name]) + "}")
    else:
        kwargs.update(type=tp, metavar=tp.__name__.upper())
    names = [flag]
    if (section, f.name) in _FLAG_ALIASES:
        names.append(f"--{section}-{f.name.replace('_', '-')}")
    group.add_argument(*names, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The ``wair-train`` argument parser (help texts are the config fields' docstrings)."""
    ap = argparse.ArgumentParser(
        prog="wair-train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    top_docs = field_docs(TrainConfig)
    ap.add_argument("--env", dest="__env_id", default=argparse.SUPPRESS, metavar="ID",
                    help=f"{top_docs['env_id']} (default: {TrainConfig.env_id})")
    ap.add_argument("--env-kwargs", dest="__env_kwargs", default=argparse.SUPPRESS,
                    metavar="JSON", help=f"{top_docs['env_kwargs']} As a JSON object.")
    ap.add_argument("--experts", dest="__experts_path", default=argparse.SUPPRESS,
                    type=_optional_parser(str), metavar="PATH|none",
                    help=f"{top_docs['experts_path']} (default: {TrainConfig.experts_path}, "
                    "or none with --bc-epochs 0)")
    ap.add_argument("--out", dest="__out_dir", default=argparse.SUPPRESS, metavar="DIR",
                    help=top_docs["out_dir"])
    ap.add_argument("--seed", dest="__seed", type=int, default=argparse.SUPPRESS, metavar="N",
                    help=f"{top_docs['seed']} (default: 0)")
    ap.add_argument("--torch-threads", dest="__torch_threads", type=int, metavar="N",
                    default=argparse.SUPPRESS, help=f"{top_docs['torch_threads']} (default: 1)")
    ap.add_argument("--resume", action="store_true", help=top_docs["resume"])
    ap.add_argument("--config", default=None, metavar="YAML",
                    help="start from this config file (flags override it)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    for section, cls in SECTIONS.items():
        group = ap.add_argument_group(_SECTION_TITLES[section])
        for f in dataclasses.fields(cls):
            _add_field(group, cls, section, f)
    return ap


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    """Defaults, then ``--config`` (or the run's own config on ``--resume``), then flags. With
    ``bc.epochs`` 0 and no dataset named (by ``--experts`` or the config file) there is none.

    Every flag value is checked with its field's rule under the flag's name, so an error says
    which flag is wrong and what it allows; raises ValueError.
    """
    given = {k: v for k, v in vars(args).items() if "__" in k}
    top_overrides: dict[str, Any] = {}
    section_overrides: dict[str, dict[str, Any]] = {section: {} for section in SECTIONS}
    classes: dict[str, type] = {"": TrainConfig, **SECTIONS}
    for key, value in given.items():
        section, name = key.split("__", 1)
        flag = flag_for(section, name)
        if name == "env_kwargs":
            try:
                value = json.loads(value)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{flag} must be a JSON object, got {value!r}: {exc}") from exc
        value = check_field(classes[section], name, value, flag)
        if section:
            section_overrides[section][name] = value
        else:
            top_overrides[name] = value

    out = top_overrides.get("out_dir")
    saved = Path(out) / "config.yaml" if out else None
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
        parser.error(str(exc))  # exits with status 2
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(asctime)s %(message)s",
        datefmt="%H:%M:%S",
    )
    from wair_gym.training.interrupt import Interrupted
    from wair_gym.training.pipeline import SUMMARY, train
    from wair_gym.training.ppo import latest_checkpoint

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
