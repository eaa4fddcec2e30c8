"""Roll the model-based experts out over a distribution of scenarios and save the dataset.

Each episode draws a slope (from flat to beyond the paper's 30 degrees), a friction coefficient
around the paper's 0.35 and an expert (``collocation`` or ``mpc``); the environment adds its
initial joint noise. In a share of the episodes exploration noise is added to the executed action
while the expert's clean action is kept as the label, so a learner also sees states slightly off
the expert's path with the right answer there. Episodes run in parallel worker processes.

The episode loop (:func:`labelled_episode`: the expert labels every visited state, an
:class:`ActionChoice` decides what is executed) and the worker pool are shared with DAgger
(:mod:`wair_gym.training.dagger`), whose learner drives while the expert labels.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from multiprocessing.pool import Pool
from typing import Any, Protocol, TypeVar

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import wair_gym
from wair_gym.controllers.base import Controller
from wair_gym.core.config_hash import config_hash
from wair_gym.core.quantities import (
    env_kwargs_rule,
    episodes_rule,
    mu_rule,
    resolve_workers,
    seed_rule,
    slope_deg_rule,
    workers_rule,
)
from wair_gym.core.validation import check_choice, check_range
from wair_gym.envs.registration import wair_env_id_rule
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.experts.dataset import DEFAULT_EXPERTS_PATH, ExpertDataset, dataset_metadata

EXPERTS: tuple[str, ...] = ("collocation", "mpc")
T = TypeVar("T")


@dataclass(frozen=True)
class ExpertGenConfig:
    """What to roll out and where to save it."""

    out: str = DEFAULT_EXPERTS_PATH
    """Dataset file (.npz), written atomically; wair-train reads this one by default."""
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
        wair_env_id_rule("env_id", self.env_id)
        env_kwargs_rule("env_kwargs", self.env_kwargs)
        episodes_rule("episodes", self.episodes)
        if not self.experts:
            raise ValueError("experts needs at least one of " + ", ".join(EXPERTS))
        for e in self.experts:
            check_choice("experts", e, EXPERTS)
        lo, hi = self.slope_deg_range
        slope_deg_rule("slope_deg_range[0]", lo)
        slope_deg_rule("slope_deg_range[1]", hi)
        if hi < lo:
            raise ValueError(f"slope_deg_range must have low <= high, got {lo:g} {hi:g}")
        lo, hi = self.mu_range
        mu_rule("mu_range[0]", lo)
        mu_rule("mu_range[1]", hi)
        if hi < lo:
            raise ValueError(f"mu_range must have low <= high, got {lo:g} {hi:g}")
        check_range("action_noise_std", self.action_noise_std, 0.0, 1.0)
        check_range("noisy_fraction", self.noisy_fraction, 0.0, 1.0)
        seed_rule("seed", self.seed)
        workers_rule("workers", self.workers)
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


def cached_env(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    """This process's environment of ``env_id`` and ``env_kwargs``, made once and reused: building
    the scene costs more than a short episode."""
    key = config_hash({"id": env_id, "kw": env_kwargs})
    if _WORKER.get("key") != key:
        _WORKER["env"] = gym.make(env_id, **env_kwargs)
        _WORKER["key"] = key
    return _WORKER["env"]


def make_expert(name: str) -> Controller:
    """A fresh model-based expert by name (one of :data:`EXPERTS`)."""
    if name == "collocation":
        from wair_gym.controllers.collocation import CollocationController

        return CollocationController()
    if name == "mpc":
        from wair_gym.controllers.mpc import MPCController

        return MPCController()
    raise ValueError(f"expert {name!r} is not one of {', '.join(EXPERTS)}")


class ActionChoice(Protocol):
    """Decides which action a labelled episode executes, given the expert's label."""

    def reset(self, env: WairHuskyEnv) -> None:
        """Called after every ``env.reset``, before the first step."""
        ...

    def choose(self, obs: np.ndarray, label: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        """The (normalised) action to execute in the state where the expert chose ``label``."""
        ...


@dataclass
class NoisyLabel:
    """Executes the expert's label, plus clipped Gaussian noise of ``noise_std`` when positive."""

    noise_std: float
    seed: int

    def reset(self, env: WairHuskyEnv) -> None:
        self._rng = np.random.default_rng([self.seed, 7919])

    def choose(self, obs: np.ndarray, label: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        if self.noise_std <= 0.0:
            return label
        noise = self._rng.normal(0.0, self.noise_std, size=label.shape)
        return np.clip(label + noise, -1.0, 1.0).astype(np.float32)


def labelled_episode(
    env: gym.Env,
    expert: Controller,
    choice: ActionChoice,
    seed: int,
    options: dict[str, Any],
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """One episode in which ``expert`` labels every visited state and ``choice`` picks the
    executed action: observations, labels, executed actions, rewards and the outcome.

    The expert's ``act`` runs at every step, whatever is executed: a re-planning expert keeps its
    clock and warm start only that way. The outcome's ``label_time_s`` is the time spent in it.
    """
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=options)
    expert.reset(base)
    choice.reset(base)
    rows: dict[str, list[Any]] = {"obs": [], "label": [], "executed": [], "reward": []}
    label_time_s = 0.0
    done = False
    while not done:
        t0 = time.perf_counter()
        label = np.asarray(expert.act(obs, base), dtype=np.float32)
        label_time_s += time.perf_counter() - t0
        executed = np.asarray(choice.choose(obs, label, base), dtype=np.float32)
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
        "return": float(np.sum(arrays["rewards"], dtype=np.float64)),
        "label_time_s": label_time_s,
    }
    return arrays, outcome


def episode_dataset(arrays: dict[str, np.ndarray]) -> ExpertDataset:
    """The arrays of :func:`labelled_episode` as a one-episode dataset (no metadata)."""
    starts = np.zeros(len(arrays["rewards"]), dtype=bool)
    starts[0] = True
    return ExpertDataset(
        arrays["observations"], arrays["actions"], arrays["rewards"], starts, {},
        arrays["executed_actions"],
    )


def rollout_episode(
    env_id: str, env_kwargs: dict[str, Any], spec: EpisodeSpec
) -> tuple[EpisodeSpec, dict[str, np.ndarray], dict[str, Any]]:
    """One expert episode: observations, clean labels, executed actions, rewards."""
    arrays, outcome = labelled_episode(
        cached_env(env_id, env_kwargs),
        make_expert(spec.expert),
        NoisyLabel(spec.noise_std, spec.seed),
        spec.seed,
        {"slope_deg": spec.slope_deg, "mu": spec.mu},
    )
    return spec, arrays, outcome


def _rollout_star(args: tuple[str, dict[str, Any], EpisodeSpec]) -> Any:
    return rollout_episode(*args)


def compile_step_kernels(env: gym.Env, seed: int = 0) -> None:
    """Reset ``env`` and step it once, which compiles the step's kernels (or loads them): worker
    processes started afterwards load them from the cache instead of each compiling them at once."""
    env.reset(seed=seed)
    env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))


@contextlib.contextmanager
def worker_pool(
    workers: int, jobs: int, initializer: Callable[[], None] | None = None
) -> Iterator[Pool | None]:
    """A pool of ``min(workers, jobs)`` worker processes (``workers`` 0: every core), or None
    when that is one (the jobs then
    run in this process). Workers are forked from a fresh server process, not from this one, so
    they inherit no threads or open simulator state."""
    n = min(resolve_workers(workers), jobs)
    if n <= 1:
        yield None
        return
    with mp.get_context("forkserver").Pool(n, initializer=initializer) as pool:
        yield pool


def _indexed_call(args: tuple[Callable[[Any], Any], int, Any]) -> tuple[int, Any]:
    fn, index, job = args
    return index, fn(job)


def run_jobs(
    fn: Callable[[Any], T], jobs: Sequence[Any], pool: Pool | None, bar: tqdm | None = None
) -> list[T]:
    """``[fn(job) for job in jobs]``, in ``pool`` when there is one (``fn`` and the jobs must
    pickle then); ``bar`` advances as jobs finish."""
    results: dict[int, T] = {}
    tasks = [(fn, i, job) for i, job in enumerate(jobs)]
    done = pool.imap_unordered(_indexed_call, tasks) if pool is not None else map(_indexed_call, tasks)
    for index, result in done:
        results[index] = result
        if bar is not None:
            bar.update(1)
    return [results[i] for i in range(len(jobs))]


def generate(cfg: ExpertGenConfig, progress: bool = True) -> ExpertDataset:
    """Roll out every episode of ``cfg`` (in parallel) and save the dataset."""
    specs = episode_specs(cfg)
    env = gym.make(cfg.env_id, **cfg.env_kwargs)
    compile_step_kernels(env, cfg.seed)
    jobs = [(cfg.env_id, dict(cfg.env_kwargs), s) for s in specs]
    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc="expert episodes", disable=not progress)
    with worker_pool(cfg.workers, len(jobs)) as pool:
        results = run_jobs(_rollout_star, jobs, pool, bar)
    bar.close()
    parts = []
    episodes_meta = []
    for spec, arrays, outcome in results:
        parts.append(episode_dataset(arrays))
        episodes_meta.append({**asdict(spec), **outcome})
    from wair_gym.controllers.collocation import default_friction_margin
    from wair_gym.controllers.mpc import MPCConfig

    meta = dataset_metadata(
        env,
        package_version=wair_gym.__version__,
        generator=asdict(cfg),
        experts=list(cfg.experts),
        expert_settings={
            "mpc": asdict(MPCConfig()),
            "collocation": {"friction_margin": default_friction_margin(env.unwrapped.body_mode)},
        },
        episodes=episodes_meta,
        generation_time_s=time.perf_counter() - t0,
    )
    meta["config_hash"] = config_hash({"env": meta["env_config_hash"], "gen": asdict(cfg)})
    ds = ExpertDataset.concatenate(parts, meta)
    ds.save(cfg.out)
    env.close()
    return ds
