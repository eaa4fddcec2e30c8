"""``wair-pipeline``: the quick default end-to-end run.

1. solve the paper's collocation problem (30 deg, mu 0.35) and plot it;
2. roll the collocation and MPC experts out over a scenario distribution (the expert dataset);
3. behaviour-clone the dataset onto a PPO policy and fine-tune it with PPO;
4. evaluate the policy against the baselines (no thrust, collocation) on seeded episodes;
5. print the comparison.

Every stage writes into its own folder under ``--out`` and is skipped when its result is already
there, so an interrupted pipeline resumes where it stopped (``--force`` redoes everything).
Budgets are small by default; raise them with the flags for real training.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from wair_gym._validation import check_range
from wair_gym.atomic import atomic_write_json


@dataclass(frozen=True)
class PipelineConfig:
    """Budgets and scenario of the default pipeline."""

    out: str = "results/pipeline"
    """Output folder (one sub-folder per stage)."""
    slope_deg: float = 30.0
    """Evaluation incline, degrees (the paper's headline)."""
    mu: float = 0.35
    """Evaluation friction coefficient."""
    expert_episodes: int = 6
    """Expert episodes in the dataset."""
    bc_epochs: int = 30
    """Behaviour-cloning epochs."""
    ppo_timesteps: int = 4096
    """PPO fine-tuning environment steps."""
    eval_episodes: int = 3
    """Evaluation episodes per controller."""
    seed: int = 0
    """Seed of every stage."""
    force: bool = False
    """Redo stages whose results exist."""

    def __post_init__(self) -> None:
        check_range("--slope-deg", self.slope_deg, 0.0, 80.0)
        check_range("--mu", self.mu, 0.0, 2.0, low_inclusive=False)
        for name in ("expert_episodes", "eval_episodes"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be a positive integer, got {v!r}")
        for name in ("bc_epochs", "ppo_timesteps"):
            v = getattr(self, name)
            if int(v) != v or v < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be an integer >= 0, got {v!r}")


def _stage(name: str, done: bool, force: bool) -> bool:
    """Print the stage header; return True if it must run."""
    if done and not force:
        print(f"== {name}: done already, skipped (use --force to redo)", flush=True)
        return False
    print(f"== {name}", flush=True)
    return True


def run(cfg: PipelineConfig) -> int:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "pipeline_config.json", asdict(cfg))
    t0 = time.perf_counter()

    coll_dir = out / "collocation"
    if _stage("1/4 collocation: the paper's optimal thrust wrench", (coll_dir / "summary.json").is_file(), cfg.force):
        from wair_gym.collocation.cli import main as collocate

        rc = collocate(["--slope-deg", str(cfg.slope_deg), "--mu", str(cfg.mu), "--out", str(coll_dir)])
        if rc != 0:
            print(f"wair-pipeline: collocation failed (exit {rc}); see {coll_dir / 'summary.json'}")
            return rc

    experts = out / "experts.npz"
    if _stage("2/4 expert dataset (collocation and MPC rollouts)", experts.is_file(), cfg.force):
        from wair_gym.experts.generate import main as make_experts

        rc = make_experts(["--out", str(experts), "--episodes", str(cfg.expert_episodes),
                           "--seed", str(cfg.seed)])
        if rc != 0:
            return rc

    train_dir = out / "train"
    if _stage("3/4 behaviour cloning, then PPO fine-tuning", (train_dir / "train_summary.json").is_file(), cfg.force):
        from wair_gym.training.cli import main as train

        if cfg.force and train_dir.exists():
            shutil.rmtree(train_dir)
        rc = train([
            "--env", "WairHusky-v0", "--experts", str(experts), "--out", str(train_dir),
            "--seed", str(cfg.seed), "--bc-epochs", str(cfg.bc_epochs),
            "--ppo-timesteps", str(cfg.ppo_timesteps),
            *(["--resume"] if train_dir.exists() else []),
        ])
        if rc != 0:
            return rc

    eval_dir = out / "eval"
    if _stage("4/4 evaluation against the baselines", (eval_dir / "metrics.json").is_file(), cfg.force):
        from wair_gym.evaluation.cli import main as evaluate

        rc = evaluate([
            "--controller", "none", "collocation", "policy", "--policy", str(train_dir),
            "--slope-deg", str(cfg.slope_deg), "--mu", str(cfg.mu),
            "--episodes", str(cfg.eval_episodes), "--seed", str(cfg.seed + 10_000),
            "--out", str(eval_dir),
        ])
        if rc != 0:
            return rc
    else:
        from wair_gym.evaluation.metrics import METRIC_NAMES

        metrics = json.loads((eval_dir / "metrics.json").read_text())
        for m in METRIC_NAMES:
            print(f"{m:24s}" + "".join(
                f"{name}={v[m]['mean']:.3f}  " for name, v in metrics.items()
            ))
    print(f"\nwair-pipeline: finished in {time.perf_counter() - t0:.0f} s; results in {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    d = PipelineConfig()
    ap = argparse.ArgumentParser(prog="wair-pipeline", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=d.out)
    ap.add_argument("--slope-deg", type=float, default=d.slope_deg)
    ap.add_argument("--mu", type=float, default=d.mu)
    ap.add_argument("--expert-episodes", type=int, default=d.expert_episodes)
    ap.add_argument("--bc-epochs", type=int, default=d.bc_epochs)
    ap.add_argument("--ppo-timesteps", type=int, default=d.ppo_timesteps)
    ap.add_argument("--eval-episodes", type=int, default=d.eval_episodes)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--force", action="store_true", help="redo stages whose results exist")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = PipelineConfig(
            out=args.out, slope_deg=args.slope_deg, mu=args.mu,
            expert_episodes=args.expert_episodes, bc_epochs=args.bc_epochs,
            ppo_timesteps=args.ppo_timesteps, eval_episodes=args.eval_episodes,
            seed=args.seed, force=args.force,
        )
    except ValueError as exc:
        print(f"wair-pipeline: error: {exc}", file=sys.stderr)
        return 2
    return run(cfg)


if __name__ == "__main__":
    sys.exit(main())
