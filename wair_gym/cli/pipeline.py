"""``wair-pipeline``: the quick default end-to-end run.

1. solve the paper's collocation problem (30 deg, mu 0.35) and plot it;
2. roll the collocation and MPC experts out over a scenario distribution (the expert dataset);
3. behaviour-clone the dataset onto a PPO policy and fine-tune it with PPO;
4. evaluate the policy against the baselines (no thrust, collocation) on seeded episodes;
5. print the comparison.

Every stage writes into its own place under ``--out`` and runs its command-line entry point with
an argument list built once from the pipeline's settings. The stage's *settings* are exactly
what determines its result: the values of those arguments (not the paths inside ``--out``) and
the settings hashes of the stages whose results it reads (train reads experts, eval reads
train). ``DIR/stages.json`` keeps one record per stage: its settings, their hash, its status and
when it started and finished; only a stage that finished with exit code 0 and wrote its result
is recorded ``done``.

A rerun skips a stage whose record is ``done`` with the same settings hash and whose result is
there. It redoes a stage whose settings changed (printing which), whose upstream result was
redone since, whose last run failed or was interrupted, or whose results have no record (written
by an older version): the old results are first moved to ``DIR/stale/`` so nothing old is mixed
into the new ones. Since a stage's settings contain its upstream hashes, a change redoes every
stage after it too. The training stage continues its own interrupted run (``--resume``) when
its settings and inputs are unchanged, and starts afresh otherwise. ``--force`` redoes every
stage. Budgets are small by default; raise them with the flags for real training.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import itertools
import json
import sys
import time
import uuid
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, get_args

from wair_gym.cli import collocate as collocation_cli
from wair_gym.cli import evaluate as eval_cli
from wair_gym.cli import experts as generate
from wair_gym.cli import train as train_cli
from wair_gym.cli.flags import Flags, add_overwrite_flag, argv_tokens, command_summary, report
from wair_gym.core.config_hash import config_hash, to_jsonable
from wair_gym.core.quantities import (
    env_kwargs_rule,
    episodes_rule,
    mu_rule,
    seed_rule,
    slope_deg_rule,
)
from wair_gym.core.validation import integer_rule
from wair_gym.envs.registration import wair_env_id_rule
from wair_gym.runs.atomic import atomic_write_json
from wair_gym.runs.output_dir import OutputDir

STAGES_FILE = "stages.json"
"""Per-stage records, in ``--out``."""
STALE_DIR = "stale"
"""Where results that no longer match their settings are moved before a stage is redone."""
QUICK_EVAL_EVERY_STEPS = 10_000
"""The training stage's seeded evaluations during PPO (wair-train's default is for longer runs):
the default 20,480 steps then evaluate twice, so keep_best chooses among more than the final
policy."""
EVAL_SEED_OFFSET = 10_000
"""The evaluation's first seed is ``seed + EVAL_SEED_OFFSET``, away from the seeds the expert
episodes (``seed + i``) were rolled out with."""

ArgValue = str | int | float | tuple[str, ...]
"""A command-line value of a stage: one flag's argument, or a tuple for a multi-value flag."""
StageStatus = Literal["started", "done", "failed", "interrupted"]
STATUSES: tuple[str, ...] = get_args(StageStatus)


@dataclass(frozen=True)
class PipelineConfig:
    """Budgets and scenario of the default pipeline."""

    out: str = "results/pipeline"
    """Output folder (one sub-folder per stage)."""
    env_id: str = "WairHusky-v1"
    """Environment id of the experts, the training and the evaluation."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Environment keyword arguments of the experts, the training and the evaluation."""
    slope_deg: float = 30.0
    """Evaluation incline, degrees (the paper's headline)."""
    mu: float = 0.35
    """Evaluation friction coefficient."""
    expert_episodes: int = 16
    """Expert episodes in the dataset."""
    bc_epochs: int = 50
    """Behaviour-cloning epochs."""
    ppo_timesteps: int = 20480
    """PPO fine-tuning environment steps."""
    eval_episodes: int = 5
    """Evaluation episodes per controller."""
    seed: int = 0
    """Seed of every stage."""
    force: bool = False
    """Redo every stage, whatever its record says."""

    def __post_init__(self) -> None:
        wair_env_id_rule("env_id", self.env_id)
        env_kwargs_rule("env_kwargs", self.env_kwargs)
        slope_deg_rule("slope_deg", self.slope_deg)
        mu_rule("mu", self.mu)
        for key in ("slope_deg", "mu"):
            if key in self.env_kwargs:
                # The evaluation's scenario sets them; the experts and training draw their own.
                raise ValueError(f"env_kwargs may not set {key!r}: use --{key.replace('_', '-')}")
        episodes_rule("expert_episodes", self.expert_episodes)
        episodes_rule("eval_episodes", self.eval_episodes)
        # The bounds of wair-train's bc.epochs and ppo.total_timesteps.
        integer_rule(0, 1_000_000)("bc_epochs", self.bc_epochs)
        integer_rule(0, 10**10)("ppo_timesteps", self.ppo_timesteps)
        seed_rule("seed", self.seed)
        from wair_gym.experts.dataset import MIN_SPLIT_EPISODES

        if self.bc_epochs > 0 and self.expert_episodes < MIN_SPLIT_EPISODES:
            # Cloning splits the dataset by episodes; refused here, not after the experts ran.
            raise ValueError(
                f"--expert-episodes must be at least {MIN_SPLIT_EPISODES} for behaviour cloning "
                f"(training and validation episodes), got {self.expert_episodes}"
            )


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline: which entry point it calls with which arguments."""

    name: str
    """Key in ``stages.json`` and in the printed headers."""
    title: str
    """What the stage does, printed when it runs for the first time."""
    cli: str
    """Module whose ``main(argv) -> int`` runs the stage (imported only when the stage runs)."""
    args: Mapping[str, ArgValue]
    """Flag values (``bc_epochs`` -> ``--bc-epochs 30``): part of the settings."""
    paths: Mapping[str, Path]
    """Flags naming places inside ``--out``. Not part of the settings: where a result lives does
    not change it, and the upstream results they name are covered by ``upstream``."""
    upstream: Mapping[str, str]
    """Settings hash of every stage whose result this one reads."""
    result: Path
    """The file whose presence marks the stage's result as complete."""
    outputs: tuple[Path, ...]
    """Everything the stage writes, moved aside together before a redo."""
    resumable: bool = False
    """The entry point accepts ``--resume`` to continue its own interrupted run."""

    @property
    def settings(self) -> dict[str, Any]:
        """What the hash covers, in its JSON form (as stored in the record)."""
        return to_jsonable({"args": dict(self.args), "upstream": dict(self.upstream)})

    @property
    def hash(self) -> str:
        return config_hash(self.settings)

    def argv(self, resume: bool = False) -> list[str]:
        """The command line: every path and setting as ``--flag value`` (keys are the entry
        point's flags, see :func:`_stage_args`)."""
        argv: list[str] = []
        for key, value in [*self.paths.items(), *self.args.items()]:
            argv += argv_tokens("--" + key.replace("_", "-"), value)
        if resume:
            argv.append("--resume")
        return argv


def _stage_args(flags: Mapping[str, Flags], values: Mapping[str, Any]) -> dict[str, Any]:
    """The entry point's flags (without ``--``, ``_`` for ``-``) of config fields (``field`` or
    ``section.field``) and their values: the stage's arguments, named as its command line names
    them, so that the settings and their hash stay those of the command line."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        section, _, field_name = name.rpartition(".")
        out[flags[section].flag(field_name)[2:].replace("-", "_")] = value
    return out


def _env_kwargs(cfg: PipelineConfig) -> dict[str, Any]:
    # Only when given, so the settings of a run without them are those of earlier releases.
    return {"env_kwargs": dict(cfg.env_kwargs)} if cfg.env_kwargs else {}


def plan(cfg: PipelineConfig) -> list[Stage]:
    """The four stages of ``cfg``, in order, each with its settings resolved."""
    out = Path(cfg.out)
    hashes: dict[str, str] = {}

    def stage(name: str, needs: tuple[str, ...], **kwargs: Any) -> Stage:
        s = Stage(name=name, upstream={n: hashes[n] for n in needs}, **kwargs)
        hashes[name] = s.hash
        return s

    coll_dir, experts, train_dir, eval_dir = (
        out / "collocation", out / "experts.npz", out / "train", out / "eval",
    )
    # float()/int(): a config built in Python with 10 instead of 10.0 must hash the same.
    return [
        stage(
            "collocation", (), title="the paper's optimal thrust wrench",
            cli="wair_gym.cli.collocate",
            args=_stage_args({"": collocation_cli.FLAGS},
                             {"slope_deg": float(cfg.slope_deg), "mu": float(cfg.mu)}),
            paths={"out": coll_dir}, result=coll_dir / "summary.json", outputs=(coll_dir,),
        ),
        stage(
            "experts", (), title="expert dataset (collocation and MPC rollouts)",
            cli="wair_gym.cli.experts",
            args=_stage_args({"": generate.FLAGS}, {
                "env_id": cfg.env_id, **_env_kwargs(cfg), "episodes": int(cfg.expert_episodes),
                "seed": int(cfg.seed)}),
            paths={"out": experts}, result=experts,
            outputs=(experts, experts.with_suffix(".summary.json")),
        ),
        stage(
            "train", ("experts",), title="behaviour cloning, then PPO fine-tuning",
            cli="wair_gym.cli.train",
            args=_stage_args(train_cli.FLAGS, {
                "env_id": cfg.env_id, **_env_kwargs(cfg), "seed": int(cfg.seed),
                "bc.epochs": int(cfg.bc_epochs), "ppo.total_timesteps": int(cfg.ppo_timesteps),
                # The run's own evaluations (cloned, during PPO, final, references) meet as
                # many seeded episodes as the evaluation stage's.
                "bc.eval_episodes": int(cfg.eval_episodes),
                "ppo.eval_episodes": int(cfg.eval_episodes),
                # Short runs keep_best among more than the final policy.
                "ppo.eval_every_steps": QUICK_EVAL_EVERY_STEPS}),
            paths={"experts": experts, "out": train_dir}, result=train_dir / "train_summary.json",
            outputs=(train_dir,), resumable=True,
        ),
        # The collocation baseline plans for itself from slope and mu (both in args) and does not
        # read the collocation stage's folder, so eval reads train only.
        stage(
            "eval", ("train",), title="evaluation against the baselines",
            cli="wair_gym.cli.evaluate",
            args=_stage_args(eval_cli.FLAGS, {
                "env_id": cfg.env_id, "controllers": ("none", "collocation", "mpc", "policy"),
                "scenario.slope_deg": float(cfg.slope_deg), "scenario.mu": float(cfg.mu),
                "scenario.episodes": int(cfg.eval_episodes),
                "scenario.seed": int(cfg.seed) + EVAL_SEED_OFFSET,
                **{"scenario." + k: v for k, v in _env_kwargs(cfg).items()}}),
            paths={"policy": train_dir, "out": eval_dir}, result=eval_dir / "metrics.json",
            outputs=(eval_dir,),
        ),
    ]


STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in plan(PipelineConfig()))


@dataclass(frozen=True)
class StageRecord:
    """One entry of ``stages.json``."""

    status: StageStatus
    """``started`` while running (and after a hard kill), ``failed``, ``interrupted`` (Ctrl-C),
    or ``done``: the only status that lets a rerun skip the stage."""
    hash: str
    """Settings hash the stage ran with."""
    settings: dict[str, Any]
    inputs: dict[str, str] = field(default_factory=dict)
    """``result_id`` of every upstream result the stage read."""
    started: str = ""
    finished: str | None = None
    exit_code: int | None = None
    """Exit code of a failed stage (None when it raised)."""
    result_id: str | None = None
    """Names this particular result (set when done), so that a downstream stage sees that its
    input was redone even when the upstream settings are the same."""

    @classmethod
    def from_dict(cls, where: str, data: Any) -> StageRecord:
        """Parse one record; raise ValueError naming ``where`` and the bad entry."""
        if not isinstance(data, dict):
            raise ValueError(f"{where} must be a JSON object, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"{where} has unknown keys {unknown}; allowed: {', '.join(sorted(names))}")
        if data.get("status") not in STATUSES:
            raise ValueError(
                f"{where}: status {data.get('status')!r} is not one of {', '.join(STATUSES)}"
            )
        for key, kind in (("hash", str), ("settings", dict), ("inputs", dict)):
            if key in data and not isinstance(data[key], kind):
                raise ValueError(f"{where}: {key} must be a {kind.__name__}, got {data[key]!r}")
        if "hash" not in data or "settings" not in data:
            raise ValueError(f"{where} needs hash and settings")
        return cls(**data)


def load_records(path: Path) -> dict[str, StageRecord]:
    """The records of ``stages.json`` (none if the file does not exist); ValueError if unreadable."""
    if not path.is_file():
        return {}
    hint = "fix or delete it (without it every stage is redone)"
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not readable JSON ({exc}); {hint}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a JSON object of stage records; {hint}")
    try:
        return {
            name: StageRecord.from_dict(f"{path}: stage {name!r}", rec)
            for name, rec in data.items() if name in STAGE_NAMES
        }
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{exc}; {hint}") from exc


def save_records(path: Path, records: Mapping[str, StageRecord]) -> None:
    """Write the records atomically, in pipeline order for a reader."""
    ordered = {name: asdict(records[name]) for name in STAGE_NAMES if name in records}
    atomic_write_json(path, ordered, sort_keys=False)


def _show(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, list | tuple):
        return " ".join(map(str, value))
    return str(value)


def describe_changes(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """``bc_epochs: 30 -> 40, experts stage: 1a2b3c4d -> 5e6f7a8b`` between two settings."""
    parts: list[str] = []
    for section in ("args", "upstream"):
        a = old.get(section) if isinstance(old.get(section), dict) else {}
        b = new.get(section) if isinstance(new.get(section), dict) else {}
        for key in [*b, *(k for k in a if k not in b)]:
            if a.get(key) == b.get(key):
                continue
            before, after = _show(a.get(key)), _show(b.get(key))
            if section == "upstream":  # hashes: a prefix tells them apart for a reader
                key, before, after = f"{key} stage", before[:8], after[:8]
            parts.append(f"{key}: {before} -> {after}")
    return ", ".join(parts) or "the record's hash does not match its settings"


@dataclass(frozen=True)
class Decision:
    """What a rerun does with one stage."""

    run: bool
    resume: bool
    message: str
    """Printed after the stage's header."""


def decide(
    stage: Stage, record: StageRecord | None, inputs: Mapping[str, str | None], force: bool
) -> Decision:
    """Skip, redo or resume ``stage``, given its record and the ids of its upstream results."""
    if force:
        return Decision(True, False, "--force, redoing")
    if record is None:
        held = [p for p in stage.outputs if p.exists()]
        if held:
            return Decision(True, False, f"{held[0]} holds results with no stage record (made by "
                            "an older wair-pipeline, or outside it), redoing")
        return Decision(True, False, stage.title)
    if record.hash != stage.hash:
        return Decision(True, False,
                        f"settings changed ({describe_changes(record.settings, stage.settings)}), "
                        "redoing")
    redone = [n for n, rid in inputs.items() if record.inputs.get(n) != rid]
    if redone:
        return Decision(True, False, f"the {', '.join(redone)} stage's result was redone since, "
                        "redoing")
    if record.status != "done":
        what = record.status + (f", exit {record.exit_code}" if record.exit_code is not None else "")
        if stage.resumable and any(p.exists() for p in stage.outputs):
            return Decision(True, True, f"its last run did not finish ({what}), resuming it")
        return Decision(True, False, f"its last run did not finish ({what}), redoing")
    if not stage.result.is_file():
        return Decision(True, False, f"{stage.result} is missing, redoing")
    return Decision(False, False, "done already, skipped (use --force to redo)")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _move_aside(stage: Stage, out: Path) -> Path | None:
    """Move the stage's existing outputs into a new folder under ``DIR/stale``; return it."""
    held = [p for p in stage.outputs if p.exists()]
    if not held:
        return None
    stale = out / STALE_DIR
    stale.mkdir(exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    for n in itertools.count(1):
        # A numbered name when the same stage is moved aside twice within a second.
        dest = stale / (f"{stage.name}-{stamp}" + (f"-{n}" if n > 1 else ""))
        try:
            dest.mkdir()
            break
        except FileExistsError:
            continue
    for p in held:
        p.rename(dest / p.name)  # same file system: a rename, nothing is copied
    return dest


def _exit_code(exc: SystemExit) -> int:
    """An entry point's ``sys.exit`` (argparse errors) as the exit status the shell would see."""
    if exc.code is None:
        return 0
    return exc.code if isinstance(exc.code, int) else 1


def _run_stage(
    stage: Stage, resume: bool, inputs: dict[str, str], records: dict[str, StageRecord], path: Path
) -> int:
    """Run ``stage`` and record how it ended; the ``done`` record is written last."""
    record = StageRecord(status="started", hash=stage.hash, settings=stage.settings,
                         inputs=inputs, started=_now())
    records[stage.name] = record
    # Written before the stage runs so that a rerun after a hard kill knows the settings of the
    # half-written results (and whether training may resume them); "started" never counts as done.
    save_records(path, records)

    def finish(status: StageStatus, exit_code: int | None = None, **extra: Any) -> None:
        records[stage.name] = dataclasses.replace(
            record, status=status, finished=_now(), exit_code=exit_code, **extra
        )
        save_records(path, records)

    try:
        rc = importlib.import_module(stage.cli).main(stage.argv(resume))
    except KeyboardInterrupt:
        finish("interrupted")
        raise
    except SystemExit as exc:
        rc = _exit_code(exc)
    except BaseException:
        finish("failed")
        raise
    if rc == 0 and not stage.result.is_file():
        print(f"wair-pipeline: {stage.name} exited 0 but wrote no {stage.result}", file=sys.stderr)
        rc = 1
    if rc != 0:
        finish("failed", rc)
        return rc
    finish("done", result_id=uuid.uuid4().hex[:16])
    return 0


def run(cfg: PipelineConfig) -> int:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    records_path = out / STAGES_FILE
    try:
        records = load_records(records_path)
    except ValueError as exc:
        print(f"wair-pipeline: error: {exc}", file=sys.stderr)
        return 2
    atomic_write_json(out / "pipeline_config.json", asdict(cfg))
    t0 = time.perf_counter()

    stages = plan(cfg)
    eval_ran = False
    for i, stage in enumerate(stages, 1):
        # Every upstream stage is done at this point (a failure returns below).
        inputs = {n: records[n].result_id or "" for n in stage.upstream}
        decision = decide(stage, records.get(stage.name), inputs, cfg.force)
        print(f"== {i}/{len(stages)} {stage.name}: {decision.message}", flush=True)
        if not decision.run:
            continue
        if not decision.resume:
            moved = _move_aside(stage, out)
            if moved is not None:
                print(f"   old results moved to {moved}", flush=True)
        rc = _run_stage(stage, decision.resume, inputs, records, records_path)
        if rc != 0:
            hint = f"; see {stage.result}" if stage.name == "collocation" else ""
            print(f"wair-pipeline: {stage.name} failed (exit {rc}){hint}; the next run redoes it",
                  file=sys.stderr)
            return rc
        eval_ran = eval_ran or stage.name == "eval"

    if not eval_ran:  # the evaluation prints its table itself when it runs
        from wair_gym.evaluation.reports import to_text

        print(to_text(json.loads(stages[-1].result.read_text())))
    print(f"\nwair-pipeline: finished in {time.perf_counter() - t0:.0f} s; results in {out}")
    return 0


FLAGS = Flags(PipelineConfig, names={"env_id": "--env"},
              metavars={"out": "DIR", "env_id": "ID"},
              help_extra={"force": " Old results are moved to DIR/stale/."})
"""The config's flags (``bc_epochs`` -> ``--bc-epochs``)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="wair-pipeline",
        description=command_summary(__doc__) + " --out is locked while a run writes it.",
    )
    FLAGS.add_to(ap)
    add_overwrite_flag(ap, "a DIR of files no wair-pipeline run wrote")
    return ap


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg: PipelineConfig = FLAGS.build(args)
        # The stages' own folders are locked by the stages; this keeps a second pipeline from
        # interleaving its stage records and stale moves with this one's.
        lock = OutputDir(cfg.out, command="wair-pipeline",
                         marker=("pipeline_config.json", STAGES_FILE),
                         overwrite=args.overwrite).open()
    except ValueError as exc:  # OutputDirError included
        return report(parser.prog, str(exc))
    with lock:
        return run(cfg)


if __name__ == "__main__":
    sys.exit(main())
