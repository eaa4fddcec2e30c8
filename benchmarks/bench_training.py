"""Sample efficiency on the robust task: BC+PPO, BC+DAgger+PPO and PPO from scratch, over seeds.

    python benchmarks/bench_training.py --out DIR [--seeds 5] [--ppo-timesteps 300000]
        [--checkpoint-every 20480] [--suite-episodes 50] [--expert-episodes 30 [16 ...]]
        [--dagger-rounds 2] [--dagger-episodes-per-round 4]
        [--methods bc_ppo bc_dagger_ppo scratch]
        [--reward-weights '{"thrust_effort": -60}']

Every method trains ``WairHusky-v1`` on the robust task (``domain_randomization="robust"``:
unknown friction 0.25-0.45, slopes 0-35 deg, mass and thrust gain +-15 %, EDF lag, pushes and
sensor noise) with ``wair-train``, one run per training seed. Every checkpoint of every run, and
the collocation and MPC baselines, meet the same robust suite: ``--suite-episodes`` seeded
episodes (``wair-eval --task robust``'s seeds 0, 1, ...). A run's policies are loaded from
their safe artefacts (nothing unpickled) and meet the suite together, up to
``POLICIES_PER_PASS`` at a time in one native vector env of a block of robots each, each robot
stepped only until its episode ends
(:func:`~wair_gym.evaluation.policy_eval.run_policies_episodes`). A run's environment steps at a
checkpoint count the expert rollouts of its dataset and its DAgger rollouts with its PPO steps.
``--reward-weights`` replaces terms of the v1 reward for training, the experts' dataset and the
baselines alike (the task metrics do not depend on it; the return does).

An expert-guided method is trained once per ``--expert-episodes`` count (reported as
``bc_ppo_16ep``, ...), on a dataset of that many expert episodes; scratch needs none. Prints, per
method, the steps each seed needed to reach 90 % of the MPC's suite success (or that
it never did), their mean and spread, and the expert-guided methods' steps as a fraction of
scratch's. A checkpoint only says that the target was reached by then: the evaluation before it
was still below, so each crossing is bracketed, and the ratio is also given for crossings
anywhere in their brackets (``--checkpoint-every`` sets how tight they are). Draws the success
curves with the baselines as reference lines (``DIR/learning_curves.png``) and writes everything
to ``DIR/bench_training.json``.

Runs, datasets and evaluations already in ``DIR`` are reused for exactly the settings they depend
on (:data:`DEPENDS_ON`), which each records in its settings stamp (``NAME.settings.json``,
:mod:`wair_gym.runs.settings_stamp`). The expert-guided runs and the experts' dataset carry their
expert-episode count in their names (``runs/bc_ppo_16ep_seed0``, ``experts_16ep.npz``), so runs
with other counts sit beside them while scratch's runs and every suite evaluation are shared. A
training run or a dataset stamped with other settings (say another ``--ppo-timesteps``) is
refused, naming what differs; a suite evaluation (baselines, a run's suite curve) is redone. A
folder written before stamps (one ``DIR/settings.json`` for all of it, names without the count)
is read as made with that file's settings, each artefact for the ones it depends on.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from wair_gym.cli.flags import command_summary
from wair_gym.runs.atomic import atomic_write_json
from wair_gym.runs.settings_stamp import (
    describe_differences,
    read_stamp,
    recorded_settings,
    write_stamp,
)
from wair_gym.training.config import DAggerConfig

ENV_ID = "WairHusky-v1"
TASK = {"domain_randomization": "robust"}
METHODS: tuple[str, ...] = ("bc_ppo", "bc_dagger_ppo", "scratch")
SUITE_SEED = 0
"""The suite's episodes are seeds 0, 1, ... (those of ``wair-eval --task robust --seed 0``)."""
TARGET_FRACTION = 0.9
POLICIES_PER_PASS = 5
"""Policies of a run whose suites run at once in one vector env (a block of robots each): every
robot holds its own MuJoCo model and data, so this bounds the memory one pass takes."""


DEPENDS_ON: dict[str, tuple[str, ...]] = {
    "baselines": ("suite_episodes",),
    "experts": ("expert_episodes",),
    "suite_curve": ("suite_episodes",),
    "scratch": ("ppo_timesteps", "checkpoint_every"),
    "bc_ppo": ("ppo_timesteps", "checkpoint_every", "expert_episodes"),
    "bc_dagger_ppo": ("ppo_timesteps", "checkpoint_every", "expert_episodes", "dagger_rounds",
                      "dagger_episodes_per_round"),
}
"""The command-line settings each kind of artefact depends on, besides ``reward_weights`` (every
one's, recorded only when given so that benchmarks of the plain v1 reward keep their cache).
``dagger_episodes_per_round`` is recorded only when it is not wair-train's default, for the same
reason (runs made before the flag existed used the default)."""
LEGACY_STAMP = "settings.json"
"""Before per-artefact stamps, one file held the settings of everything in the folder."""


def task_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """The environment kwargs of every run, expert rollout and evaluation of the benchmark."""
    weights = json.loads(args.reward_weights)
    return {**TASK, "reward_weights": weights} if weights else dict(TASK)


def settings_of(kind: str, source: dict[str, Any]) -> dict[str, Any]:
    """The settings of ``kind`` (a key of :data:`DEPENDS_ON`) among ``source``'s."""
    keys = (*DEPENDS_ON[kind], "reward_weights")
    return {k: source[k] for k in keys if k in source}


class BenchCache:
    """Where each artefact of the benchmark lives in ``out`` and whether the one there was made
    with this invocation's settings."""

    def __init__(self, out: Path, args: argparse.Namespace, expert_episodes: int) -> None:
        self.out = out
        self.settings = {k: v for k, v in vars(args).items()
                         if k not in ("out", "seeds", "methods", "reward_weights")}
        if args.dagger_episodes_per_round == DAggerConfig.episodes_per_round:
            del self.settings["dagger_episodes_per_round"]
        self.settings["expert_episodes"] = expert_episodes
        weights = json.loads(args.reward_weights)
        if weights:
            self.settings["reward_weights"] = weights
        legacy = out / LEGACY_STAMP
        self.legacy = read_stamp(legacy) if legacy.is_file() else None

    def want(self, kind: str) -> dict[str, Any]:
        return settings_of(kind, self.settings)

    def recorded(self, artefact: Path, kind: str) -> dict[str, Any] | None:
        fallback = None if self.legacy is None else settings_of(kind, self.legacy)
        return recorded_settings(artefact, fallback)

    def _locate(self, kind: str, name: str, legacy_name: str) -> Path:
        """Where the artefact of ``kind`` named ``name`` is (or is to be made): there, or under
        the name it had before names carried the expert-episode count when the folder's old
        stamp gives it this count. Refuses one made with other settings, or with none recorded."""
        path = self.out / name
        old = self.out / legacy_name
        if legacy_name != name and old.exists() and self.legacy is not None \
                and self.legacy["expert_episodes"] == self.settings["expert_episodes"]:
            path = old
        if path.exists():
            have = self.recorded(path, kind)
            if have is None:
                raise SystemExit(f"bench_training: error: {path} holds no record of the settings "
                                 f"it was made with; choose another --out")
            if have != self.want(kind):
                raise SystemExit(f"bench_training: error: {path} was made with other settings "
                                 f"({describe_differences(have, self.want(kind))}); choose "
                                 "another --out")
        return path

    def experts(self) -> Path:
        return self._locate("experts", f"experts_{self.settings['expert_episodes']}ep.npz",
                            "experts.npz")

    def run(self, method: str, seed: int) -> Path:
        if method == "scratch":
            return self._locate(method, f"runs/{method}_seed{seed}", f"runs/{method}_seed{seed}")
        return self._locate(method, f"runs/{method}_{self.settings['expert_episodes']}ep_seed{seed}",
                            f"runs/{method}_seed{seed}")

    def fresh(self, artefact: Path, kind: str) -> bool:
        """Whether the evaluation file ``artefact`` was made with this invocation's settings; if
        not, it is removed (an interrupted redo must not leave old values under the new stamp)
        and stamped with them, to be redone."""
        if artefact.is_file() and self.recorded(artefact, kind) == self.want(kind):
            return True
        if artefact.is_file():
            print(f"{artefact} was made with other settings ("
                  f"{describe_differences(self.recorded(artefact, kind) or {}, self.want(kind))})"
                  ": redoing it", flush=True)
            artefact.unlink()
        write_stamp(artefact, self.want(kind))
        return False


def baselines(args: argparse.Namespace, cache: BenchCache) -> dict[str, dict[str, float]]:
    path = cache.out / "baselines.json"
    if cache.fresh(path, "baselines"):
        return json.loads(path.read_text())
    from wair_gym.training.monitoring import reference_metrics

    print(f"baselines: collocation and MPC on {args.suite_episodes} robust episodes", flush=True)
    refs = reference_metrics(ENV_ID, task_kwargs(args), args.suite_episodes, SUITE_SEED)
    atomic_write_json(path, refs)
    return refs


def experts(args: argparse.Namespace, cache: BenchCache) -> Path:
    path = cache.experts()
    if not path.is_file():
        from wair_gym.cli.experts import main as experts_main

        write_stamp(path, cache.want("experts"))
        rc = experts_main(["--env", ENV_ID, "--env-kwargs", json.dumps(task_kwargs(args)),
                           "--episodes",
                           str(cache.settings["expert_episodes"]), "--mu-range", "0.35", "0.35",
                           "--out", str(path), "--quiet"])
        if rc != 0:
            raise SystemExit("wair-experts failed")
    return path


def train(method: str, seed: int, args: argparse.Namespace, cache: BenchCache,
          experts_path: Path | None) -> Path:
    from wair_gym.cli.train import main as train_main

    run = cache.run(method, seed)
    if (run / "train_summary.json").is_file():
        return run
    argv = [
        "--env", ENV_ID, "--env-kwargs", json.dumps(task_kwargs(args)), "--out", str(run), "--seed", str(seed),
        "--ppo-timesteps", str(args.ppo_timesteps),
        "--ppo-checkpoint-every-steps", str(args.checkpoint_every),
        "--ppo-eval-every-steps", "0", "--ppo-reference-controllers", "--no-ppo-keep-best",
        "--quiet",
    ]
    if method == "scratch":
        argv += ["--bc-epochs", "0", "--experts", "none"]
    else:
        argv += ["--experts", str(experts_path)]
    if method == "bc_dagger_ppo":
        argv += ["--dagger-rounds", str(args.dagger_rounds),
                 "--dagger-episodes-per-round", str(args.dagger_episodes_per_round)]
    if run.exists():
        argv.append("--resume")
    else:
        write_stamp(run, cache.want(method))
    print(f"training {method}, seed {seed} ({run.name})", flush=True)
    if train_main(argv) != 0:
        raise SystemExit(f"wair-train failed for {method} seed {seed}")
    return run


def curve(run: Path, args: argparse.Namespace, pool: SuiteEnvs,
          bench: BenchCache) -> list[dict[str, Any]]:
    """Suite metrics of the run's starting policy and of every checkpoint, by total env steps."""
    from wair_gym.runs.run_folder import artefact_path

    cache = run / "suite_curve.json"
    points: dict[str, Any] = json.loads(cache.read_text()) if bench.fresh(cache, "suite_curve") else {}
    summary = json.loads((run / "train_summary.json").read_text())
    offline = summary["expert_env_steps"] + summary["dagger_env_steps"]
    ckpts = sorted((run / "checkpoints").glob("ppo_*_steps.zip"))
    start = run / ("dagger_policy.zip" if summary["dagger"] else "bc_policy.zip")
    candidates = ([(0, start)] if start.is_file() else []) + [
        (int(p.stem.split("_")[1]), p) for p in ckpts
    ]
    pending = [(steps, artefact_path(path)) for steps, path in candidates if str(steps) not in points]
    for first in range(0, len(pending), POLICIES_PER_PASS):
        chunk = pending[first:first + POLICIES_PER_PASS]
        wall_s, cpu_s = time.perf_counter(), time.process_time()
        for (steps, _), metrics in zip(chunk, _metrics_of([p for _, p in chunk], args, pool),
                                       strict=True):
            points[str(steps)] = metrics
        atomic_write_json(cache, points)
        print(f"  {run.name}: suite of the policies at PPO steps "
              f"{', '.join(f'{s:,}' for s, _ in chunk)} in {time.perf_counter() - wall_s:.0f} s "
              f"({time.process_time() - cpu_s:.0f} s CPU)", flush=True)
    return [
        {"ppo_steps": int(k), "env_steps": offline + int(k), **v}
        for k, v in sorted(points.items(), key=lambda kv: int(kv[0]))
    ]


class SuiteEnvs:
    """The suite's vector env, kept from pass to pass while the robot count stays (building one
    costs a MuJoCo model per robot); one at a time, for memory."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.kwargs = task_kwargs(args)
        self._venv: Any = None

    def get(self, robots: int) -> Any:
        from wair_gym.evaluation.policy_eval import episodes_env

        if self._venv is not None and self._venv.num_envs != robots:
            self.close()
        if self._venv is None:
            self._venv = episodes_env(ENV_ID, self.kwargs, robots)
        return self._venv

    def close(self) -> None:
        if self._venv is not None:
            self._venv.close()
            self._venv = None


def _metrics_of(artefacts: list[Path], args: argparse.Namespace, pool: SuiteEnvs) -> list[dict[str, float]]:
    """Mean suite metrics of each policy, all run in one vector env (a block of robots each),
    each loaded from its safe artefact (nothing unpickled)."""
    from wair_gym.core.config_hash import to_jsonable
    from wair_gym.evaluation.policy_eval import run_policies_episodes
    from wair_gym.runs.policy_artefact import load_artefact
    from wair_gym.training.monitoring import mean_metrics

    policies = []
    for path in artefacts:
        artefact = load_artefact(path, env_id=ENV_ID)
        if artefact.env_kwargs != to_jsonable(pool.kwargs):
            raise SystemExit(f"bench_training: error: policy artefact {str(path)!r} was trained "
                             f"with env kwargs {artefact.env_kwargs}, the benchmark's are "
                             f"{to_jsonable(pool.kwargs)}")
        policies.append(artefact.deterministic_action)
    n = args.suite_episodes
    rows = run_policies_episodes(policies, ENV_ID, pool.kwargs, n, SUITE_SEED,
                                 venv=pool.get(len(policies) * n))
    return [mean_metrics(r) for r in rows]


def target_bracket(points: list[dict[str, Any]], target: float) -> tuple[int, int] | None:
    """(steps of the evaluation before the first at or above ``target``, steps of that one): the
    run reached the target after the first and by the second, which is all the checkpoints can
    say. A run whose first evaluation (its starting policy) reaches it gets that point twice: its
    offline steps were all spent before that policy existed. None: never reached."""
    for i, p in enumerate(points):
        if p["success_rate"] >= target:
            return int(points[max(i - 1, 0)]["env_steps"]), int(p["env_steps"])
    return None


def plot(curves: dict[str, dict[int, list[dict[str, Any]]]], refs: dict[str, dict[str, float]],
         target: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for k, (name, runs) in enumerate(curves.items()):
        for i, points in enumerate(runs.values()):
            x = [p["env_steps"] for p in points]
            axes[0].plot(x, [p["success_rate"] for p in points], color=f"C{k}", alpha=0.7,
                         label=name if i == 0 else None)
            axes[1].plot(x, [p["thrust_energy"] for p in points], color=f"C{k}",
                         alpha=0.7, label=name if i == 0 else None)
    for (name, m), style in zip(refs.items(), ("--", ":"), strict=False):
        axes[0].axhline(m["success_rate"], color="k", linestyle=style, label=name)
        axes[1].axhline(m["thrust_energy"], color="k", linestyle=style, label=name)
    axes[0].axhline(target, color="r", linewidth=0.8, label=f"{TARGET_FRACTION:.0%} of MPC")
    axes[0].set(xlabel="environment steps (expert + DAgger + PPO)", ylabel="robust-suite success")
    axes[1].set(xlabel="environment steps (expert + DAgger + PPO)", ylabel="thrust energy [N^2 s]")
    for ax in axes:
        ax.set_xscale("symlog", linthresh=1e4)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--out", required=True)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    ap.add_argument("--ppo-timesteps", type=int, default=300_000)
    ap.add_argument("--checkpoint-every", type=int, default=20_480)
    ap.add_argument("--suite-episodes", type=int, default=50)
    ap.add_argument("--expert-episodes", type=int, nargs="+", default=[30],
                    help="expert episodes of the expert-guided methods' datasets; several counts "
                         "train those methods once per count")
    ap.add_argument("--dagger-rounds", type=int, default=2)
    ap.add_argument("--dagger-episodes-per-round", type=int,
                    default=DAggerConfig.episodes_per_round)
    ap.add_argument("--reward-weights", default="{}", metavar="JSON",
                    help="reward terms replaced in training, experts and baselines (JSON object)")
    args = ap.parse_args(argv)
    try:
        weights = json.loads(args.reward_weights)
        if not isinstance(weights, dict):
            raise ValueError
        from wair_gym.envs.rewards import RewardWeights

        RewardWeights.from_mapping(weights, "v1")
    except ValueError as exc:
        detail = f" ({exc})" if str(exc) else ""
        print(f"bench_training: error: --reward-weights {args.reward_weights!r} must be a JSON "
              f"object of reward terms{detail}", file=sys.stderr)
        return 2
    for name in ("seeds", "ppo_timesteps", "checkpoint_every", "suite_episodes", "expert_episodes",
                 "dagger_rounds", "dagger_episodes_per_round"):
        for value in np.atleast_1d(getattr(args, name)):
            if value < 1:
                print(f"bench_training: error: --{name.replace('_', '-')} must be a positive "
                      f"integer, got {value}", file=sys.stderr)
                return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    counts = list(dict.fromkeys(args.expert_episodes))
    try:
        caches = {n: BenchCache(out, args, n) for n in counts}
    except ValueError as exc:
        print(f"bench_training: error: {exc}", file=sys.stderr)
        return 2

    refs = baselines(args, caches[counts[0]])
    target = TARGET_FRACTION * refs["mpc"]["success_rate"]
    # What each reported line trains: scratch once, an expert-guided method once per count.
    lines = {(m if m == "scratch" else f"{m}_{n}ep"): (m, caches[n])
             for m in args.methods for n in (counts[:1] if m == "scratch" else counts)}
    curves: dict[str, dict[int, list[dict[str, Any]]]] = {}
    # The suite's policies act on 50-row batches: a second torch thread gains nothing there and,
    # on a loaded machine, leaves every forward pass waiting for it.
    import torch

    torch.set_num_threads(1)
    pool = SuiteEnvs(args)
    runs: dict[str, dict[int, str]] = {}
    try:
        for line, (method, cache) in lines.items():
            curves[line], runs[line] = {}, {}
            experts_path = None if method == "scratch" else experts(args, cache)
            for seed in range(args.seeds):
                run = train(method, seed, args, cache, experts_path)
                curves[line][seed] = curve(run, args, pool, cache)
                runs[line][seed] = run.name
    finally:
        pool.close()

    settings = {**caches[counts[0]].settings, "expert_episodes": counts}
    report: dict[str, Any] = {"settings": settings, "baselines": refs,
                              "target_success": target, "methods": {}}
    print(f"\nrobust suite ({args.suite_episodes} episodes): " + ", ".join(
        f"{n} {100 * m['success_rate']:.0f}% at {m['thrust_energy']:.0f} N^2 s" for n, m in refs.items()))
    print(f"target: {100 * target:.0f}% success ({TARGET_FRACTION:.0%} of the MPC's)")
    print(f"{'method':20s}{'steps to target per seed':>44s}{'mean':>10s}{'std':>8s}"
          f"{'final success':>22s}{'final energy':>16s}")
    for line, line_curves in curves.items():
        brackets = [target_bracket(points, target) for points in line_curves.values()]
        steps = [None if b is None else b[1] for b in brackets]
        reached = [s for s in steps if s is not None]
        every = len(reached) == len(steps)
        finals = [points[-1] for points in line_curves.values()]
        success = [f["success_rate"] for f in finals]
        energy = [f["thrust_energy"] for f in finals]
        entry = {
            "steps_to_target": steps,
            "steps_before_target": [None if b is None else b[0] for b in brackets],
            "mean": float(np.mean(reached)) if every else None,
            "mean_before": float(np.mean([b[0] for b in brackets if b])) if every else None,
            "std": float(np.std(reached)) if every else None,
            "final_success": success,
            "final_success_mean": float(np.mean(success)),
            "final_success_std": float(np.std(success)),
            "final_thrust_energy": energy,
            "final_thrust_energy_mean": float(np.mean(energy)),
            "final_energy_over_mpc": [e / refs["mpc"]["thrust_energy"] for e in energy],
            "runs": runs[line],
            "curves": curves[line],
        }
        report["methods"][line] = entry
        shown = ", ".join("never" if s is None else f"{s:,}" for s in steps)
        mean = "-" if entry["mean"] is None else f"{entry['mean']:,.0f}"
        std = "-" if entry["std"] is None else f"{entry['std']:,.0f}"
        print(f"{line:20s}{shown:>44s}{mean:>10s}{std:>8s}"
              f"{100 * entry['final_success_mean']:>14.1f} +- {100 * entry['final_success_std']:.1f}%"
              f"{entry['final_thrust_energy_mean']:>16.0f}")
    for line, entry in report["methods"].items():
        if entry["mean"] is not None and entry["mean_before"] != entry["mean"]:
            before = ", ".join(f"{s:,}" for s in entry["steps_before_target"])
            print(f"{line}: below the target at the evaluation before, {before} "
                  f"(mean {entry['mean_before']:,.0f})")
    scratch = report["methods"].get("scratch", {})
    for line, entry in report["methods"].items():
        if line == "scratch":
            continue
        mean = entry["mean"]
        if mean is not None and scratch.get("mean"):
            # The checkpoints bracket each crossing: the ratio's range over where in its bracket
            # each run crossed.
            low = entry["mean_before"] / scratch["mean"]
            high = mean / scratch["mean_before"] if scratch["mean_before"] else float("inf")
            entry["ratio_to_scratch"] = mean / scratch["mean"]
            entry["ratio_to_scratch_range"] = [low, high]
            print(f"{line}: {mean / scratch['mean']:.2f} of scratch's steps (target at most "
                  f"0.20); {low:.2f}-{high:.2f} for crossings anywhere between the checkpoints")
        else:
            print(f"{line}: ratio to scratch undefined (it or scratch did not reach the target "
                  "in every seed, or scratch was not run)")
    plot(curves, refs, target, out / "learning_curves.png")
    atomic_write_json(out / "bench_training.json", report)
    print(f"wrote {out / 'bench_training.json'} and learning_curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
