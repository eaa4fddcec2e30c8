"""DAgger after cloning a small expert dataset: the policy's success before and after, per round.

    wair-experts --episodes 8 --out EXPERTS.npz
    python benchmarks/bench_dagger.py --experts EXPERTS.npz --out DIR [--rounds 3]
        [--episodes-per-round 8] [--eval-episodes 10] [--seed 0]

Runs ``wair-train`` on the headline scenario (WairHusky-v0: 30 degrees, mu 0.35) with behaviour
cloning, ``--dagger-rounds`` rounds labelled by the MPC and no PPO, then runs the cloned policy
(``bc_policy.zip``), the DAgger-refined one (``dagger_policy.zip``) and the MPC itself through the
same seeded episodes, deterministically. Prints their success rates, every round's agreement and
labelling time, and the environment steps of each stage, and writes ``DIR/bench_dagger.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from wair_gym.cli.flags import command_summary
from wair_gym.cli.train import main as train_main
from wair_gym.controllers.base import Controller
from wair_gym.controllers.mpc import MPCController
from wair_gym.controllers.policy import PolicyController
from wair_gym.evaluation.runner import run_episodes
from wair_gym.runs.atomic import atomic_write_report_json

ENV_ID = "WairHusky-v0"
EVAL_SEED_OFFSET = 10_000
"""Evaluation episodes use reset seeds seed + 10000 + i, apart from the training run's."""


def train(args: argparse.Namespace, run: Path) -> dict[str, Any]:
    argv = [
        "--env", ENV_ID, "--experts", args.experts, "--out", str(run), "--seed", str(args.seed),
        "--bc-eval-episodes", "0", "--ppo-timesteps", "0", "--ppo-eval-episodes", "0",
        "--dagger-rounds", str(args.rounds), "--dagger-episodes-per-round",
        str(args.episodes_per_round), "--dagger-workers", str(args.workers),
    ]
    if train_main(argv) != 0:
        raise SystemExit("wair-train failed")
    return json.loads((run / "train_summary.json").read_text())


def success(controller: Controller, args: argparse.Namespace) -> dict[str, float]:
    result = run_episodes(controller, ENV_ID, {}, args.eval_episodes,
                          args.seed + EVAL_SEED_OFFSET, progress=False)
    s = result.summary
    return {"success_rate": s["success_rate"]["mean"], "distance_m": s["distance_along_slope_m"]["mean"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--experts", required=True, help="expert dataset (.npz) of WairHusky-v0")
    ap.add_argument("--out", required=True, help="folder for the training run and the results")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes-per-round", type=int, default=8)
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = Path(args.out)
    run = out / "run"
    summary = train(args, run)
    evals = {
        "bc": success(PolicyController(run, which="bc"), args),
        "dagger": success(PolicyController(run, which="dagger"), args),
        "mpc": success(MPCController(), args),
    }
    rounds = summary["dagger"]["rounds"]
    report = {
        "eval_episodes": args.eval_episodes,
        "eval": evals,
        "rounds": rounds,
        "env_steps": {k: summary[k] for k in ("expert_env_steps", "dagger_env_steps")},
    }
    atomic_write_report_json(out / "bench_dagger.json", report)
    print(f"\n{args.eval_episodes} seeded episodes at 30 deg, mu 0.35, deterministic:")
    for name, e in evals.items():
        print(f"  {name:7s} success {e['success_rate']:4.0%}  distance {e['distance_m']:.2f} m")
    print("round  beta  states  policy-vs-MPC MSE  within 0.1  rollout success  labelling s")
    for r in rounds:
        print(f"{r['round']:5d}  {r['beta']:4.2f}  {r['labelled_states']:6d}  "
              f"{r['action_mse']:17.4g}  {r['within_tolerance']:9.0%}  "
              f"{r['success_rate']:15.0%}  {r['labelling_time_s']:11.1f}")
    print(f"environment steps: {summary['expert_env_steps']} expert + "
          f"{summary['dagger_env_steps']} DAgger")
    print(f"wrote {out / 'bench_dagger.json'}")


if __name__ == "__main__":
    main()
