"""Roll the model-based experts out over a distribution of scenarios and save the dataset.

Each episode draws a slope (from flat to beyond the paper's 30 degrees), a friction coefficient
around the paper's 0.35 and an expert (``collocation`` or ``mpc``); the environment adds its
initial joint noise. In a share of the episodes exploration noise is added to the executed action
while the expert's clean action is kept as the label, so a learner also sees states slightly off
the expert's path with the right answer there. Episodes run in parallel worker processes.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import wair_gym
from wair_gym._validation import check_range
from wair_gym.atomic import atomic_write_json
from wair_gym.config_hash import config_hash
from wair_gym.envs.randomization import TASKS
from wair_gym.envs.registration import ENV_IDS
from wair_gym.experts.dataset import ExpertDataset, dataset_metadata

EXPERTS: tuple[str, ...] = ("collocation", "mpc")


@dataclass(frozen=True)
class ExpertGenConfig:
    """What to roll out and where to save it."""

    out: str = "results/experts.npz"
    """Dataset file (.npz), written atomically."""
    env_id: str = "WairHusky-v1"
    """Environment id (the dataset is tied to its configuration hash)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Environment keyword arguments (slope and friction vary per episode on top of them)."""
    episodes: int = 8
    """Number of episodes."""
    experts: tuple[str, ...] = EXPERTS
    """Experts to alternate between: collocation, mpc."""
    slope_deg_range: tuple[float, float] = (0.0, 35.0)
    """Uniform range of incline angles, degrees."""
    mu_range: tuple[float, float] = (0.30, 0.45)
    """Uniform range of ground friction coefficients."""
    action_noise_std: float = 0.05
    """Std of Gaussian noise on the executed (normalised) action in noisy episodes."""
    noisy_fraction: float = 0.5
    """Share of episodes with action noise."""
    seed: int = 0
    """Episode i uses reset seed seed + i and its own scenario draw."""
    workers: int = 2
    """Parallel worker processes."""

    def __post_init__(self) -> None:
        if self.env_id not in ENV_IDS:
            raise ValueError(f"env_id must be one of {', '.join(ENV_IDS)}; got {self.env_id!r}")
        if int(self.episodes) != self.episodes or self.episodes < 1:
            raise ValueError(f"episodes must be a positive integer, got {self.episodes!r}")
        for e in self.experts:
            if e not in EXPERTS:
                raise ValueError(f"expert {e!r} is not one of {', '.join(EXPERTS)}")
        if not self.experts:
            raise ValueError("experts needs at least one of " + ", ".join(EXPERTS))
        lo, hi = self.slope_deg_range
        check_range("slope_deg_range[0]", lo, 0.0, 80.0)
        check_range("slope_deg_range[1]", hi, lo, 80.0)
        lo, hi = self.mu_range
        check_range("mu_range[0]", lo, 0.0, 2.0, low_inclusive=False)
        check_range("mu_range[1]", hi, lo, 2.0)
        check_range("action_noise_std", self.action_noise_std, 0.0, 1.0)
        check_range("noisy_fraction", self.noisy_fraction, 0.0, 1.0)
        if int(self.workers) != self.workers or self.workers < 1:
            raise ValueError(f"workers must be a positive integer, got {self.workers!r}")
        if not str(self.out).endswith(".npz"):
            raise ValueError(f"out must be a .npz file, got {self.out!r}")


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode's draw."""

    index: int
    seed: int
    slope_deg: float
    mu: float
    expert: str
    noise_std: float


def episode_specs(cfg: ExpertGenConfig) -> list[EpisodeSpec]:
    """The scenario draws of every episode (fixed by ``cfg.seed``)."""
    rng = np.random.default_rng(cfg.seed)
    specs = []
    for i in range(cfg.episodes):
        slope = float(rng.uniform(*cfg.slope_deg_range))
        mu = float(rng.uniform(*cfg.mu_range))
        noisy = bool(rng.uniform() < cfg.noisy_fraction)
        specs.append(
            EpisodeSpec(
                index=i,
                seed=cfg.seed + i,
                slope_deg=round(slope, 3),
                mu=round(mu, 4),
                expert=cfg.experts[i % len(cfg.experts)],
                noise_std=cfg.action_noise_std if noisy else 0.0,
            )
        )
    return specs


_WORKER: dict[str, Any] = {}


def _worker_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    key = config_hash({"id": env_id, "kw": env_kwargs})
    if _WORKER.get("key") != key:
        _WORKER["env"] = gym.make(env_id, **env_kwargs)
        _WORKER["key"] = key
    return _WORKER["env"]


def _make_expert(name: str) -> Any:
    if name == "collocation":
        from wair_gym.controllers.collocation import CollocationController

        return CollocationController()
    from wair_gym.controllers.mpc import MPCController

    return MPCController()


def rollout_episode(
    env_id: str, env_kwargs: dict[str, Any], spec: EpisodeSpec
) -> tuple[EpisodeSpec, dict[str, np.ndarray], dict[str, Any]]:
    """One expert episode: observations, clean labels, executed actions, rewards."""
    env = _worker_env(env_id, env_kwargs)
    base = env.unwrapped
    obs, info = env.reset(seed=spec.seed, options={"slope_deg": spec.slope_deg, "mu": spec.mu})
    expert = _make_expert(spec.expert)
    expert.reset(base)
    noise_rng = np.random.default_rng([spec.seed, 7919])
    rows: dict[str, list[Any]] = {"obs": [], "label": [], "executed": [], "reward": []}
    done = False
    while not done:
        label = np.asarray(expert.act(obs, base), dtype=np.float32)
        executed = label
        if spec.noise_std > 0.0:
            noise = noise_rng.normal(0.0, spec.noise_std, size=label.shape)
            executed = np.clip(label + noise, -1.0, 1.0).astype(np.float32)
        rows["obs"].append(obs)
        rows["label"].append(label)
        rows["executed"].append(executed)
        obs, reward, term, trunc, info = env.step(executed)
        rows["reward"].append(reward)
        done = term or trunc
    arrays = {
        "observations": np.asarray(rows["obs"], dtype=np.float32),
        "actions": np.asarray(rows["label"], dtype=np.float32),
        "executed_actions": np.asarray(rows["executed"], dtype=np.float32),
        "rewards": np.asarray(rows["reward"], dtype=np.float32),
    }
    outcome = {
        "distance_along_slope_m": float(info["distance_along_slope_m"]),
        "is_success": bool(info["is_success"]),
        "fell": bool(info["fell"]),
        "steps": len(rows["reward"]),
    }
    return spec, arrays, outcome


def _rollout_star(args: tuple[str, dict[str, Any], EpisodeSpec]) -> Any:
    return rollout_episode(*args)


def generate(cfg: ExpertGenConfig, progress: bool = True) -> ExpertDataset:
    """Roll out every episode of ``cfg`` (in parallel) and save the dataset."""
    specs = episode_specs(cfg)
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    # One step here compiles the step's kernels (or loads them) before any worker starts: the
    # workers then load them from the cache instead of each compiling them at once.
    env.reset(seed=cfg.seed)
    env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
    jobs = [(cfg.env_id, dict(cfg.env_kwargs), s) for s in specs]
    results: list[Any] = []
    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc="expert episodes", disable=not progress)
    if cfg.workers > 1 and len(jobs) > 1:
        ctx = mp.get_context("forkserver")
        with ctx.Pool(min(cfg.workers, len(jobs))) as pool:
            for r in pool.imap_unordered(_rollout_star, jobs):
                results.append(r)
                bar.update(1)
    else:
        for job in jobs:
            results.append(_rollout_star(job))
            bar.update(1)
    bar.close()
    results.sort(key=lambda r: r[0].index)
    parts = []
    episodes_meta = []
    for spec, arrays, outcome in results:
        n = len(arrays["rewards"])
        starts = np.zeros(n, dtype=bool)
        starts[0] = True
        parts.append(
            ExpertDataset(
                arrays["observations"], arrays["actions"], arrays["rewards"], starts, {},
                arrays["executed_actions"],
            )
        )
        episodes_meta.append({**asdict(spec), **outcome})
    from wair_gym.controllers.mpc import MPCConfig

    meta = dataset_metadata(
        env,
        package_version=wair_gym.__version__,
        generator=asdict(cfg),
        experts=list(cfg.experts),
        expert_settings={"mpc": asdict(MPCConfig())},
        episodes=episodes_meta,
        generation_time_s=time.perf_counter() - t0,
    )
    meta["config_hash"] = config_hash({"env": meta["env_config_hash"], "gen": asdict(cfg)})
    ds = ExpertDataset.concatenate(parts, meta)
    ds.save(cfg.out)
    env.close()
    return ds


def build_parser() -> argparse.ArgumentParser:
    d = ExpertGenConfig()
    ap = argparse.ArgumentParser(
        prog="wair-experts", description="Roll out the collocation and MPC experts and save "
        "observations, clean expert actions, rewards and episode boundaries."
    )
    ap.add_argument("--out", default=d.out, help="dataset file (.npz)")
    ap.add_argument("--env", default=d.env_id, help="environment id")
    ap.add_argument("--task", default="nominal", choices=tuple(TASKS),
                    help="named domain randomisation of the environment (the experts are not "
                    "told its draws)")
    ap.add_argument("--episodes", type=int, default=d.episodes)
    ap.add_argument("--experts", nargs="+", default=list(d.experts), help="collocation, mpc")
    ap.add_argument("--slope-range", nargs=2, type=float, default=list(d.slope_deg_range),
                    metavar=("LOW", "HIGH"), help="incline angles, degrees")
    ap.add_argument("--mu-range", nargs=2, type=float, default=list(d.mu_range),
                    metavar=("LOW", "HIGH"), help="friction coefficients")
    ap.add_argument("--action-noise", type=float, default=d.action_noise_std)
    ap.add_argument("--noisy-fraction", type=float, default=d.noisy_fraction)
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--workers", type=int, default=d.workers)
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = ExpertGenConfig(
            out=args.out, env_id=args.env, episodes=args.episodes, experts=tuple(args.experts),
            env_kwargs={} if args.task == "nominal" else {"domain_randomization": args.task},
            slope_deg_range=tuple(args.slope_range), mu_range=tuple(args.mu_range),
            action_noise_std=args.action_noise, noisy_fraction=args.noisy_fraction,
            seed=args.seed, workers=args.workers,
        )
    except ValueError as exc:
        print(f"wair-experts: error: {exc}", file=sys.stderr)
        return 2
    ds = generate(cfg, progress=not args.quiet)
    summary = {
        "transitions": len(ds),
        "episodes": ds.n_episodes,
        "success_rate": float(np.mean([e["is_success"] for e in ds.metadata["episodes"]])),
        "out": str(Path(cfg.out)),
    }
    atomic_write_json(Path(cfg.out).with_suffix(".summary.json"), summary)
    print(f"wair-experts: {summary['transitions']} transitions in {summary['episodes']} episodes "
          f"(expert success {summary['success_rate']:.0%}) -> {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
