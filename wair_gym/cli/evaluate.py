"""wair-eval: seeded episodes of baselines and trained policies through a WairHusky environment.

    wair-eval --controller none collocation mpc --slope-deg 30 --mu 0.35 --episodes 5 --out DIR
    wair-eval --suite headline --controller none collocation mpc --policy RUN [RUN ...] --out DIR
    wair-eval --suite robust|sweep|SUITE.yaml --controller collocation mpc --out DIR

Every controller meets the same episodes (episode i of a scenario resets with its seed + i).
--policy takes training run folders or files in them (final_policy.zip, bc_policy.zip,
dagger_policy.zip, checkpoints/latest.json, ...), or an entry of the policy zoo (policies/<name>
of a clone: final_policy.json and its .safetensors); each policy is named policy:<run>:<kind> in
every output. A scenario's folder (DIR itself for one scenario, DIR/<scenario>/ for several)
gets metrics.json (every metric's mean, std, min and max per controller, the episode return
included), episodes.json, metrics.csv, metrics.md (a table with its caption), comparison.png
and with --video an MP4 of the first episode per controller; a suite of several scenarios adds
the combined metrics.json, metrics.csv and metrics.md in DIR. DIR/config.json records the run.

DIR is locked while a run writes it, and a run's files appear there together when it finishes
(wair_gym.runs.output_dir): a folder holding another configuration's results, or files no
wair-eval run wrote, is refused unless --overwrite, which replaces them (the previous run's files
are removed).

A policy is loaded from the run's safe artefact (final_policy.json and its .safetensors; nothing
is unpickled) and refused when it was trained on another --env. A run folder with only the SB3
zip and pickles is refused unless --trust-pickle (which loads them: unpickling can run code, so
only for folders one trusts); wair-export RUN --format safe --trust-pickle converts such a run once.
"""

from __future__ import annotations

import os

# Videos render headless. Set before mujoco is imported (it picks its GL backend then); a
# backend the user chose is kept.
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from wair_gym.cli.flags import Flags, add_flag, add_overwrite_flag, plain_help, plain_text
from wair_gym.controllers import BASELINES, make_baseline
from wair_gym.controllers.base import Controller
from wair_gym.core.field_docs import field_docs
from wair_gym.core.quantities import resolve_workers, workers_rule
from wair_gym.envs.randomization import TASKS
from wair_gym.envs.registration import wair_env_id_rule
from wair_gym.evaluation.policy_files import (
    PolicySpec,
    name_policies,
    policy_files,
    resolve_policy,
)
from wair_gym.evaluation.reports import ScenarioResults, to_csv, to_markdown, to_text
from wair_gym.evaluation.runner import ControllerResult, run_episodes
from wair_gym.evaluation.suites import SUITES, Scenario, Suite, load_suite
from wair_gym.runs.atomic import atomic_write_json, atomic_write_text
from wair_gym.runs.output_dir import OutputDir
from wair_gym.runs.run_folder import POLICY_KIND_METAVAR, check_policy_kind

CONTROLLERS: tuple[str, ...] = (*BASELINES, "policy")
"""Names --controller takes; ``policy`` marks where the --policy ones run."""


def _default_suite() -> Suite:
    return Suite(name="custom", scenarios=(Scenario(),))


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run (saved as config.json beside its results)."""

    controllers: tuple[str, ...] = ("none", "collocation")
    """Controllers to run: none (trot only), collocation (open-loop plan), mpc (receding horizon); policy marks where the --policy ones run (last when it is not named)."""
    policies: tuple[PolicySpec, ...] = ()
    """Trained policies: training run folders or files in them, each with its name in the outputs."""
    env_id: str = "WairHusky-v1"
    """Registered environment id."""
    suite: Suite = field(default_factory=_default_suite)
    """The scenarios: a built-in suite (headline, robust, comparison, sweep, turned), a YAML file, or one scenario from the scenario flags."""
    trust_pickle: bool = False
    """Load the policies' SB3 zips and pickled normalisation (they can run code when unpickled) instead of their safe artefacts; only for run folders one trusts."""
    video: bool = False
    """Write an MP4 of each controller's first episode per scenario (rendered in software, slowly: off by default)."""
    out: str = "results/eval"
    """Output folder (see the description above)."""
    workers: int = 0
    """Worker processes the episodes of each controller are spread over (0: every core this process may use; 1: none); the results are the same."""

    def __post_init__(self) -> None:
        workers_rule("--workers", self.workers)
        if not self.controllers:
            raise ValueError("--controller needs at least one of " + ", ".join(CONTROLLERS))
        seen: set[str] = set()
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ValueError(f"--controller {c!r} is not one of {', '.join(CONTROLLERS)}")
            if c in seen:
                raise ValueError(f"--controller names {c!r} twice")
            seen.add(c)
        if "policy" in self.controllers and not self.policies:
            raise ValueError(
                "--controller policy needs --policy RUN_OR_FILE (without it: "
                f"{DEFAULT_POLICY_RUN}, wair-train's default --out, which does not exist)"
            )
        wair_env_id_rule("--env", self.env_id)
        for s in self.suite.scenarios:
            s.check_env(self.env_id, f"scenario {s.name!r}")

    def runs(self) -> list[tuple[str, PolicySpec | None]]:
        """(output name, policy or None) of every controller, in the order they run."""
        names = list(self.controllers)
        if self.policies and "policy" not in names:
            names.append("policy")
        out: list[tuple[str, PolicySpec | None]] = []
        for n in names:
            if n == "policy":
                out += [(p.name, p) for p in self.policies]
            else:
                out.append((n, None))
        return out


def load_policy_controller(spec: PolicySpec, env_id: str, trust_pickle: bool) -> Controller:
    """The policy's controller; ValueError naming the argument and the file when it cannot be
    loaded (missing, corrupt, not a policy, trained on another env, or only pickles without
    ``trust_pickle``)."""
    from wair_gym.controllers.policy import PolicyController
    from wair_gym.runs.run_folder import policy_files as run_policy_files

    try:
        files = run_policy_files(spec.run_dir, spec.kind)
    except (ValueError, FileNotFoundError):
        files = None  # a missing checkpoint or manifest: said below, by the loader
    if files is not None and not files.artefact.is_file() and not files.model.is_file():
        raise ValueError(
            f"--policy {spec.given!r} holds no {spec.kind} policy: neither {files.artefact.name} "
            f"(the safe artefact, beside its .safetensors) nor {files.model.name}"
        )
    try:
        return PolicyController(spec.run_dir, which=spec.kind, trust_pickle=trust_pickle,
                                env_id=env_id)
    except Exception as exc:  # a corrupt file fails anywhere in zip, pickle or torch loading
        reason = (str(exc).splitlines() or [""])[0] or type(exc).__name__
        raise ValueError(
            f"--policy {spec.given!r}: cannot load the {spec.kind} policy of the run from "
            f"{' with '.join(policy_files(spec, trust_pickle))}: {reason}"
        ) from exc


def file_stem(name: str) -> str:
    """A controller name as part of a file name (``policy:run:final`` -> ``policy_run_final``)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_")


def scenario_title(s: Scenario, env_id: str) -> str:
    return (f"{s.name}: {s.describe()}; {s.episodes} seeded episodes per controller "
            f"({s.seeds()}), {env_id}")


def _write_scenario(folder: Path, scenario: Scenario, env_id: str,
                    results: list[ControllerResult]) -> ScenarioResults:
    from wair_gym.evaluation.plots import plot_comparison

    summaries = {r.name: r.summary for r in results}
    table = ScenarioResults(scenario, summaries)
    atomic_write_json(folder / "metrics.json", summaries)
    atomic_write_json(folder / "episodes.json", {r.name: r.episodes for r in results})
    atomic_write_text(folder / "metrics.csv", to_csv([table]))
    atomic_write_text(folder / "metrics.md", to_markdown([table], env_id))
    plot_comparison(results, scenario_title(scenario, env_id), folder / "comparison.png")
    return table


def controller_factories(cfg: EvalConfig) -> dict[str, Callable[[], Controller]]:
    """What a worker process makes each controller of ``cfg`` with, by output name."""
    return {
        name: partial(make_baseline, name) if spec is None
        else partial(load_policy_controller, spec, cfg.env_id, cfg.trust_pickle)
        for name, spec in cfg.runs()
    }


def build_controllers(cfg: EvalConfig) -> dict[str, Controller]:
    """Every controller of ``cfg`` by output name; policies are loaded here, so a bad one fails
    before any folder is written or any episode runs."""
    return {
        name: make_baseline(name) if spec is None
        else load_policy_controller(spec, cfg.env_id, cfg.trust_pickle)
        for name, spec in cfg.runs()
    }


def evaluate(
    cfg: EvalConfig,
    out_dir: OutputDir,
    progress: bool = True,
    controllers: dict[str, Controller] | None = None,
) -> list[ScenarioResults]:
    """Run every controller of ``cfg`` (``controllers``: those :func:`build_controllers` made)
    on every scenario and stage the outputs in ``out_dir`` (committed by the caller)."""
    runs = cfg.runs()
    if controllers is None:
        controllers = build_controllers(cfg)
    factories = controller_factories(cfg)
    workers = resolve_workers(cfg.workers)
    stems: dict[str, str] = {}
    for name, _ in runs:
        stem = file_stem(name)
        # Names that differ only in characters a file name drops are told apart by a trailing _.
        while stem in stems.values():
            stem += "_"
        stems[name] = stem
    scenarios = cfg.suite.scenarios
    many = len(scenarios) > 1
    tables = []
    for k, scenario in enumerate(scenarios, 1):
        folder = out_dir.staging / scenario.name if many else out_dir.staging
        if progress:
            print(f"[{k}/{len(scenarios)}] {scenario_title(scenario, cfg.env_id)}", flush=True)
        kwargs = scenario.env_kwargs_resolved()
        results = []
        for name, _ in runs:
            video = folder / f"video_{stems[name]}.mp4" if cfg.video else None
            results.append(run_episodes(controllers[name], cfg.env_id, kwargs, scenario.episodes,
                                        scenario.seed, progress=progress, name=name,
                                        video_path=video, workers=workers,
                                        factory=factories[name]))
        tables.append(_write_scenario(folder, scenario, cfg.env_id, results))
    if many:
        atomic_write_json(out_dir.staging / "metrics.json",
                          {t.scenario.name: t.summaries for t in tables})
        atomic_write_text(out_dir.staging / "metrics.csv", to_csv(tables))
        atomic_write_text(out_dir.staging / "metrics.md",
                          to_markdown(tables, cfg.env_id, cfg.suite))
    return tables


# --- command line -------------------------------------------------------------------------------

_SCENARIO_FLAGS: dict[str, str] = {
    "task": "--task", "slope_deg": "--slope-deg", "mu": "--mu", "ground_mu": "--ground-mu",
    "body_mass_scale": "--mass-scale", "push_force_N": "--push-N", "episodes": "--episodes",
    "seed": "--seed", "env_kwargs": "--env-kwargs",
}
"""Scenario fields settable by flag (the short names of disturbances kept from earlier releases)."""
_SUITE_OVERRIDES = ("episodes", "seed")
"""Scenario flags that apply to every scenario of a --suite; the others only build one scenario."""

FLAGS: dict[str, Flags] = {
    "": Flags(
        EvalConfig,
        names={"env_id": "--env", "controllers": "--controller"},
        skip=frozenset({"policies", "suite"}),
        choices={"controllers": CONTROLLERS},
        metavars={"env_id": "ID", "out": "DIR"},
    ),
    "scenario": Flags(
        Scenario,
        names=_SCENARIO_FLAGS,
        skip=frozenset({"name"}),
        choices={"task": tuple(TASKS)},
        help_extra={k: " With --suite: sets it in every scenario." for k in _SUITE_OVERRIDES},
        title="scenario (without --suite; --episodes and --seed also set every scenario of a suite)",
    ),
}
"""The flags of the run's fields (``--controller``, ``--env``) and of its one scenario's."""


DEFAULT_POLICY_RUN = "results/train"
"""The run ``--controller policy`` evaluates without ``--policy``: wair-train's default --out
(and wair-pipeline's training)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wair-eval", description=plain_text(__doc__ or ""),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", default=None, metavar="NAME|PATH.yaml",
                    help=plain_help(f"{field_docs(EvalConfig)['suite']} Built-in: "
                    + "; ".join(f"{n}: {s.description}" for n, s in SUITES.items())
                    + " (default: none, the scenario flags)"))
    add_flag(ap, "--policy", nargs="+", default=[], metavar="RUN_OR_FILE",
             help=field_docs(EvalConfig)["policies"] + f" With --controller policy and no "
             f"--policy: {DEFAULT_POLICY_RUN} (wair-train's default --out).")
    add_flag(ap, "--policy-kind", default="final",
             metavar=POLICY_KIND_METAVAR,
             help="which policy of a run folder given to --policy: final (after PPO), bc "
             "(cloned), dagger, latest (the last checkpoint) or ckpt_<steps> (the checkpoint "
             "trained on that many steps)")
    FLAGS[""].add_to(ap)
    FLAGS["scenario"].add_to(ap)
    add_overwrite_flag(ap, "the results in DIR")
    add_flag(ap, "--quiet", action="store_true", default=False, help="no progress lines")
    return ap


def config_from_args(args: argparse.Namespace) -> EvalConfig:
    """The run's config; ValueError naming the flag (or the suite file's key) that is wrong."""
    values = FLAGS["scenario"].given(args)
    if args.suite is not None:
        extra = sorted(set(values) - set(_SUITE_OVERRIDES))
        if extra:
            raise ValueError(
                f"{_SCENARIO_FLAGS[extra[0]]} cannot be combined with --suite (its scenarios set "
                "it; write a suite file to change it)"
            )
        suite = load_suite(args.suite).with_overrides(**values)
    else:
        try:
            suite = Suite(name="custom", scenarios=(Scenario(**values),))
        except ValueError as exc:
            raise ValueError(FLAGS["scenario"].name_flags(str(exc))) from exc
    check_policy_kind("--policy-kind", args.policy_kind)
    run = FLAGS[""].values(args)
    given = args.policy
    if not given and "policy" in run["controllers"] and Path(DEFAULT_POLICY_RUN).is_dir():
        given = [DEFAULT_POLICY_RUN]
    specs = [resolve_policy(p, args.policy_kind) for p in given]
    return EvalConfig(
        controllers=tuple(run["controllers"]), policies=tuple(name_policies(specs)),
        env_id=run["env_id"], suite=suite, trust_pickle=bool(run["trust_pickle"]),
        video=bool(run["video"]), out=str(Path(run["out"])), workers=int(run["workers"]),
    )


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's own errors (exit 2, message printed) and --help
        return int(exc.code or 0)
    try:
        cfg = config_from_args(args)
        controllers = build_controllers(cfg)
        out = OutputDir(cfg.out, command="wair-eval", overwrite=args.overwrite).open()
    except ValueError as exc:
        print(f"wair-eval: error: {exc}", file=sys.stderr)
        return 2
    with out:
        try:
            out.check_config(cfg, ignore=("out",))
            tables = evaluate(cfg, out, progress=not args.quiet, controllers=controllers)
        except ValueError as exc:
            print(f"wair-eval: error: {exc}", file=sys.stderr)
            return 2
        written = out.commit(cfg)
    if len(tables) == 1:
        print(to_text(tables[0].summaries))
    else:
        print(to_markdown(tables, cfg.env_id, cfg.suite))
    shown = [w for w in written if "/" not in w]
    print(f"\nwrote {cfg.out}/: {', '.join(shown)}"
          + (f" and {len(tables)} scenario folders" if len(tables) > 1 else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
