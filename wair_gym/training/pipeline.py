"""The training run (behaviour cloning, optionally DAgger, then PPO) and the loaders evaluation
code uses.

A run folder holds::

    config.yaml              the TrainConfig (load_config reads it back)
    bc_policy.zip            the policy after cloning (SB3 PPO zip), and beside it
    bc_vecnormalize.pkl      its observation normalisation statistics
    bc_summary.json          BC metrics per epoch and the cloned policy's evaluation
    dagger_*, dagger/        with dagger.rounds > 0: the DAgger-refined policy that PPO starts
                             from, the aggregated dataset and the round records
                             (wair_gym.training.dagger)
    final_policy.zip         the policy after PPO, and beside it
    vecnormalize.pkl         its observation normalisation statistics
    checkpoints/             ppo_<steps>_steps.{zip,_vecnormalize.pkl,json} and latest.json
    tb/                      TensorBoard events (bc/, charts/, losses/, eval/, hyperparameters)
    train_summary.json       final numbers of the run

The observation statistics are fitted once on the whole expert dataset and then frozen: the cloned
weights are a function of normalised inputs, so letting PPO keep updating the statistics would
shift every input under them. Rewards are not normalised.
"""

from __future__ import annotations

import json
import logging
import pickle
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from wair_gym._validation import check_choice
from wair_gym.atomic import atomic_write_json
from wair_gym.config_hash import to_jsonable
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.training.bc import BCEpoch, BCResult, behaviour_clone
from wair_gym.training.config import TrainConfig, config_differences, load_config, save_config
from wair_gym.training.dagger import (
    DAGGER_NORMALIZER,
    DAGGER_POLICY,
    DAggerResult,
    read_dagger_result,
    run_dagger,
)
from wair_gym.training.envs import (
    frozen_normalizer,
    make_raw_env,
    make_vec_env,
    observation_stats,
    to_env_action,
)
from wair_gym.training.ppo import (
    CHECKPOINT_DIR,
    build_ppo,
    finetune,
    latest_checkpoint,
    log_hyperparameters,
    make_logger,
    save_model,
    save_normalizer,
)

log = logging.getLogger("wair_gym.training")

CONFIG_FILE = "config.yaml"
BC_POLICY = "bc_policy.zip"
BC_NORMALIZER = "bc_vecnormalize.pkl"
BC_SUMMARY = "bc_summary.json"
FINAL_POLICY = "final_policy.zip"
FINAL_NORMALIZER = "vecnormalize.pkl"
SUMMARY = "train_summary.json"
TB_DIR = "tb"

# Changing these between an interrupted run and its resumption keeps the run meaningful.
_RESUMABLE_CHANGES = ("resume", "torch_threads", "ppo.total_timesteps", "ppo.progress_every_steps")
_EVAL_SEED_OFFSET = 1_000_003


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train` produced (also written as ``train_summary.json``)."""

    run_dir: str
    num_timesteps: int
    """PPO environment steps done in total (over all sessions of a resumed run)."""
    resumed_from_timesteps: int | None
    """Step count of the checkpoint this session started from; None for a fresh run."""
    bc: BCResult | None
    """Cloning metrics (None when bc.epochs is 0); loaded from bc_summary.json on resume."""
    bc_eval_return_mean: float | None
    bc_eval_return_std: float | None
    final_eval_return_mean: float | None
    final_eval_return_std: float | None
    dataset_episode_return_mean: float
    """Mean undiscounted return of the dataset's episodes (the expert as executed)."""
    checkpoints: tuple[str, ...] = field(default_factory=tuple)
    """Checkpoint files written in this session."""
    dagger: DAggerResult | None = None
    """DAgger's round records (None when dagger.rounds is 0)."""
    expert_env_steps: int = 0
    """Environment steps of the expert roll-outs (the expert dataset's transitions)."""
    dagger_env_steps: int = 0
    """Environment steps of the DAgger roll-outs (every one labelled by the expert)."""
    total_env_steps: int = 0
    """Expert, DAgger and PPO environment steps together."""

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable(self)


def _check_run_dir(config: TrainConfig, run_dir: Path) -> TrainConfig | None:
    """Refuse to overwrite a run or resume a different one; return the saved config if any."""
    saved_path = run_dir / CONFIG_FILE
    if not saved_path.is_file():
        if (run_dir / CHECKPOINT_DIR).is_dir() or (run_dir / FINAL_POLICY).is_file():
            raise ValueError(f"out_dir {str(run_dir)!r} holds results but no {CONFIG_FILE}")
        return None
    if not config.resume:
        raise ValueError(
            f"out_dir {str(run_dir)!r} already holds a run; set resume (--resume) to continue "
            "it or choose another out_dir"
        )
    saved = load_config(saved_path)
    diff = config_differences(config, saved, ignore=_RESUMABLE_CHANGES)
    if diff:
        raise ValueError(
            f"resume: config differs from the run's {CONFIG_FILE} in {', '.join(diff)}; only "
            f"{', '.join(_RESUMABLE_CHANGES)} may change"
        )
    return saved


def _episode_returns(dataset: ExpertDataset) -> np.ndarray:
    return np.array([float(dataset.rewards[s].sum()) for s in dataset.episode_slices()])


def _load_normalizer(path: Path, venv: VecEnv | None) -> VecNormalize:
    if not path.is_file():
        raise FileNotFoundError(f"normalisation statistics {str(path)!r} do not exist")
    with path.open("rb") as f:
        normalizer = pickle.load(f)
    if not isinstance(normalizer, VecNormalize):
        raise ValueError(f"{str(path)!r} does not hold a VecNormalize")
    # Evaluation and fine-tuning both use the frozen statistics and raw rewards.
    normalizer.training = False
    normalizer.norm_reward = False
    if venv is not None:
        normalizer.set_venv(venv)
    return normalizer


def _evaluate(model: PPO, eval_venv: VecNormalize, episodes: int) -> tuple[float | None, float | None]:
    if episodes <= 0:
        return None, None
    mean, std = evaluate_policy(model, eval_venv, n_eval_episodes=episodes, deterministic=True)
    return float(mean), float(std)


def train(config: TrainConfig, *, extra_callbacks: Sequence[BaseCallback] = ()) -> TrainResult:
    """Behaviour cloning on the expert dataset, then PPO fine-tuning; see the module docstring
    for what is written. With ``config.resume`` an existing run continues from its last
    checkpoint (or, before the first one, from its cloned policy).

    :param extra_callbacks: SB3 callbacks added to PPO's (tests use them to interrupt a run).
    """
    threads = th.get_num_threads()
    th.set_num_threads(config.torch_threads)
    try:
        return _train(config, extra_callbacks)
    finally:
        th.set_num_threads(threads)


def _train(config: TrainConfig, extra_callbacks: Sequence[BaseCallback]) -> TrainResult:
    run_dir = Path(config.out_dir)
    saved = _check_run_dir(config, run_dir)
    experts = Path(config.experts_path)
    if not experts.is_file():
        raise ValueError(f"experts_path {str(experts)!r} does not exist")
    raw_env = make_raw_env(config.env_id, config.env_kwargs)
    try:
        dataset = ExpertDataset.load(experts, env=raw_env)
    finally:
        raw_env.close()
    run_dir.mkdir(parents=True, exist_ok=True)
    if saved is None or config != saved:
        save_config(config, run_dir / CONFIG_FILE)

    cfg = config.ppo
    venv = make_vec_env(config.env_id, config.env_kwargs, cfg.n_envs, cfg.vec_env)
    logger = make_logger(run_dir / TB_DIR)
    ckpt = latest_checkpoint(run_dir) if config.resume else None
    resumed_from: int | None = None
    bc_result: BCResult | None = None
    bc_eval: tuple[float | None, float | None] = (None, None)
    eval_venv: VecNormalize | None = None
    try:
        if ckpt is not None or (config.resume and (run_dir / BC_POLICY).is_file()):
            model_path = ckpt.model_path if ckpt else run_dir / BC_POLICY
            norm_path = ckpt.normalizer_path if ckpt else run_dir / BC_NORMALIZER
            normalizer = _load_normalizer(norm_path, venv)
            model = PPO.load(model_path, env=normalizer, device=cfg.device)
            resumed_from = int(model.num_timesteps)
            # A fresh random stream for the continuation (re-using the seed would replay the
            # first session's exploration noise and resets).
            model.set_random_seed(config.seed + resumed_from)
            log.info("resuming %s from %s at %d steps", run_dir, model_path.name, resumed_from)
            bc_result, bc_eval = _read_bc_summary(run_dir)
        else:
            normalizer = frozen_normalizer(
                venv, observation_stats(dataset.observations, config.bc.obs_std_min), cfg.gamma
            )
            model = build_ppo(normalizer, cfg, config.seed)
        eval_venv = frozen_normalizer(
            make_vec_env(config.env_id, config.env_kwargs, max(cfg.eval_episodes, 1), cfg.vec_env),
            normalizer.obs_rms, cfg.gamma,
        )
        eval_venv.seed(config.seed + _EVAL_SEED_OFFSET)
        model.set_logger(logger)
        if resumed_from is None:
            if config.bc.epochs > 0:
                log.info("behaviour cloning: %d transitions, %d epochs", len(dataset), config.bc.epochs)
                bc_result = behaviour_clone(
                    model, normalizer, dataset, config.bc, gamma=cfg.gamma, seed=config.bc_seed,
                    logger=logger,
                )
                log.info(
                    "BC done: val action MSE %.4g (mean-action baseline %.4g)",
                    bc_result.final_val_action_mse, bc_result.mean_action_val_mse,
                )
            bc_eval = _evaluate(model, eval_venv, config.bc.eval_episodes)
            if bc_eval[0] is not None:
                logger.record("bc/eval_return_mean", bc_eval[0])
                logger.record("bc/eval_return_std", bc_eval[1])
                logger.dump(step=config.bc.epochs)
            save_model(model, run_dir / BC_POLICY)
            save_normalizer(normalizer, run_dir / BC_NORMALIZER)
            atomic_write_json(
                run_dir / BC_SUMMARY,
                {
                    "bc": bc_result.to_dict() if bc_result else None,
                    "eval_return_mean": bc_eval[0],
                    "eval_return_std": bc_eval[1],
                },
            )
        # DAgger refines the policy PPO starts from; after a PPO checkpoint it has finished.
        dagger = (
            run_dagger(model, normalizer, dataset, config, run_dir, logger)
            if ckpt is None
            else read_dagger_result(run_dir)
        )
        log_hyperparameters(logger, config, step=int(model.num_timesteps))
        ckpts_before = set((run_dir / CHECKPOINT_DIR).glob("ppo_*_steps.zip"))
        num_timesteps = finetune(model, normalizer, config, run_dir, eval_venv, extra_callbacks)
        save_model(model, run_dir / FINAL_POLICY)
        save_normalizer(normalizer, run_dir / FINAL_NORMALIZER)
        final_eval = _evaluate(model, eval_venv, cfg.eval_episodes)
        if final_eval[0] is not None:
            logger.record("eval/final_return_mean", final_eval[0])
            logger.record("eval/final_return_std", final_eval[1])
            logger.dump(step=num_timesteps)
        new_ckpts = sorted(set((run_dir / CHECKPOINT_DIR).glob("ppo_*_steps.zip")) - ckpts_before)
        result = TrainResult(
            run_dir=str(run_dir),
            num_timesteps=num_timesteps,
            resumed_from_timesteps=resumed_from,
            bc=bc_result,
            bc_eval_return_mean=bc_eval[0],
            bc_eval_return_std=bc_eval[1],
            final_eval_return_mean=final_eval[0],
            final_eval_return_std=final_eval[1],
            dataset_episode_return_mean=float(_episode_returns(dataset).mean()),
            checkpoints=tuple(p.name for p in new_ckpts),
            dagger=dagger,
            expert_env_steps=len(dataset),
            dagger_env_steps=dagger.env_steps if dagger else 0,
            total_env_steps=len(dataset) + (dagger.env_steps if dagger else 0) + num_timesteps,
        )
        atomic_write_json(run_dir / SUMMARY, result.to_dict())
        return result
    finally:
        logger.close()
        venv.close()
        if eval_venv is not None:
            eval_venv.close()


def _read_bc_summary(run_dir: Path) -> tuple[BCResult | None, tuple[float | None, float | None]]:
    path = run_dir / BC_SUMMARY
    if not path.is_file():
        return None, (None, None)
    data = json.loads(path.read_text())
    bc = data.get("bc")
    result = None
    if bc is not None:
        history = tuple(BCEpoch(**h) for h in bc.pop("history", []))
        result = BCResult(**bc, history=history)
    return result, (data.get("eval_return_mean"), data.get("eval_return_std"))


POLICY_KINDS: tuple[str, ...] = ("final", "bc", "dagger", "latest")


def load_policy(
    run_dir: str | Path, which: str = "final", venv: VecEnv | None = None
) -> tuple[PPO, VecNormalize]:
    """Load a run's policy and its observation normalisation for evaluation.

    :param run_dir: a run folder written by :func:`train`.
    :param which: 'final' (after PPO), 'bc' (after cloning), 'dagger' (after DAgger) or
        'latest' (last checkpoint).
    :param venv: optional vector env to attach to the returned VecNormalize (not needed by
        :func:`policy_action`).
    :return: ``(model, vecnormalize)`` with ``training=False, norm_reward=False``.
    """
    check_choice("which", which, POLICY_KINDS)
    run = Path(run_dir)
    if not run.is_dir():
        raise ValueError(f"run_dir {str(run)!r} is not a folder")
    if which == "latest":
        ckpt = latest_checkpoint(run)
        if ckpt is None:
            raise FileNotFoundError(f"run {str(run)!r} has no checkpoint")
        model_path, norm_path = ckpt.model_path, ckpt.normalizer_path
    elif which == "bc":
        model_path, norm_path = run / BC_POLICY, run / BC_NORMALIZER
    elif which == "dagger":
        model_path, norm_path = run / DAGGER_POLICY, run / DAGGER_NORMALIZER
    else:
        model_path, norm_path = run / FINAL_POLICY, run / FINAL_NORMALIZER
    if not model_path.is_file():
        raise FileNotFoundError(f"policy {str(model_path)!r} does not exist")
    normalizer = _load_normalizer(norm_path, venv)
    model = PPO.load(model_path, device="cpu")
    return model, normalizer


def policy_action(
    model: PPO | BasePolicy,
    normalizer: VecNormalize,
    obs: np.ndarray,
    action_space: gym.spaces.Box | None = None,
) -> np.ndarray:
    """The policy's deterministic action for one observation (or a batch, first axis).

    Observations are the raw ones the environment returns; they are normalised here with the
    run's frozen statistics. The action is in the normalised space [-1, 1] (what WairHusky envs
    take) unless ``action_space`` is given, in which case it is mapped affinely into that Box
    (e.g. Pendulum's [-2, 2] N m).
    """
    o = np.asarray(obs, dtype=np.float32)
    shape = model.observation_space.shape
    single = o.shape == shape
    if not single and o.shape[1:] != shape:
        raise ValueError(f"obs must have shape {shape} or (N, *{shape}), got {o.shape}")
    batch = o[None] if single else o
    normed = normalizer.normalize_obs(batch)
    action, _ = model.predict(normed, deterministic=True)
    if action_space is not None:
        action = to_env_action(action, action_space)
    return action[0] if single else action
