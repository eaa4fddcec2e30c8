"""Write a policy zoo entry, ``policies/<name>/``, from a finished training run and its evaluation.

    python policies/add_entry.py NAME --pipeline DIR --command "wair-pipeline --out DIR ..." \\
        --commit SHA
    python policies/add_entry.py NAME --run RUN --eval EVAL [EVAL ...] --command "..." \\
        --seed N --commit SHA

``--pipeline DIR`` is a finished ``wair-pipeline --out DIR``: its fine-tuned policy
(``DIR/train``, kind ``final``) and the evaluations of the baselines and of the policies on the
same suite (``DIR/eval/baselines``, ``DIR/eval/policies``); the seed is read from
``DIR/pipeline_config.json``, and ``--command`` is checked against it (every setting but
``--out``, which is written ``DIR``). Otherwise ``--run`` is a training run folder and each
``--eval`` a ``wair-eval`` output folder whose ``config.json`` names that run's policy or the
baselines.

The entry (:mod:`wair_gym.runs.zoo`) gets the policy's safe artefact, copied byte for byte and
checked by the artefact loader; ``evaluation.json``, the policy's and the baselines' metrics per
scenario, verbatim from the evaluations' ``metrics.json`` (the evaluations must share the env id
and the suite: the same seeded episodes); ``card.json``, the command, seed, commit and the
folders' files it came from; and ``README.md`` written from those two. No number is typed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # the wair_gym of this checkout, whatever is installed
    sys.path.insert(0, str(REPO))

from wair_gym.controllers import BASELINES  # noqa: E402
from wair_gym.evaluation import comparison as cmp  # noqa: E402
from wair_gym.runs import zoo  # noqa: E402
from wair_gym.runs.atomic import (  # noqa: E402
    atomic_write_bytes,
    atomic_write_report_json,
    atomic_write_text,
)
from wair_gym.runs.policy_artefact import load_artefact, weights_path  # noqa: E402
from wair_gym.runs.run_folder import policy_files  # noqa: E402


def _json(path: Path) -> Any:
    if not path.is_file():
        raise ValueError(f"{str(path)!r} does not exist")
    return json.loads(path.read_text())


def scenario_names(eval_config: dict[str, Any]) -> list[str]:
    return [s["name"] for s in eval_config["suite"]["scenarios"]]


def read_eval(folder: Path) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """A wair-eval folder's config and ``{scenario: {controller: summary}}`` (a one-scenario
    folder's flat metrics.json keyed by its scenario's name)."""
    config = _json(folder / "config.json")
    metrics = _json(folder / "metrics.json")
    names = scenario_names(config)
    if len(names) == 1:
        metrics = {names[0]: metrics}
    if sorted(metrics) != sorted(names):
        raise ValueError(
            f"{str(folder)!r}: metrics.json holds {sorted(metrics)}, its config "
            f"names the scenarios {names}"
        )
    return config, metrics


def check_command(command: str, pipeline_dir: Path) -> None:
    """``command`` (``--out DIR``) gives the settings ``pipeline_dir/pipeline_config.json``
    records, but for the folders ``out`` and ``baselines_from`` (``--baselines-from DIR0``: the
    run copied another folder's baselines, the same settings)."""
    from wair_gym.cli import pipeline

    tokens = shlex.split(command)
    if not tokens or tokens[0] != "wair-pipeline":
        raise ValueError(f"--command must start with wair-pipeline, got {command!r}")
    cfg = asdict(pipeline.FLAGS.build(pipeline.build_parser().parse_args(tokens[1:])))
    recorded = _json(pipeline_dir / "pipeline_config.json")
    def same(k: str) -> bool:
        if k == "out":
            return True
        if k == "baselines_from":  # a folder, as --out is: only whether one was given counts
            return (cfg.get(k) is None) == (recorded.get(k) is None)
        return cfg.get(k) == recorded.get(k)

    differ = sorted(k for k in set(cfg) | set(recorded) if not same(k))
    if differ:
        raise ValueError(
            f"--command sets {', '.join(differ)} otherwise than "
            f"{str(pipeline_dir / 'pipeline_config.json')!r} records: "
            + "; ".join(f"{k}: {cfg.get(k)!r} vs {recorded.get(k)!r}" for k in differ)
        )


def stage_times(pipeline_dir: Path) -> dict[str, Any]:
    """When the pipeline's stages ran: the first start, the last finish, and each stage's."""
    stages = _json(pipeline_dir / "stages.json")
    return {
        "started": min(s["started"] for s in stages.values()),
        "finished": max(s["finished"] for s in stages.values()),
        "stages": {
            n: {"started": s["started"], "finished": s["finished"]} for n, s in stages.items()
        },
    }


def build_evaluation(run: Path, kind: str, env_id: str, evals: list[Path]) -> dict[str, Any]:
    """The policy's rows and the baselines' from ``evals``, per scenario, with the suite they
    share."""
    run_real = str(run.resolve())
    suite: dict[str, Any] | None = None
    policy_name: str | None = None
    metrics: dict[str, dict[str, Any]] = {}
    sources = []
    for folder in evals:
        config, rows = read_eval(folder)
        if config["env_id"] != env_id:
            raise ValueError(
                f"{str(folder)!r} evaluated {config['env_id']}, the policy was trained on {env_id}"
            )
        if suite is None:
            suite = config["suite"]
        elif config["suite"] != suite:
            raise ValueError(
                f"{str(folder)!r} ran another suite than {str(evals[0])!r}: not the same episodes"
            )
        keep = [c for c in config["controllers"] if c in BASELINES]
        for p in config.get("policies", []):
            if str(Path(p["run_dir"]).resolve()) == run_real and p["kind"] == kind:
                keep.append(p["name"])
                policy_name = p["name"]
        for scenario, by_controller in rows.items():
            for c in keep:
                if c in metrics.get(scenario, {}):
                    raise ValueError(
                        f"controller {c!r} of scenario {scenario!r} is in two evaluations"
                    )
                metrics.setdefault(scenario, {})[c] = by_controller[c]
        sources.append({"folder": folder.name, "command": "wair-eval", "controllers": keep})
    if policy_name is None:
        raise ValueError(f"no evaluation names the {kind} policy of {run_real!r}")
    assert suite is not None
    if any(policy_name not in m for m in metrics.values()):
        raise ValueError(f"the policy {policy_name!r} is missing from some scenario")
    return {
        "env_id": env_id,
        "policy": policy_name,
        "baselines": [c for c in BASELINES if any(c in m for m in metrics.values())],
        "suite": suite,
        "metrics": metrics,
        "sources": sources,
    }


def reproduce_command(name: str, evaluation: dict[str, Any]) -> str | None:
    """The wair-eval command that reruns the evaluation on the zoo's copy, when the suite is a
    built-in one (with one episode count for every scenario, as ``--episodes`` sets it)."""
    from wair_gym.core.config_hash import to_jsonable
    from wair_gym.evaluation.suites import SUITES

    suite = evaluation["suite"]
    episodes = {s["episodes"] for s in suite["scenarios"]}
    builtin = SUITES.get(suite["name"])
    if builtin is None or len(episodes) != 1:
        return None
    (n,) = episodes
    if to_jsonable(builtin.with_overrides(episodes=n)) != suite:
        return None
    return (
        f"wair-eval --env {evaluation['env_id']} --suite {suite['name']} --episodes {n} "
        f"--controller {' '.join(evaluation['baselines'])} policy "
        f"--policy {zoo.ZOO_FOLDER}/{name} --out DIR"
    )


def readme(name: str, card: dict[str, Any], evaluation: dict[str, Any]) -> str:
    """The entry's page, from its card and its evaluation."""
    policy = evaluation["policy"]
    metrics = evaluation["metrics"]
    baselines = {s: {c: r for c, r in m.items() if c != policy} for s, m in metrics.items()}
    policies = {s: {policy: m[policy]} for s, m in metrics.items()}
    table = cmp.to_markdown(cmp.compare(baselines, policies, {policy: name}))
    env = card["env_id"]
    when = card["trained"].get("finished")
    ran = f"seed {card['seed']}, commit `{card['commit'][:10]}`" + (
        f", finished {when}" if when else ""
    )
    command = reproduce_command(name, evaluation)
    again = (
        ""
        if command is None
        else (
            f"\nThe same episodes again (the policy is named `policy:{name}:final` there):\n\n"
            f"    {command}\n"
        )
    )
    return f"""# {name}

{card["description"]}

Trained on `{env}` with `{json.dumps(card["env_kwargs"], sort_keys=True)}`: an MLP of
{" x ".join(str(w) for w in card["net_arch"])} ({card["activation"]}), {card["num_timesteps"]} PPO steps. Made by

    {card["command"]}

({ran}); this entry is that run's `{card["source"]["policy"]}`.

Try it from the top of a clone:

    wair-eval --env {env} --policy policies/{name} --episodes 5 --out DIR

```python
from wair_gym.runs import zoo

policy = zoo.load("{name}")        # its artefact: env_id, env_kwargs, env_action(obs)
```

Its evaluation in that run (`evaluation.json`: every metric; {policy!r} is this policy),
beside the baselines on the same seeded episodes; means over the episodes:

{table}{again}"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("name", help="the entry's name (lower-case words joined by hyphens)")
    ap.add_argument("--pipeline", type=Path, help="a finished wair-pipeline --out folder")
    ap.add_argument("--run", type=Path, help="a training run folder (without --pipeline)")
    ap.add_argument("--kind", default="final", help="which policy of the run (default final)")
    ap.add_argument(
        "--eval",
        type=Path,
        nargs="+",
        default=[],
        help="wair-eval output folders of the policy and the baselines",
    )
    ap.add_argument(
        "--command",
        required=True,
        help="the command that trained it, its output folder written DIR",
    )
    ap.add_argument("--seed", type=int, help="its training seed (with --pipeline: read)")
    ap.add_argument("--commit", required=True, help="the commit the command ran at")
    ap.add_argument("--description", default="", help="one sentence: what the policy does")
    ap.add_argument(
        "--root",
        type=Path,
        default=REPO / zoo.ZOO_FOLDER,
        help="the zoo folder the entry is written in (default: this clone's)",
    )
    ap.add_argument("--overwrite", action="store_true", help="replace an existing entry")
    args = ap.parse_args(argv)
    try:
        if not zoo.NAME_PATTERN.fullmatch(args.name):
            raise ValueError(f"name {args.name!r} must be lower-case words joined by hyphens")
        out = args.root / args.name
        if out.exists() and not args.overwrite:
            raise ValueError(f"entry {args.name!r} exists ({out}); pass --overwrite to replace it")
        trained: dict[str, Any] = {}
        if args.pipeline is not None:
            run, evals = (
                args.pipeline / "train",
                [args.pipeline / "eval" / "baselines", args.pipeline / "eval" / "policies"],
            )
            check_command(args.command, args.pipeline)
            seed = _json(args.pipeline / "pipeline_config.json")["seed"]
            trained = stage_times(args.pipeline)
            prefix, prefix_eval = "train", "eval/"
        else:
            if args.run is None or not args.eval or args.seed is None:
                raise ValueError("without --pipeline, give --run, --eval and --seed")
            run, evals, seed = args.run, list(args.eval), args.seed
            prefix, prefix_eval = run.name, ""
        files = policy_files(run, args.kind)
        artefact = load_artefact(files.artefact)
        evaluation = build_evaluation(run, args.kind, artefact.env_id, evals)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"add_entry: error: {exc}", file=sys.stderr)
        return 2

    json_blob = files.artefact.read_bytes()
    weights_blob = weights_path(files.artefact).read_bytes()
    spec = json.loads(json_blob)
    if spec["weights"]["file"] != zoo.WEIGHTS_FILE:  # a checkpoint's or bc_'s: renamed
        spec["weights"]["file"] = zoo.WEIGHTS_FILE
        json_blob = (json.dumps(spec, indent=2, sort_keys=True) + "\n").encode()
    atomic_write_bytes(out / zoo.WEIGHTS_FILE, weights_blob)  # the weights first, as saved
    atomic_write_bytes(out / zoo.POLICY_FILE, json_blob)
    copied = load_artefact(out / zoo.POLICY_FILE, env_id=artefact.env_id)
    card = {
        "name": args.name,
        "description": args.description or f"The {args.kind} policy of the run.",
        "env_id": copied.env_id,
        "env_kwargs": copied.env_kwargs,
        "command": args.command,
        "seed": seed,
        "commit": args.commit,
        "trained": trained,
        "source": {
            "policy": f"{prefix}/{files.artefact.name}",
            "kind": args.kind,
            "evaluations": [f"{prefix_eval}{e.name}" for e in evals],
        },
        "num_timesteps": copied.num_timesteps,
        "config_hash": copied.config_hash,
        "net_arch": list(copied.net_arch),
        "activation": copied.activation,
        "weights_sha256": hashlib.sha256(weights_blob).hexdigest(),
    }
    atomic_write_report_json(out / zoo.EVALUATION_FILE, evaluation)
    atomic_write_report_json(out / zoo.CARD_FILE, card)
    atomic_write_text(out / zoo.README_FILE, readme(args.name, card, evaluation))
    size = sum((out / f).stat().st_size for f in zoo.ENTRY_FILES)
    print(f"wrote {out}: {', '.join(zoo.ENTRY_FILES)} ({size / 1000:.1f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
