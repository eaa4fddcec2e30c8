"""``wair-sweep``: evaluation grids and training seeds, one by one or on Ray.

    wair-sweep eval --slope-deg 20 30 --mu 0.35 0.5 --controller collocation mpc --seeds 0 100 \\
        --episodes 5 --out results/sweep_eval [--backend ray [--address HOST:PORT]]
    wair-sweep train --config a.yaml --config b.yaml --set ppo.total_timesteps=20480 \\
        --seeds 0 1 2 --out results/sweep_train [--backend ray]

writes ``OUT/sweep.json`` (the settings, every job, every row) and ``OUT/sweep.csv``: one row per
scenario x controller x seed (eval) or per config x seed (train, each run in
``OUT/runs/<config>__seed<s>/``). ``--backend local`` (the default) runs the jobs one after the
other in this process; ``--backend ray`` runs one Ray task per job on a local Ray with this
machine's cores (``--num-cpus``) or on the cluster at ``--address``; the rows are the same.
Bad flags exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from wair_gym.cli.flags import add_overwrite_flag, check_seeds, command_summary, fail
from wair_gym.core.quantities import env_kwargs_rule, episodes_rule, mu_rule, slope_deg_rule
from wair_gym.envs.registration import wair_env_id_rule
from wair_gym.evaluation.controller_episodes import CONTROLLER_NAMES
from wair_gym.runs.output_dir import OutputDir
from wair_gym.runs.run_folder import check_policy_kind
from wair_gym.sweeps.jobs import (
    BACKENDS,
    SWEEP_FILE,
    eval_jobs,
    job_settings,
    run_eval_job,
    run_jobs,
    run_train_job,
    train_jobs,
    write_sweep,
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wair-sweep",
                                 description=command_summary(__doc__))
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="output folder, created; locked while a run writes it (required)")
    common.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="seeds: first episode seeds (eval) or training seeds (default: 0)")
    common.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local: one by one in this process; ray: one Ray task per job "
                             "(default: local)")
    common.add_argument("--address", default=None,
                        help="Ray cluster address (ray backend) (default: none, start a local "
                             "Ray)")
    common.add_argument("--num-cpus", type=int, default=None,
                        help="CPUs of a local Ray (default: none, this machine's)")
    common.add_argument("--quiet", action="store_true", help="no progress bar (default: off)")
    add_overwrite_flag(common, "the results of another sweep in --out")
    sub = ap.add_subparsers(dest="kind", required=True)

    ev = sub.add_parser("eval", parents=[common], help="scenarios x controllers x seeds")
    ev.add_argument("--slope-deg", type=float, nargs="+", default=[30.0],
                    help="slopes of the scenarios, degrees (default: 30)")
    ev.add_argument("--mu", type=float, nargs="+", default=[0.35],
                    help="friction coefficients of the scenarios (default: 0.35)")
    ev.add_argument("--controller", nargs="+", default=["collocation"], choices=CONTROLLER_NAMES,
                    help="controllers (default: collocation)")
    ev.add_argument("--episodes", type=int, default=1,
                    help="episodes per scenario, controller and seed (default: 1)")
    ev.add_argument("--env", default="WairHusky-v1", help="environment id (default: WairHusky-v1)")
    ev.add_argument("--task", default="nominal",
                    help="named domain randomisation of wair_gym.envs.randomization.TASKS "
                         "(default: nominal)")
    ev.add_argument("--env-kwargs", default="{}", metavar="JSON",
                    help="extra environment keyword arguments of every scenario, as a JSON "
                         "object (default: {})")
    ev.add_argument("--policy", default=None,
                    help="training run folder (--controller policy) (default: none)")
    ev.add_argument("--policy-kind", default="final",
                    help="final, bc, dagger, latest or ckpt_<steps> (default: final)")

    tr = sub.add_parser("train", parents=[common], help="training configs x seeds")
    tr.add_argument("--config", type=Path, action="append", default=[],
                    help="a TrainConfig YAML, one variant named by its file stem (repeat for "
                         "more) (default: none, the defaults, named 'default')")
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override for every variant, dotted key and YAML value, e.g. "
                         "ppo.total_timesteps=20480 (repeatable) (default: none)")
    return ap


def _scenarios(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    from wair_gym.core.validation import check_choice
    from wair_gym.envs.randomization import TASKS

    check_choice("--task", args.task, tuple(TASKS))
    wair_env_id_rule("--env", args.env)
    extra = env_kwargs_rule("--env-kwargs", args.env_kwargs)
    for key in ("slope_deg", "mu"):
        if key in extra:
            raise ValueError(f"--env-kwargs may not set {key!r}: use --{key.replace('_', '-')}")
    out: dict[str, dict[str, Any]] = {}
    for slope in args.slope_deg:
        slope_deg_rule("--slope-deg", slope)
        for mu in args.mu:
            mu_rule("--mu", mu)
            kwargs: dict[str, Any] = {**extra, "slope_deg": slope, "mu": mu}
            if args.task != "nominal":
                kwargs["domain_randomization"] = TASKS[args.task].as_dict()
            out[f"slope{slope:g}_mu{mu:g}"] = kwargs
    return out


def _overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """``a.b=value`` pairs as a nested mapping (values read as YAML)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set needs KEY=VALUE, got {pair!r}")
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = yaml.safe_load(text)
    return out


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out.get(k) or {}, v) if isinstance(v, dict) else v
    return out


def _variants(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    from wair_gym.runs.run_folder import read_config_file

    over = _overrides(args.set)
    if not args.config:
        return {"default": over}
    out: dict[str, dict[str, Any]] = {}
    for path in args.config:
        name = path.stem
        if name in out:
            raise ValueError(f"--config {path}: another config is named {name!r} too")
        out[name] = _merged(read_config_file(path), over)
    return out


def _check_policy(run_dir: str, kind: str) -> None:
    """Load the policy once before anything is created (every job loads it again): a bad one is
    one line naming it, not a failure in each job."""
    from wair_gym.controllers.policy import PolicyController

    try:
        PolicyController(run_dir, which=kind)
    except (ValueError, FileNotFoundError) as exc:
        raise ValueError(f"--policy {run_dir!r}: {' '.join(str(exc).split())}") from exc


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.backend == "local" and args.address is not None:
            raise ValueError("--address is for --backend ray")
        check_seeds("--seeds", args.seeds)
        if args.kind == "eval":
            episodes_rule("--episodes", args.episodes)
            if "policy" in args.controller and args.policy is None:
                raise ValueError("--controller policy needs --policy RUN")
            if args.policy is not None and not Path(args.policy).is_dir():
                raise ValueError(f"--policy {args.policy!r} is not a folder")
            check_policy_kind("--policy-kind", args.policy_kind)
            if "policy" in args.controller:
                _check_policy(args.policy, args.policy_kind)
            jobs: list[Any] = eval_jobs(_scenarios(args), args.controller, args.seeds,
                                        args.episodes, args.env, args.policy, args.policy_kind)
            work: Any = run_eval_job
        else:
            jobs = train_jobs(_variants(args), args.seeds, args.out)
            work = run_train_job
        lock = OutputDir(args.out, command="wair-sweep", overwrite=args.overwrite).open()
    except ValueError as exc:  # OutputDirError included
        fail(parser, str(exc))
    with lock:
        try:
            lock.check_config({"jobs": job_settings(jobs)}, record=SWEEP_FILE, key="settings",
                              ignore=("kind", "argv"))
        except ValueError as exc:
            lock.close()
            fail(parser, str(exc))
        lock.claim()
        return _run(args, argv, jobs, work)


def _run(args: argparse.Namespace, argv: Sequence[str] | None, jobs: list[Any], work: Any) -> int:
    print(f"wair-sweep: {len(jobs)} {args.kind} jobs on {args.backend}"
          f"{' at ' + args.address if args.address else ''}; results in {args.out}", flush=True)
    try:
        run = run_jobs(work, jobs, args.backend, args.address, args.num_cpus,
                       progress=not args.quiet)
    except RuntimeError as exc:
        print(f"wair-sweep: error: {exc}", file=sys.stderr)
        return 1
    settings = {"kind": args.kind, "argv": list(argv) if argv is not None else sys.argv[1:],
                "jobs": job_settings(jobs)}
    path = write_sweep(run, settings, args.out)
    for row in run.rows:
        label = " ".join(f"{k} {row[k]}" for k in ("scenario", "variant", "controller", "seed")
                         if k in row)
        rate = row.get("success_rate", row.get("final_eval/success_rate"))
        print(f"  {label}: success {rate}")
    print(f"wair-sweep: {len(run.rows)} rows in {run.elapsed_s:.1f} s; {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
