"""DAgger between behaviour cloning and PPO, with a model-based expert as the labeller.

Dataset aggregation (Ross, Gordon and Bagnell, 2011): in round k (counted from 0) the current
policy drives ``dagger.episodes_per_round`` episodes through the environment with its
deterministic action, while the expert runs alongside on the same simulator state and labels every
visited state with its own action. The default expert is the MPC, which re-plans from the measured
state and so can label states the expert itself would never visit; its ``act`` runs at every step
(its re-planning clock and warm start depend on it) although its action is executed only with
probability beta_k = ``beta0 * beta_decay**k``, drawn anew at every step. ``beta0`` is 0 by
default: BC has already fitted the expert's own state distribution, so DAgger proper starts with
the policy in control. The labelled states join the expert dataset as new episodes, and the policy
is re-fitted on the aggregate by behaviour cloning (``dagger.epochs`` passes, the other ``bc``
settings), continuing from its current weights under the observation normalisation frozen on the
original dataset. The critic is not re-fitted: the returns-to-go of the aggregate would mix the
expert's episodes with the learner's.

Episodes run in worker processes (the MPC is single-threaded Python and IPOPT) through the
experts' own episode loop (:func:`wair_gym.experts.generate.labelled_episode`). Episode i of round
k has a reset seed and, where ``dagger.slope_deg_range`` / ``dagger.mu_range`` are set, a slope
and friction drawn from a stream of the run seed and k: rounds differ from each other and are
reproducible. Without ranges the environment's own kwargs (and its domain randomisation, drawn
from the reset seed) set the scenario.

Agreement of a round compares the policy's action with the expert's label on the states the round
visited (in the normalised action space [-1, 1]): the mean squared error over states and action
dimensions (the units of BC's action MSE), and the fraction of states at which every component is
within :data:`AGREEMENT_TOLERANCE`. Both describe the policy before the round's re-fit.

Files in the run folder, written only when a round has completed::

    dagger/round_<k>_policy.zip   the policy after round k's re-fit (SB3 PPO zip)
    dagger_dataset.npz            the expert dataset followed by every completed round's episodes;
                                  metadata['dagger'] holds the round records and episode outcomes
    dagger_summary.json           the round records and step counts (DAggerResult)
    dagger_policy.zip             the policy after the last round, and beside it
    dagger_vecnormalize.pkl       its (unchanged) observation normalisation
    dagger_policy.{json,safetensors}  the same policy as a safe artefact (wair_gym.runs.policy_artefact)

The dataset is the commit point: it is written after the round's policy, so a run interrupted at
any moment resumes from the last round the dataset holds, with that round's policy, and relabels
no finished round. TensorBoard gets ``dagger/`` scalars once per round with step = the round index
k; ``dagger/labelled_states_total`` is the environment-step axis (every labelled state is one
environment step of the learner).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.pool import Pool
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecNormalize

from wair_gym.controllers.base import Controller
from wair_gym.controllers.policy import PolicyController
from wair_gym.core.config_hash import to_jsonable
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.experts.generate import (
    cached_env,
    compile_step_kernels,
    episode_dataset,
    labelled_episode,
    make_expert,
    run_jobs,
    worker_pool,
)
from wair_gym.runs.atomic import atomic_write_json
from wair_gym.runs.run_folder import DAGGER_NORMALIZER, DAGGER_POLICY
from wair_gym.training.bc import behaviour_clone
from wair_gym.training.config import DAggerConfig, TrainConfig
from wair_gym.training.ppo import save_model, save_policy

log = logging.getLogger("wair_gym.training")

DAGGER_DATASET = "dagger_dataset.npz"
DAGGER_SUMMARY = "dagger_summary.json"
ROUNDS_DIR = "dagger"
AGREEMENT_TOLERANCE = 0.1
"""Largest per-component difference (normalised action units, i.e. 5 % of the range) at which the
policy's action counts as agreeing with the expert's."""

_SEED_STREAM = 0xDA66E2
"""Mixed into the run seed for the episodes' draws, apart from the other uses of the seed."""
_MIXTURE_STREAM = 104_729
"""Mixed into an episode's seed for its beta draws (the experts' noise uses 7919)."""
_MAY_CHANGE_ON_RESUME = ("rounds", "workers")
"""DAgger fields that may differ between an interrupted run and its continuation."""

ExpertFactory = Callable[[], Controller]
"""Makes a fresh expert for one episode (it must pickle when episodes run in worker processes)."""


@dataclass(frozen=True)
class DAggerEpisodeSpec:
    """One episode of a round: its reset seed, scenario and mixing probability."""

    round: int
    index: int
    seed: int
    slope_deg: float | None
    """Reset option (None: the environment's own)."""
    mu: float | None
    """Reset option (None: the environment's own)."""
    beta: float

    def reset_options(self) -> dict[str, float]:
        options = {"slope_deg": self.slope_deg, "mu": self.mu}
        return {k: v for k, v in options.items() if v is not None}


def round_specs(config: DAggerConfig, run_seed: int, round_index: int) -> list[DAggerEpisodeSpec]:
    """The episodes of round ``round_index`` (fixed by the run seed and the round)."""
    rng = np.random.default_rng([run_seed, _SEED_STREAM, round_index])
    specs = []
    for i in range(config.episodes_per_round):
        seed = int(rng.integers(0, 2**31 - 1))
        slope = None if config.slope_deg_range is None else float(rng.uniform(*config.slope_deg_range))
        mu = None if config.mu_range is None else float(rng.uniform(*config.mu_range))
        specs.append(
            DAggerEpisodeSpec(
                round=round_index,
                index=i,
                seed=seed,
                slope_deg=None if slope is None else round(slope, 3),
                mu=None if mu is None else round(mu, 4),
                beta=config.beta(round_index),
            )
        )
    return specs


@dataclass(frozen=True)
class Agreement:
    """How closely the policy's actions match the expert's labels on the same states."""

    action_mse: float
    """Mean squared difference over states and action dimensions."""
    within_tolerance: float
    """Fraction of states whose every action component is within the tolerance."""


def action_agreement(
    policy_actions: np.ndarray, expert_actions: np.ndarray, tolerance: float = AGREEMENT_TOLERANCE
) -> Agreement:
    """Agreement of (N, act_dim) policy actions with the expert's labels at the same N states."""
    p = np.asarray(policy_actions, dtype=np.float64)
    e = np.asarray(expert_actions, dtype=np.float64)
    if p.shape != e.shape or p.ndim != 2 or len(p) == 0:
        raise ValueError(f"agreement needs two equal (N >= 1, dim) arrays, got {p.shape} and {e.shape}")
    diff = p - e
    return Agreement(
        action_mse=float(np.mean(diff**2)),
        within_tolerance=float(np.mean(np.max(np.abs(diff), axis=1) <= tolerance)),
    )


@dataclass
class LearnerWithExpertMixture:
    """Executes the learner's action, or the expert's label with probability ``beta`` at each
    step; records the learner's action at every visited state (for the agreement)."""

    learner: Controller
    beta: float
    seed: int
    learner_actions: list[np.ndarray] = field(default_factory=list)
    expert_steps: int = 0
    """Steps that executed the expert's label."""

    def reset(self, env: WairHuskyEnv) -> None:
        self.learner.reset(env)
        self._rng = np.random.default_rng([self.seed, _MIXTURE_STREAM])
        self.learner_actions = []
        self.expert_steps = 0

    def choose(self, obs: np.ndarray, label: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        action = np.asarray(self.learner.act(obs, env), dtype=np.float32)
        self.learner_actions.append(action)
        if self._rng.uniform() < self.beta:
            self.expert_steps += 1
            return label
        return action


@dataclass(frozen=True)
class DAggerJob:
    """What a worker needs for one episode."""

    env_id: str
    env_kwargs: dict[str, Any]
    spec: DAggerEpisodeSpec
    learner: Controller
    make_expert: ExpertFactory


def dagger_episode(
    job: DAggerJob,
) -> tuple[DAggerEpisodeSpec, dict[str, np.ndarray], dict[str, Any]]:
    """One episode driven by the learner (and the beta mixture) and labelled by the expert:
    the arrays of :func:`labelled_episode` plus ``learner_actions``, and the outcome."""
    choice = LearnerWithExpertMixture(job.learner, job.spec.beta, job.spec.seed)
    arrays, outcome = labelled_episode(
        cached_env(job.env_id, job.env_kwargs),
        job.make_expert(),
        choice,
        job.spec.seed,
        job.spec.reset_options(),
    )
    arrays["learner_actions"] = np.asarray(choice.learner_actions, dtype=np.float32)
    outcome["expert_steps"] = choice.expert_steps
    return job.spec, arrays, outcome


def _one_torch_thread() -> None:
    # Worker processes share the cores; the learner's small MLP gains nothing from more threads.
    th.set_num_threads(1)


@dataclass(frozen=True)
class RoundRollouts:
    """The labelled episodes of one round."""

    specs: tuple[DAggerEpisodeSpec, ...]
    episodes: tuple[ExpertDataset, ...]
    """One dataset per episode: the expert's labels at the states the learner visited."""
    learner_actions: np.ndarray
    """(N, act_dim) the learner's action at every labelled state, in order."""
    outcomes: tuple[dict[str, Any], ...]
    wall_time_s: float

    @property
    def labels(self) -> np.ndarray:
        return np.concatenate([e.actions for e in self.episodes])

    @property
    def n_states(self) -> int:
        return sum(len(e) for e in self.episodes)


def collect_round(
    config: TrainConfig,
    round_index: int,
    learner: Controller,
    pool: Pool | None,
    expert_factory: ExpertFactory,
) -> RoundRollouts:
    """Roll out round ``round_index``'s episodes with ``learner`` while the expert labels."""
    specs = round_specs(config.dagger, config.seed, round_index)
    jobs = [
        DAggerJob(config.env_id, dict(config.env_kwargs), spec, learner, expert_factory)
        for spec in specs
    ]
    t0 = time.perf_counter()
    results = run_jobs(dagger_episode, jobs, pool)
    wall = time.perf_counter() - t0
    return RoundRollouts(
        specs=tuple(r[0] for r in results),
        episodes=tuple(episode_dataset(r[1]) for r in results),
        learner_actions=np.concatenate([r[1]["learner_actions"] for r in results]),
        outcomes=tuple(r[2] for r in results),
        wall_time_s=wall,
    )


@dataclass(frozen=True)
class DAggerRound:
    """What one completed round did and measured."""

    round: int
    beta: float
    episodes: int
    labelled_states: int
    """States the expert labelled in this round (= environment steps of its episodes)."""
    labelled_states_total: int
    """Labelled states of all rounds so far (the aggregate beyond the expert dataset)."""
    expert_steps: int
    """Steps of this round that executed the expert's action (the beta mixture)."""
    action_mse: float
    """Agreement before the re-fit: mean squared policy - expert action difference."""
    within_tolerance: float
    """Agreement before the re-fit: fraction of states within AGREEMENT_TOLERANCE."""
    success_rate: float
    """Share of the round's episodes that succeeded (the policy, or the mixture if beta > 0)."""
    fall_rate: float
    episode_return_mean: float
    distance_mean_m: float
    labelling_time_s: float
    """Time spent in the expert's act(), summed over the round's episodes."""
    rollout_time_s: float
    """Wall-clock time of the round's episodes (in parallel across the workers)."""
    refit_train_action_mse: float
    refit_val_action_mse: float
    """Action MSE after the re-fit on the aggregate's training and held-out episodes."""


@dataclass(frozen=True)
class DAggerResult:
    """The DAgger stage of a run (also written as ``dagger_summary.json``)."""

    expert: str
    tolerance: float
    expert_env_steps: int
    """Transitions of the expert dataset (environment steps of the expert roll-outs)."""
    env_steps: int
    """Environment steps of the DAgger roll-outs (every one labelled)."""
    resumed_after_rounds: int
    """Rounds found completed on disk when this session started (0 for a fresh run)."""
    rounds: tuple[DAggerRound, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DAggerResult:
        rounds = tuple(DAggerRound(**r) for r in data.get("rounds", []))
        return cls(**{k: v for k, v in data.items() if k != "rounds"}, rounds=rounds)


def round_policy_path(run_dir: Path, round_index: int) -> Path:
    return run_dir / ROUNDS_DIR / f"round_{round_index:03d}_policy.zip"


def _settings(config: TrainConfig) -> dict[str, Any]:
    """What the aggregate depends on, besides the policy: a resumed run must share it."""
    dagger = {k: v for k, v in to_jsonable(config.dagger).items() if k not in _MAY_CHANGE_ON_RESUME}
    return {"dagger": dagger, "seed": config.seed, "env_id": config.env_id,
            "env_kwargs": to_jsonable(config.env_kwargs), "bc": to_jsonable(config.bc)}


def _differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    """Dotted names of the entries where two nested mappings differ."""
    out = []
    for key in sorted(a.keys() | b.keys()):
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += _differences(x, y, f"{prefix}{key}.")
        elif x != y:
            out.append(prefix + key)
    return out


@dataclass
class _Progress:
    aggregate: ExpertDataset
    rounds: list[DAggerRound]
    episodes: list[dict[str, Any]]


def _load_progress(config: TrainConfig, dataset: ExpertDataset, run_dir: Path) -> _Progress:
    """The completed rounds of an interrupted run, checked against this run's config and data."""
    path = run_dir / DAGGER_DATASET
    if not path.is_file():
        return _Progress(dataset, [], [])
    agg = ExpertDataset.load(path)
    meta = agg.metadata.get("dagger")
    if not isinstance(meta, dict):
        raise ValueError(f"{str(path)!r} has no DAgger metadata; move it away to start DAgger anew")
    differing = _differences(meta.get("settings") or {}, to_jsonable(_settings(config)))
    if differing:
        raise ValueError(
            f"{str(path)!r} was aggregated with other settings than this run's: "
            f"{', '.join(differing)} differ"
        )
    n = len(dataset)
    starts_with_dataset = len(agg) >= n and all(
        np.array_equal(getattr(agg, a)[:n], getattr(dataset, a))
        for a in ("observations", "actions", "rewards", "episode_starts")
    )
    if not starts_with_dataset:
        raise ValueError(f"{str(path)!r} does not start with this run's expert dataset")
    rounds = [DAggerRound(**r) for r in meta["rounds"]]
    if len(rounds) > config.dagger.rounds:
        raise ValueError(
            f"{str(path)!r} holds {len(rounds)} rounds, more than dagger.rounds = "
            f"{config.dagger.rounds}"
        )
    if len(agg) != n + sum(r.labelled_states for r in rounds):
        raise ValueError(f"{str(path)!r} holds a different number of states than its rounds record")
    if rounds and not round_policy_path(run_dir, rounds[-1].round).is_file():
        raise ValueError(
            f"{str(round_policy_path(run_dir, rounds[-1].round))!r}, the policy of the last "
            f"completed DAgger round, is missing"
        )
    return _Progress(agg, rounds, list(meta["episodes"]))


def _round_record(
    round_index: int,
    rollouts: RoundRollouts,
    agreement: Agreement,
    total: int,
    refit_train_mse: float,
    refit_val_mse: float,
    beta: float,
) -> DAggerRound:
    out = rollouts.outcomes
    return DAggerRound(
        round=round_index,
        beta=beta,
        episodes=len(out),
        labelled_states=rollouts.n_states,
        labelled_states_total=total,
        expert_steps=int(sum(o["expert_steps"] for o in out)),
        action_mse=agreement.action_mse,
        within_tolerance=agreement.within_tolerance,
        success_rate=float(np.mean([o["is_success"] for o in out])),
        fall_rate=float(np.mean([o["fell"] for o in out])),
        episode_return_mean=float(np.mean([o["return"] for o in out])),
        distance_mean_m=float(np.mean([o["distance_along_slope_m"] for o in out])),
        labelling_time_s=float(sum(o["label_time_s"] for o in out)),
        rollout_time_s=rollouts.wall_time_s,
        refit_train_action_mse=refit_train_mse,
        refit_val_action_mse=refit_val_mse,
    )


def _result(config: TrainConfig, dataset: ExpertDataset, progress: _Progress, resumed: int) -> DAggerResult:
    return DAggerResult(
        expert=config.dagger.expert,
        tolerance=AGREEMENT_TOLERANCE,
        expert_env_steps=len(dataset),
        env_steps=sum(r.labelled_states for r in progress.rounds),
        resumed_after_rounds=resumed,
        rounds=tuple(progress.rounds),
    )


def _commit_round(
    model: PPO,
    aggregate: ExpertDataset,
    progress: _Progress,
    config: TrainConfig,
    run_dir: Path,
    result: DAggerResult,
) -> ExpertDataset:
    """Write the round: its policy, then the aggregate (the commit point), then the summary."""
    last = progress.rounds[-1]
    save_model(model, round_policy_path(run_dir, last.round))
    meta = {
        **aggregate.metadata,
        "dagger": {
            "settings": _settings(config),
            "expert_transitions": result.expert_env_steps,
            "rounds": [dataclasses.asdict(r) for r in progress.rounds],
            "episodes": progress.episodes,
        },
    }
    committed = dataclasses.replace(aggregate, metadata=to_jsonable(meta))
    committed.save(run_dir / DAGGER_DATASET)
    atomic_write_json(run_dir / DAGGER_SUMMARY, result.to_dict())
    return committed


def _log_round(logger: Logger | None, r: DAggerRound, rounds: int) -> None:
    log.info(
        "DAgger round %d/%d: %d labelled states (%d in total), policy vs expert action MSE %.4g, "
        "%.0f%% of states within %g, policy success %.0f%% of %d episodes, labelling %.1f s "
        "(round %.1f s), re-fit val action MSE %.4g",
        r.round + 1, rounds, r.labelled_states, r.labelled_states_total, r.action_mse,
        100.0 * r.within_tolerance, AGREEMENT_TOLERANCE, 100.0 * r.success_rate, r.episodes,
        r.labelling_time_s, r.rollout_time_s, r.refit_val_action_mse,
    )
    if logger is None:
        return
    for name, value in dataclasses.asdict(r).items():
        if name != "round":
            logger.record(f"dagger/{name}", value)
    logger.dump(step=r.round)


def _run_round(
    k: int,
    model: PPO,
    normalizer: VecNormalize,
    dataset: ExpertDataset,
    config: TrainConfig,
    run: Path,
    progress: _Progress,
    resumed: int,
    pool: Pool | None,
    factory: ExpertFactory,
) -> None:
    """Round ``k``: roll out, label, aggregate, re-fit, and commit it to ``progress`` and disk."""
    learner = PolicyController.from_model(model.policy, normalizer, name="dagger_learner")
    rollouts = collect_round(config, k, learner, pool, factory)
    agreement = action_agreement(rollouts.learner_actions, rollouts.labels)
    # The DAgger part of the metadata is written when the round commits.
    aggregate = ExpertDataset.concatenate(
        [progress.aggregate, *rollouts.episodes], dict(dataset.metadata)
    )
    refit_config = dataclasses.replace(config.bc, epochs=config.dagger.epochs, pretrain_value=False)
    refit = behaviour_clone(
        model, normalizer, aggregate, refit_config, gamma=config.ppo.gamma,
        seed=config.bc_seed + 1 + k,
    )
    progress.rounds.append(
        _round_record(k, rollouts, agreement, len(aggregate) - len(dataset),
                      refit.final_train_action_mse, refit.final_val_action_mse,
                      config.dagger.beta(k))
    )
    progress.episodes.extend(
        {**dataclasses.asdict(s), **o} for s, o in zip(rollouts.specs, rollouts.outcomes, strict=True)
    )
    result = _result(config, dataset, progress, resumed)
    progress.aggregate = _commit_round(model, aggregate, progress, config, run, result)


def run_dagger(
    model: PPO,
    normalizer: VecNormalize,
    dataset: ExpertDataset,
    config: TrainConfig,
    run_dir: str | Path,
    logger: Logger | None = None,
    expert_factory: ExpertFactory | None = None,
) -> DAggerResult | None:
    """Run the DAgger rounds of ``config.dagger`` on ``model.policy`` (in place) and return
    their records; None when ``dagger.rounds`` is 0. See the module docstring for the files.

    :param model: the PPO model whose policy was cloned; it drives, and is re-fitted.
    :param normalizer: the frozen observation normalisation of the cloned policy.
    :param dataset: the expert dataset the policy was cloned on (the aggregate starts with it).
    :param config: the run's config (``dagger``, ``bc`` for the re-fits, seed, env, resume).
    :param run_dir: the run folder; with ``config.resume`` completed rounds found there are kept.
    :param logger: SB3 logger for the ``dagger/`` scalars.
    :param expert_factory: makes the labelling expert of each episode; default
        ``config.dagger.expert`` by name. It must pickle when ``dagger.workers`` > 1.
    """
    cfg = config.dagger
    if cfg.rounds == 0:
        return None
    run = Path(run_dir)
    factory = expert_factory or functools.partial(make_expert, cfg.expert)
    progress = (
        _load_progress(config, dataset, run) if config.resume else _Progress(dataset, [], [])
    )
    resumed = len(progress.rounds)
    if resumed:
        model.set_parameters(str(round_policy_path(run, progress.rounds[-1].round)), device=model.device)
        log.info("DAgger: resuming after round %d/%d", resumed, cfg.rounds)
    if resumed < cfg.rounds:
        log.info(
            "DAgger: %d rounds of %d episodes labelled by the %s expert (%d worker processes)",
            cfg.rounds - resumed, cfg.episodes_per_round, cfg.expert, cfg.workers,
        )
        compile_step_kernels(cached_env(config.env_id, dict(config.env_kwargs)), config.seed)
        with worker_pool(cfg.workers, cfg.episodes_per_round, initializer=_one_torch_thread) as pool:
            for k in range(resumed, cfg.rounds):
                _run_round(k, model, normalizer, dataset, config, run, progress, resumed, pool,
                           factory)
                _log_round(logger, progress.rounds[-1], cfg.rounds)
    result = _result(config, dataset, progress, resumed)
    atomic_write_json(run / DAGGER_SUMMARY, result.to_dict())
    save_policy(model, normalizer, run / DAGGER_POLICY, run / DAGGER_NORMALIZER, config)
    return result


def read_dagger_result(run_dir: str | Path) -> DAggerResult | None:
    """The DAgger records of a run folder (None if it ran no DAgger)."""
    path = Path(run_dir) / DAGGER_SUMMARY
    if not path.is_file():
        return None
    return DAggerResult.from_dict(json.loads(path.read_text()))
