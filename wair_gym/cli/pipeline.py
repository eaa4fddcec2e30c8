"""``wair-pipeline``: the main job, the comparison of learning with the paper's optimiser.

By default (``--preset robust``) it shows what learning adds: on the robust task (ground
friction, slope, mass, thrust gain, EDF lag, pushes and sensor noise that nobody tells the
controllers) it rolls out the collocation and MPC experts, clones them onto a PPO policy,
refines it with DAgger (the MPC labels the states the policy visits) and fine-tunes it with PPO,
then evaluates every controller on the same seeded episodes of the robust suite, the paper's
headline ramp and a mix of disturbances no suite trains on, and prints one table: none,
collocation, MPC, the cloned policy and the fine-tuned policy, by success, thrust energy and
smallest normal force (also ``DIR/comparison.md``, ``DIR/comparison.json`` and
``DIR/comparison.png``). ``--preset headline`` is the quick nominal run on the paper's scenario,
where cloning already matches the optimiser. ``--preset robust3d`` is the same recipe in 3-D
(``WairHusky3D-v3`` on the 3-D robust task, ramps turned 0-30 deg; the ``comparison3d`` suite).

The baselines' evaluation reads nothing upstream and, with a suite, not the training seed:
``--baselines-from DIR`` copies those of another run folder whose baselines stage has the same
settings instead of running the planners again (a second training seed; refused before any
work otherwise).

Stages: 1. the paper's collocation solve (its plots); 2. the expert dataset; 3. cloning, DAgger
and PPO; 4. the baselines' evaluation; 5. the policies' evaluation. Each writes into its own
place under ``--out`` and runs its command's entry point with an argument list built once from
the pipeline's settings. A stage's *settings* are exactly what determines its result: the
values of those arguments (not the paths inside ``--out``, nor how many processes do the work)
and the settings hashes of the stages whose results it reads. ``DIR/stages.json`` keeps one
record per stage: its settings, their hash, its status and when it started and finished; only a
stage that finished with exit code 0 and wrote its result is recorded ``done``.

A rerun skips a stage whose record is ``done`` with the same settings hash and whose result is
there. It redoes a stage whose settings changed (printing which), whose upstream result was
redone since, whose last run failed or was interrupted, or whose results have no record: the old
results are first moved to ``DIR/stale/`` so nothing old is mixed into the new ones. Since a
stage's settings contain its upstream hashes, a change redoes every stage after it too. The
training stage continues its own interrupted run (``--resume``) when its settings and inputs
are unchanged. ``--force`` redoes every stage. Each stage's own output (solver logs, progress
bars) goes to ``DIR/logs/<stage>.log``; the terminal shows one line per stage with its time
and an estimate of what is left (``--verbose`` shows the stages' output instead).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import itertools
import json
import os
import shutil
import sys
import threading
import time
import uuid
from collections.abc import Iterator, Mapping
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
    workers_rule,
)
from wair_gym.core.validation import check_choice, integer_rule
from wair_gym.envs.registration import wair_env_id_rule
from wair_gym.evaluation import comparison as cmp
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


ROBUST_ENV_KWARGS: dict[str, Any] = {
    "domain_randomization": "robust", "reward_weights": {"thrust_effort": -60.0},
}
"""The robust preset's task: the robust domain randomisation, and thrust priced three times
v1's (the efficiency term at -60 keeps a fine-tuned policy's thrust near the planners')."""


ROBUST_3D_ENV_KWARGS: dict[str, Any] = {
    "domain_randomization": "robust3d", "reward_weights": {"thrust_effort": -60.0},
}
"""The 3-D preset's task: the robust task on ramps turned 0-30 deg, thrust priced as in the
robust preset (WairHusky3D-v3's reward adds roll and the fans' limits)."""


@dataclass(frozen=True)
class Preset:
    """What a preset sets: every budget and the evaluation (flags given override them)."""

    description: str
    env_id: str
    """Environment id of the experts, the training and the evaluation."""
    env_kwargs: dict[str, Any]
    """Environment keyword arguments of the experts and the training."""
    expert_episodes: int
    expert_mu_range: tuple[float, float] | None
    """Friction the experts' scenarios draw (None: wair-experts' default)."""
    bc_epochs: int
    dagger_rounds: int
    ppo_timesteps: int
    train_eval_episodes: int
    """The training run's own seeded evaluation episodes (keep_best chooses on them)."""
    train_eval_every_steps: int
    keep_best_by: str
    suite: str | None
    """The built-in evaluation suite (None: the headline scenario alone)."""
    eval_episodes: int | None
    """Evaluation episodes per controller of every scenario (None: the suite's own)."""
    expected_s: dict[str, float]
    """Roughly how long each stage takes on 2 cores, warm (the terminal's estimate of what is
    left until a stage has run once in this folder; then its last time there)."""


PRESETS: dict[str, Preset] = {
    "robust": Preset(
        description="the robust task: experts, cloning, DAgger and PPO there, and the comparison "
        "on the robust suite, the headline and unseen disturbances",
        env_id="WairHusky-v1", env_kwargs=ROBUST_ENV_KWARGS, expert_episodes=16, expert_mu_range=(0.35, 0.35),
        bc_epochs=50, dagger_rounds=2, ppo_timesteps=204_800, train_eval_episodes=30,
        train_eval_every_steps=20_480, keep_best_by="success", suite="comparison",
        eval_episodes=10,
        expected_s={"collocation": 10, "experts": 75, "train": 200, "baselines": 200,
                    "policies": 60},
    ),
    "headline": Preset(
        description="the paper's scenario only: a quick nominal run where cloning already "
        "matches the optimiser",
        env_id="WairHusky-v1", env_kwargs={}, expert_episodes=16, expert_mu_range=None,
        bc_epochs=50, dagger_rounds=0,
        ppo_timesteps=20_480, train_eval_episodes=5, train_eval_every_steps=10_000,
        keep_best_by="return", suite=None, eval_episodes=5,
        expected_s={"collocation": 15, "experts": 40, "train": 60, "baselines": 30,
                    "policies": 10},
    ),
    "robust3d": Preset(
        description="the 3-D robust task (ramps turned 0-30 deg): experts, cloning, DAgger with "
        "the 3-D MPC as labeller and PPO there, and the comparison on the 3-D robust suite, the "
        "headline and the turned ramps",
        env_id="WairHusky3D-v3", env_kwargs=ROBUST_3D_ENV_KWARGS, expert_episodes=16,
        expert_mu_range=(0.35, 0.35), bc_epochs=50, dagger_rounds=1, ppo_timesteps=1_228_800,
        train_eval_episodes=20, train_eval_every_steps=40_960, keep_best_by="success",
        suite="comparison3d", eval_episodes=None,
        expected_s={"collocation": 10, "experts": 300, "train": 1000, "baselines": 2400,
                    "policies": 200},
    ),
}
"""The pipeline's presets (``--preset``)."""


@dataclass(frozen=True)
class PipelineConfig:
    """Budgets and scenario of the pipeline (unset budgets: the preset's)."""

    out: str = "results"
    """Output folder: DIR/experts.npz, DIR/train/ and DIR/eval/ are where wair-train, wair-eval and wair-export look by default, so each command's default input is the pipeline's output."""
    preset: str = "robust"
    """robust: the comparison on the robust task (the main job); headline: the quick nominal run on the paper's scenario; robust3d: the comparison on the 3-D robust task (WairHusky3D-v3, ramps turned 0-30 deg)."""
    env_id: str | None = None
    """Environment id of the experts, the training and the evaluation (none: the preset's, WairHusky-v1 or for robust3d WairHusky3D-v3)."""
    env_kwargs: dict[str, Any] | None = None
    """Environment keyword arguments of the experts and the training (none: the preset's)."""
    slope_deg: float = 30.0
    """Incline of the headline scenario and of the collocation solve, degrees."""
    mu: float = 0.35
    """Friction coefficient of the headline scenario and of the collocation solve."""
    expert_episodes: int | None = None
    """Expert episodes in the dataset (none: the preset's)."""
    bc_epochs: int | None = None
    """Behaviour-cloning epochs (none: the preset's)."""
    dagger_rounds: int | None = None
    """DAgger rounds after cloning, the MPC labelling (none: the preset's)."""
    ppo_timesteps: int | None = None
    """PPO fine-tuning environment steps (none: the preset's)."""
    eval_episodes: int | None = None
    """Evaluation episodes per controller of every scenario (none: the preset's; the robust preset's suite sets its own)."""
    seed: int = 0
    """Seed of the experts and the training (the evaluation's episodes are the suite's, the same for every seed)."""
    workers: int = 0
    """Worker processes of the expert roll-outs, DAgger and the evaluation (0: every core); the results are the same."""
    force: bool = False
    """Redo every stage, whatever its record says."""
    verbose: bool = False
    """Show each stage's own output (solver logs, progress bars) instead of writing it to DIR/logs/."""
    baselines_from: str | None = None
    """A pipeline folder whose baselines stage ran with the same settings (another training seed's, say): its results are copied instead of evaluated again; refused before any work if its settings differ."""

    def __post_init__(self) -> None:
        check_choice("preset", self.preset, tuple(PRESETS))
        if self.env_id is not None:
            wair_env_id_rule("env_id", self.env_id)
        if self.env_kwargs is not None:
            env_kwargs_rule("env_kwargs", self.env_kwargs)
            for key in ("slope_deg", "mu"):
                if key in self.env_kwargs:
                    # The headline scenario sets them; the experts and training draw their own.
                    raise ValueError(
                        f"env_kwargs may not set {key!r}: use --{key.replace('_', '-')}"
                    )
        slope_deg_rule("slope_deg", self.slope_deg)
        mu_rule("mu", self.mu)
        r = self.resolved
        episodes_rule("expert_episodes", r.expert_episodes)
        if r.eval_episodes is not None:
            episodes_rule("eval_episodes", r.eval_episodes)
        # The bounds of wair-train's bc.epochs, dagger.rounds and ppo.total_timesteps.
        integer_rule(0, 1_000_000)("bc_epochs", r.bc_epochs)
        integer_rule(0, 100)("dagger_rounds", r.dagger_rounds)
        integer_rule(0, 10**10)("ppo_timesteps", r.ppo_timesteps)
        seed_rule("seed", self.seed)
        workers_rule("workers", self.workers)
        from wair_gym.experts.dataset import MIN_SPLIT_EPISODES

        if r.bc_epochs > 0 and r.expert_episodes < MIN_SPLIT_EPISODES:
            # Cloning splits the dataset by episodes; refused here, not after the experts ran.
            raise ValueError(
                f"--expert-episodes must be at least {MIN_SPLIT_EPISODES} for behaviour cloning "
                f"(training and validation episodes), got {r.expert_episodes}"
            )
        if r.dagger_rounds > 0 and r.bc_epochs == 0:
            raise ValueError("--dagger-rounds needs behaviour cloning first (--bc-epochs > 0)")

    @property
    def env(self) -> str:
        """The environment id: the one given, else the preset's."""
        return self.env_id if self.env_id is not None else PRESETS[self.preset].env_id

    @property
    def resolved(self) -> Preset:
        """The preset with every budget given here put in."""
        p = PRESETS[self.preset]
        given = {
            "env_id": self.env_id, "env_kwargs": self.env_kwargs, "expert_episodes": self.expert_episodes,
            "bc_epochs": self.bc_epochs, "dagger_rounds": self.dagger_rounds,
            "ppo_timesteps": self.ppo_timesteps, "eval_episodes": self.eval_episodes,
        }
        return dataclasses.replace(p, **{k: v for k, v in given.items() if v is not None})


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
    paths: Mapping[str, Path | tuple[Path, ...]]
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
    work: Mapping[str, ArgValue] = field(default_factory=dict)
    """Flags of how the work is done (worker processes), not of its result: not settings."""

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
        for key, value in [*self.paths.items(), *self.args.items(), *self.work.items()]:
            if isinstance(value, tuple) and value and isinstance(value[0], Path):
                value = tuple(str(v) for v in value)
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


def _env_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    # Only when given, so the settings of a run without them are those of earlier releases.
    return {"env_kwargs": dict(env_kwargs)} if env_kwargs else {}


def policy_files_evaluated(train_dir: Path, dagger_rounds: int) -> dict[str, Path]:
    """The two policies the comparison shows, by role: the cloned one PPO starts from (after
    DAgger when it ran) and the fine-tuned one."""
    from wair_gym.runs.run_folder import BC_POLICY, DAGGER_POLICY, FINAL_POLICY, artefact_path

    cloned = DAGGER_POLICY if dagger_rounds > 0 else BC_POLICY
    return {"cloned": train_dir / artefact_path(cloned).name,
            "fine-tuned": train_dir / artefact_path(FINAL_POLICY).name}


def plan(cfg: PipelineConfig) -> list[Stage]:
    """The stages of ``cfg``, in order, each with its settings resolved."""
    out = Path(cfg.out)
    r = cfg.resolved
    hashes: dict[str, str] = {}

    def stage(name: str, needs: tuple[str, ...], **kwargs: Any) -> Stage:
        s = Stage(name=name, upstream={n: hashes[n] for n in needs}, **kwargs)
        hashes[name] = s.hash
        return s

    coll_dir, experts, train_dir, eval_dir = (
        out / "collocation", out / "experts.npz", out / "train", out / "eval",
    )
    work = {"workers": int(cfg.workers)}
    suite: dict[str, Any] = {}
    if r.suite is not None:
        # The suite's own episodes and seeds: the same for every controller and training seed.
        evaluation: dict[str, Any] = {}
        if r.eval_episodes is not None:  # with --suite: every scenario's episodes
            evaluation["scenario.episodes"] = int(r.eval_episodes)
        suite = {"suite": r.suite}  # a flag of its own, not a field's
    else:
        evaluation = {
            "scenario.slope_deg": float(cfg.slope_deg), "scenario.mu": float(cfg.mu),
            "scenario.episodes": int(r.eval_episodes or 1),
            "scenario.seed": int(cfg.seed) + EVAL_SEED_OFFSET,
            **{"scenario." + k: v for k, v in _env_kwargs(r.env_kwargs).items()},
        }
    experts_args: dict[str, Any] = {
        "env_id": cfg.env, **_env_kwargs(r.env_kwargs), "episodes": int(r.expert_episodes),
        "seed": int(cfg.seed),
    }
    if r.expert_mu_range is not None:
        experts_args["mu_range"] = tuple(float(m) for m in r.expert_mu_range)
    train_args: dict[str, Any] = {
        "env_id": cfg.env, **_env_kwargs(r.env_kwargs), "seed": int(cfg.seed),
        "bc.epochs": int(r.bc_epochs), "ppo.total_timesteps": int(r.ppo_timesteps),
        # The run's own evaluations (cloned, during PPO, final) choose the final policy.
        "bc.eval_episodes": int(r.train_eval_episodes),
        "ppo.eval_episodes": int(r.train_eval_episodes),
        "ppo.eval_every_steps": int(r.train_eval_every_steps),
    }
    if r.dagger_rounds > 0:
        train_args["dagger.rounds"] = int(r.dagger_rounds)
    if r.keep_best_by != "return":
        train_args["ppo.keep_best_by"] = r.keep_best_by
    if r.suite is not None:
        # The baselines are evaluated once, by the baselines stage, not by every training run.
        train_args["ppo.reference_controllers"] = ()
    policies = policy_files_evaluated(train_dir, r.dagger_rounds)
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
            args=_stage_args({"": generate.FLAGS}, experts_args),
            paths={"out": experts}, result=experts,
            outputs=(experts, experts.with_suffix(".summary.json")), work=work,
        ),
        stage(
            "train", ("experts",),
            title="behaviour cloning, " + ("DAgger, " if r.dagger_rounds else "") + "then PPO",
            cli="wair_gym.cli.train",
            args=_stage_args(train_cli.FLAGS, train_args),
            paths={"experts": experts, "out": train_dir}, result=train_dir / "train_summary.json",
            outputs=(train_dir,), resumable=True,
            work={"dagger_workers": int(cfg.workers)} if r.dagger_rounds else {},
        ),
        # The collocation baseline plans for itself from each episode's ramp and does not read
        # the collocation stage's folder, so the baselines read nothing upstream.
        stage(
            "baselines", (), title="the baselines' evaluation (no thrust, collocation, MPC)",
            cli="wair_gym.cli.evaluate",
            args={**_stage_args(eval_cli.FLAGS, {
                "env_id": cfg.env, "controllers": ("none", "collocation", "mpc"),
                **evaluation}), **suite},
            paths={"out": eval_dir / "baselines"},
            result=eval_dir / "baselines" / "metrics.json", outputs=(eval_dir / "baselines",),
            work=work,
        ),
        stage(
            "policies", ("train",), title="the policies' evaluation (cloned, fine-tuned)",
            cli="wair_gym.cli.evaluate",
            args={**_stage_args(eval_cli.FLAGS, {
                "env_id": cfg.env, "controllers": ("policy",), **evaluation}), **suite},
            paths={"policy": tuple(policies.values()), "out": eval_dir / "policies"},
            result=eval_dir / "policies" / "metrics.json", outputs=(eval_dir / "policies",),
            work=work,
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


LOGS_DIR = "logs"
"""Where each stage's own output goes, one file per stage (``DIR/logs/<stage>.log``)."""
COMPILE_EXPECTED_S = 90.0
"""Roughly how long the first compile of the environment's kernels takes on 2 cores (added to
the estimate of the first stage that steps an environment when they are not cached)."""


def _minutes(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 60}:{s % 60:02d}"


class _StageLine:
    """One terminal line for a running stage: its elapsed time and an estimate of what is left,
    rewritten in place every second on a terminal, every minute elsewhere (a CI log)."""

    def __init__(self, label: str, expected_s: float, fd: int) -> None:
        self.label, self.expected_s, self.fd = label, expected_s, fd
        self.t0 = time.perf_counter()
        self.tty = os.isatty(fd)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, daemon=True)

    def text(self) -> str:
        elapsed = time.perf_counter() - self.t0
        left = self.expected_s - elapsed
        eta = f"about {_minutes(left)} left" if left > 0 else "taking longer than usual"
        return f"{self.label}: {_minutes(elapsed)} elapsed, {eta}"

    def _write(self, text: str) -> None:
        os.write(self.fd, text.encode())

    def _tick(self) -> None:
        interval = 1.0 if self.tty else 60.0
        while not self._stop.wait(interval):
            self._write(f"\r{self.text():<78}" if self.tty else self.text() + "\n")

    def __enter__(self) -> _StageLine:
        if self.tty:
            self._write(f"{self.text():<78}")
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        elapsed = _minutes(time.perf_counter() - self.t0)
        end = "\r" if self.tty else ""
        self._write(f"{end}{self.label}: done in {elapsed}".ljust(80 if self.tty else 0) + "\n")


@contextlib.contextmanager
def _stage_output(log: Path | None) -> Iterator[int]:
    """Inside the block the stage's output (Python's and the C libraries', e.g. IPOPT's) goes
    to ``log``; yields a descriptor of the terminal for the pipeline's own line. ``log`` None:
    the output stays on the terminal."""
    sys.stdout.flush()
    sys.stderr.flush()
    terminal = os.dup(2)
    if log is None:
        try:
            yield terminal
        finally:
            os.close(terminal)
        return
    log.parent.mkdir(parents=True, exist_ok=True)
    saved = os.dup(1), os.dup(2)
    with log.open("ab") as fh, log.open("a", buffering=1) as text:
        os.dup2(fh.fileno(), 1)
        os.dup2(fh.fileno(), 2)
        try:
            # Python's own streams too: they may not be the descriptors (a test's capture).
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield terminal
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in (*saved, terminal):
                os.close(fd)


def _expected_s(stage: Stage, record: StageRecord | None, preset: Preset, first_env: bool) -> float:
    """How long ``stage`` will roughly take: its last finished run in this folder, else the
    preset's figure (plus the kernels' compile for the first stage that steps an env)."""
    if record is not None and record.status == "done" and record.finished and record.started:
        with contextlib.suppress(ValueError):
            return (datetime.fromisoformat(record.finished)
                    - datetime.fromisoformat(record.started)).total_seconds()
    from wair_gym._compiled.jit import kernels_cached

    compile_s = COMPILE_EXPECTED_S if first_env and not kernels_cached() else 0.0
    return preset.expected_s.get(stage.name, 60.0) + compile_s


COMPARISON = "comparison"
"""The comparison's files in ``--out``: .json, .md and .png."""


def write_comparison(cfg: PipelineConfig, out: Path) -> dict[str, Any]:
    """The table of every controller on every scenario, from the two evaluations' metrics,
    written as ``DIR/comparison.{json,md,png}``."""
    eval_dir = out / "eval"
    baselines = cmp.scenario_metrics(eval_dir / "baselines" / "metrics.json")
    policies = cmp.scenario_metrics(eval_dir / "policies" / "metrics.json")
    names = {n for rows in policies.values() for n in rows}
    roles = {n: "fine-tuned" if n.endswith(":final") else "cloned" for n in names}
    comparison = cmp.compare(baselines, policies, roles)
    r = cfg.resolved
    meta = {
        "title": f"wair-pipeline --preset {cfg.preset} --seed {cfg.seed}: {cfg.env}",
        "preset": cfg.preset, "seed": cfg.seed, "env_id": cfg.env,
        "env_kwargs": r.env_kwargs, "written": _now(), "config": asdict(cfg),
    }
    cmp.write(comparison, meta, out, COMPARISON)
    return comparison


BASELINES = "baselines"


def reusable_baselines(cfg: PipelineConfig, stage: Stage) -> StageRecord:
    """The record of ``cfg.baselines_from``'s baselines stage if it is done with ``stage``'s
    settings and its result is there; else a one-line ValueError saying why not."""
    src = Path(str(cfg.baselines_from))
    where = f"--baselines-from {src}"
    if src.resolve() == Path(cfg.out).resolve():
        raise ValueError(f"{where} is --out itself")
    record = load_records(src / STAGES_FILE).get(BASELINES)
    if record is None or record.status != "done":
        raise ValueError(f"{where} has no finished baselines stage ({src / STAGES_FILE})")
    if record.hash != stage.hash:
        raise ValueError(
            f"{where} ran its baselines with other settings "
            f"({describe_changes(record.settings, stage.settings)})"
        )
    if not (src / stage.result.relative_to(cfg.out)).is_file():
        raise ValueError(f"{where} lacks {stage.result.relative_to(cfg.out)}")
    return record


def copy_baselines(cfg: PipelineConfig, stage: Stage, record: StageRecord,
                   records: dict[str, StageRecord], path: Path) -> None:
    """Copy the checked baselines of ``cfg.baselines_from`` into ``--out`` (whole, or not at
    all: into a temporary sibling, then renamed) and record them as this folder's, with the
    source's result id (the same result)."""
    folder = stage.outputs[0]
    src = Path(str(cfg.baselines_from)) / folder.relative_to(cfg.out)
    tmp = folder.with_name(folder.name + ".copying")
    shutil.rmtree(tmp, ignore_errors=True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(src, tmp)
    tmp.rename(folder)
    records[stage.name] = dataclasses.replace(
        record, started=_now(), finished=_now(), inputs={},
    )
    save_records(path, records)


def run(cfg: PipelineConfig) -> int:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    records_path = out / STAGES_FILE
    try:
        records = load_records(records_path)
        stages = plan(cfg)
        reused = (
            reusable_baselines(cfg, next(s for s in stages if s.name == BASELINES))
            if cfg.baselines_from is not None else None
        )
    except ValueError as exc:
        print(f"wair-pipeline: error: {exc}", file=sys.stderr)
        return 2
    atomic_write_json(out / "pipeline_config.json", asdict(cfg))
    t0 = time.perf_counter()
    preset = cfg.resolved
    print(f"wair-pipeline: preset {cfg.preset} ({preset.description}); results in {out}",
          flush=True)

    for i, stage in enumerate(stages, 1):
        # Every upstream stage is done at this point (a failure returns below).
        inputs = {n: records[n].result_id or "" for n in stage.upstream}
        previous = records.get(stage.name)
        decision = decide(stage, previous, inputs, cfg.force)
        label = f"[{i}/{len(stages)}] {stage.name}"
        print(f"{label}: {decision.message}", flush=True)
        if not decision.run:
            continue
        if not decision.resume:
            moved = _move_aside(stage, out)
            if moved is not None:
                print(f"   old results moved to {moved}", flush=True)
        if stage.name == BASELINES and reused is not None:
            copy_baselines(cfg, stage, reused, records, records_path)
            print(f"   copied from {cfg.baselines_from} (the same settings)", flush=True)
            continue
        log = None if cfg.verbose else out / LOGS_DIR / f"{stage.name}.log"
        expected = _expected_s(stage, previous, preset, first_env=stage.name == "experts")
        with _stage_output(log) as terminal:
            if cfg.verbose:
                rc = _run_stage(stage, decision.resume, inputs, records, records_path)
            else:
                with _StageLine(label, expected, terminal):
                    rc = _run_stage(stage, decision.resume, inputs, records, records_path)
        if rc != 0:
            where = f"; its output is in {log}" if log is not None else ""
            print(f"wair-pipeline: {stage.name} failed (exit {rc}){where}; the next run redoes "
                  "it", file=sys.stderr)
            return rc

    comparison = write_comparison(cfg, out)
    print()
    print(cmp.to_text(comparison))
    print(f"\nwair-pipeline: finished in {_minutes(time.perf_counter() - t0)}; the comparison is "
          f"in {out / COMPARISON}.md and .png, each stage's output in {out / LOGS_DIR}")
    return 0


FLAGS = Flags(PipelineConfig, names={"env_id": "--env"},
              metavars={"out": "DIR", "env_id": "ID"},
              choices={"preset": tuple(PRESETS)},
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
