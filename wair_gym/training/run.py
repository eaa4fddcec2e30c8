"""The training run (behaviour cloning, optionally DAgger, then PPO) and the loaders evaluation
code uses.

A run folder holds::

    config.yaml              the TrainConfig (load_config reads it back; its paths are absolute)
    bc_policy.zip            the policy after cloning (SB3 PPO zip), and beside it
    bc_vecnormalize.pkl      its observation normalisation statistics
    bc_summary.json          BC metrics per epoch and the cloned policy's evaluation
                             (these three only when bc.epochs > 0)
    dagger_*, dagger/        with dagger.rounds > 0: the DAgger-refined policy that PPO starts
                             from, the aggregated dataset and the round records
                             (wair_gym.training.dagger)
    final_policy.zip         the policy after PPO, and beside it
    vecnormalize.pkl         its observation normalisation statistics
    *_policy.{json,safetensors}  each of these policies (bc_, dagger_, final_) again as a safe
                             artefact that loads without unpickling (wair_gym.runs.policy_artefact):
                             what evaluation and export read; the zips and pickles are what a
                             resumed run reads
    checkpoints/             ppo_<steps>_steps.{zip,_vecnormalize.pkl,json}, the artefact
                             ppo_<steps>_steps_policy.{json,safetensors} and latest.json;
                             <steps> is the step count of the weights (see training.ppo)
    tb/                      TensorBoard events, one file per session (bc/, charts/, losses/,
                             eval/, hyperparameters); aborted-<UTC time>/ holds the events of
                             interrupted sessions past the point the run resumed from
                             (see training.tb_events)
    best_evaluations/        with ppo.keep_best: each evaluated policy that became the best, so
                             that a resumed run still chooses among them
                             (see training.candidates)
    train_summary.json       final numbers of the run

Observation normalisation. With an expert dataset its statistics are fitted once on the whole
dataset and then frozen: the cloned weights are a function of normalised inputs, so letting PPO
keep updating the statistics would shift every input under them. With a dataset and bc.epochs 0
(PPO from its random init) the dataset's frozen statistics are used all the same, so such a run
differs from a cloned one only in its initial weights. Without a dataset (experts_path None, which
needs bc.epochs 0) nothing is known beforehand: the statistics are running ones (VecNormalize
with training=True), updated on every observation PPO collects, saved with every checkpoint and
with the final policy, and frozen for evaluation. With ``init_policy`` (PPO from another run's
final policy) they are that policy's, frozen for the same reason as the cloned ones. Rewards
are not normalised.

Interruption and resumption. SIGINT and SIGTERM end PPO with a checkpoint of its last completed
update (see training.interrupt). ``resume`` continues a run from its last checkpoint, or from its
cloned policy if it was stopped before the first one; a run stopped before either (during
cloning, or a run without cloning) starts again from the beginning, with the same seed. Without
``resume`` an existing run folder is refused. A resumed run stops where an uninterrupted one would
(see :func:`~wair_gym.training.ppo.finetune`), counts every environment step once, and its
TensorBoard log holds every step of a tag once. With ``ppo.keep_best`` its final policy is chosen
among the evaluations of every session up to the checkpoint it resumed from and its own.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import json
import logging
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

from wair_gym.core.config_hash import config_hash, to_jsonable
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.runs.atomic import atomic_write_json, remove_partial_files
from wair_gym.runs.paths import check_inside
from wair_gym.runs.policy_artefact import load_artefact
from wair_gym.runs.run_folder import (
    BC_NORMALIZER,
    BC_POLICY,
    CHECKPOINT_DIR,
    CONFIG_FILE,
    DAGGER_NORMALIZER,
    DAGGER_POLICY,
    FINAL_NORMALIZER,
    FINAL_POLICY,
    artefact_path,
    latest_checkpoint,
    load_model,
    load_normalizer,
)
from wair_gym.training.bc import BCEpoch, BCResult, behaviour_clone
from wair_gym.training.candidates import CANDIDATES_DIR, load_candidate, set_aside_candidates
from wair_gym.training.config import TrainConfig, config_differences, load_config, save_config
from wair_gym.training.dagger import DAggerResult, read_dagger_result, run_dagger
from wair_gym.training.envs import (
    OBS_CLIP,
    frozen_normalizer,
    make_raw_env,
    make_vec_env,
    observation_stats,
    running_normalizer,
)
from wair_gym.training.exploration import choose_log_std, set_log_std
from wair_gym.training.interrupt import StopSignals
from wair_gym.training.monitoring import (
    EpisodeMetricsCallback,
    Evaluator,
    SeededEvalCallback,
    Snapshot,
    format_metrics,
    log_reference_lines,
    record_metrics,
    reference_metrics,
)
from wair_gym.training.ppo import build_ppo, finetune, log_hyperparameters, make_logger, save_policy
from wair_gym.training.tb_events import set_aside_events

log = logging.getLogger("wair_gym.training")

BC_SUMMARY = "bc_summary.json"
SUMMARY = "train_summary.json"
TB_DIR = "tb"
INIT_POLICY_FILES = (FINAL_POLICY, artefact_path(FINAL_POLICY).name)
"""What a run folder named by ``init_policy`` must hold: the SB3 zip, whose torch tensors are
read without unpickling anything, and the safe artefact with the observation statistics."""

# Changing these between an interrupted run and its resumption keeps the run meaningful. out_dir
# is the folder being resumed: a run folder that was moved or copied continues where it now is.
_RESUMABLE_CHANGES = (
    "resume", "out_dir", "torch_threads", "ppo.total_timesteps", "ppo.progress_every_steps",
)
_EVAL_SEED_OFFSET = 1_000_003
_EXPLORATION_SEED_OFFSET = 2_000_003
START_FILE = "start.json"
"""The policy PPO started from: its evaluation and the exploration noise chosen for it."""
REFERENCES_FILE = "references.json"
"""The reference controllers on the run's evaluation episodes."""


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
    bc_eval: dict[str, float] | None
    """The cloned policy on the run's seeded evaluation episodes (success, thrust energy,
    smallest normal force, cone saturation, return; only the return for other envs)."""
    start_eval: dict[str, float] | None
    """The policy PPO started from (the cloned or DAgger-refined one, or the random init) on
    the same episodes."""
    final_eval: dict[str, float] | None
    """The final policy on the same episodes."""
    final_policy_steps: int
    """PPO step of the final policy's weights (below num_timesteps when ppo.keep_best put an
    earlier evaluation's weights back)."""
    references: dict[str, dict[str, float]]
    """The reference controllers (ppo.reference_controllers) on the same episodes."""
    exploration: dict[str, Any] | None
    """How the exploration noise after cloning was chosen (bc.final_log_std None)."""
    dataset_episode_return_mean: float | None
    """Mean undiscounted return of the dataset's episodes (the expert as executed); None without
    a dataset."""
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

    @property
    def bc_eval_return_mean(self) -> float | None:
        return None if self.bc_eval is None else self.bc_eval["return"]

    @property
    def final_eval_return_mean(self) -> float | None:
        return None if self.final_eval is None else self.final_eval["return"]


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
    diff = config_differences(saved, config, ignore=_RESUMABLE_CHANGES)
    if diff:
        fields = ", ".join(f"{name} (run: {run!r}, given: {given!r})" for name, run, given in diff)
        raise ValueError(
            f"resume: config differs from the run's {CONFIG_FILE} in {fields}; only "
            f"{', '.join(_RESUMABLE_CHANGES)} may change"
        )
    return saved


def _episode_returns(dataset: ExpertDataset) -> np.ndarray:
    return np.array([float(dataset.rewards[s].sum()) for s in dataset.episode_slices()])


def _load_dataset(config: TrainConfig) -> ExpertDataset | None:
    if config.experts_path is None:
        return None
    experts = Path(config.experts_path)
    if not experts.is_file():
        raise ValueError(f"experts_path {str(experts)!r} does not exist")
    raw_env = make_raw_env(config.env_id, config.env_kwargs)
    try:
        return ExpertDataset.load(experts, env=raw_env)
    finally:
        raw_env.close()




def train(config: TrainConfig, *, extra_callbacks: Sequence[BaseCallback] = ()) -> TrainResult:
    """Behaviour cloning on the expert dataset (unless bc.epochs is 0), then PPO; see the module
    docstring for what is written. With ``config.resume`` an existing run continues from its last
    checkpoint (or, before the first one, from its cloned policy).

    SIGINT and SIGTERM stop the run (during PPO with a checkpoint of its last completed update)
    and raise :class:`~wair_gym.training.interrupt.Interrupted` (see
    :mod:`wair_gym.training.interrupt`).

    :param extra_callbacks: SB3 callbacks added to PPO's (tests use them to interrupt a run).
    """
    threads = th.get_num_threads()
    th.set_num_threads(config.torch_threads)
    signals = StopSignals()
    try:
        with signals.installed():
            return _train(config, extra_callbacks, signals)
    finally:
        th.set_num_threads(threads)


def _train(
    config: TrainConfig, extra_callbacks: Sequence[BaseCallback], signals: StopSignals
) -> TrainResult:
    run_dir = Path(config.out_dir)
    saved = _check_run_dir(config, run_dir)
    ckpt = latest_checkpoint(run_dir) if config.resume else None
    if ckpt is not None and ckpt.num_timesteps > config.ppo.total_timesteps:
        # PPO cannot go back: the run would end past the total it was given.
        raise ValueError(
            f"ppo.total_timesteps must be at least the {ckpt.num_timesteps} steps of the run's "
            f"last checkpoint, got {config.ppo.total_timesteps}"
        )
    dataset = _load_dataset(config)
    if dataset is None:
        # The environment is made once before anything is written: arguments it refuses leave
        # no config behind (the dataset's check has made it already).
        make_raw_env(config.env_id, config.env_kwargs).close()
    run_dir.mkdir(parents=True, exist_ok=True)
    # Temporary files of a writer that was killed (a checkpoint half written).
    remove_partial_files(run_dir)
    if saved is None or config != saved:
        save_config(config, run_dir / CONFIG_FILE)

    # The cloned policy is complete once its summary, written last, is there.
    from_bc = (ckpt is None and config.resume and (run_dir / BC_POLICY).is_file()
               and (run_dir / BC_SUMMARY).is_file())
    if saved is not None:
        # An earlier session's TensorBoard events past the point this one starts from would
        # collide with the ones it writes (see wair_gym.training.tb_events).
        resume_step = ckpt.num_timesteps if ckpt is not None else 0 if from_bc else None
        aside = set_aside_events(run_dir / TB_DIR, resume_step)
        if aside is not None:
            log.info("TensorBoard events of an earlier session past this start moved to %s", aside)
        aside = set_aside_candidates(run_dir / CANDIDATES_DIR, resume_step)
        if aside is not None:
            log.info("keep_best candidates of an earlier session past this start moved to %s",
                     aside)

    cfg = config.ppo
    venv = make_vec_env(config.env_id, config.env_kwargs, cfg.n_envs, cfg.vec_env)
    logger = make_logger(run_dir / TB_DIR)
    evaluator = Evaluator(config.env_id, config.env_kwargs, cfg.eval_episodes,
                          config.seed + _EVAL_SEED_OFFSET)
    resumed_from: int | None = None
    bc_result: BCResult | None = None
    bc_eval: dict[str, float] | None = None
    try:
        if ckpt is not None or from_bc:
            model_path = ckpt.model_path if ckpt else run_dir / BC_POLICY
            norm_path = ckpt.normalizer_path if ckpt else run_dir / BC_NORMALIZER
            # Running statistics only for PPO from scratch; cloned or loaded weights need theirs.
            running = dataset is None and config.init_policy is None
            check_inside(run_dir, model_path, "the policy to resume")
            check_inside(run_dir, norm_path, "the statistics to resume")
            normalizer = load_normalizer(norm_path, venv, training=running)
            model = load_model(model_path, env=normalizer, device=cfg.device)
            resumed_from = int(model.num_timesteps)
            # PPO reseeds where it starts (training.ppo.finetune), as the uninterrupted run
            # did at this checkpoint.
            log.info("resuming %s from %s at %d steps", run_dir, model_path.name, resumed_from)
            bc_result, bc_eval = _read_bc_summary(run_dir)
        elif config.init_policy is not None:
            weights, obs_rms = init_policy_weights(config)
            normalizer = frozen_normalizer(venv, obs_rms, cfg.gamma)
            model = build_ppo(normalizer, cfg, config.seed)
            model.policy.load_state_dict(weights)
            log.info("PPO starts from the final policy of %s", config.init_policy)
        elif dataset is not None:
            normalizer = frozen_normalizer(
                venv, observation_stats(dataset.observations, config.bc.obs_std_min), cfg.gamma
            )
            model = build_ppo(normalizer, cfg, config.seed)
        else:
            normalizer = running_normalizer(venv, cfg.gamma)
            model = build_ppo(normalizer, cfg, config.seed)
        model.set_logger(logger)
        if resumed_from is None and config.bc.epochs > 0:
            assert dataset is not None  # TrainConfig refuses bc.epochs > 0 without a dataset
            log.info("behaviour cloning: %d transitions, %d epochs", len(dataset), config.bc.epochs)
            bc_result = behaviour_clone(
                model, normalizer, dataset, config.bc, gamma=cfg.gamma, seed=config.bc_seed,
                logger=logger,
            )
            log.info(
                "BC done: val action MSE %.4g (mean-action baseline %.4g)",
                bc_result.final_val_action_mse, bc_result.mean_action_val_mse,
            )
            if config.bc.eval_episodes > 0:
                bc_eval = evaluator(model, normalizer, config.bc.eval_episodes)
                record_metrics(logger, "bc/eval_", bc_eval, step=config.bc.epochs)
                log.info("cloned policy: %s", format_metrics(bc_eval))
            save_policy(model, normalizer, run_dir / BC_POLICY, run_dir / BC_NORMALIZER, config)
            atomic_write_json(run_dir / BC_SUMMARY, {"bc": bc_result.to_dict(), "eval": bc_eval})
        # DAgger refines the policy PPO starts from; after a PPO checkpoint it has finished.
        dagger = (
            run_dagger(model, normalizer, dataset, config, run_dir, logger)
            if ckpt is None
            else read_dagger_result(run_dir)
        )
        start = _start_of_ppo(config, run_dir, model, normalizer, evaluator, bc_eval, dagger,
                              fresh=ckpt is None, logger=logger)
        references = _references(config, run_dir, evaluator, logger,
                                 since=None if ckpt is None else ckpt.num_timesteps)
        log_hyperparameters(logger, config, step=int(model.num_timesteps))
        ckpts_before = set((run_dir / CHECKPOINT_DIR).glob("ppo_*_steps.zip"))
        start_snapshot = (
            Snapshot(start.steps, start.evaluation,
                     *start_weights(run_dir, model, normalizer, ckpt is not None, dagger,
                                    config, log_std=(start.exploration or {}).get("log_std")))
            if cfg.keep_best and start.evaluation is not None and start.cloned else None
        )
        # An earlier session's best up to the checkpoint stays a candidate (it was evaluated on
        # the same episodes, and its weights are gone from the resumed model).
        earlier = (
            load_candidate(run_dir / CANDIDATES_DIR, ckpt.num_timesteps)
            if start_snapshot is not None and ckpt is not None else None
        )
        evals = SeededEvalCallback(
            evaluator, normalizer, cfg.eval_every_steps, start=start_snapshot,
            best=None if earlier is None else Snapshot(*earlier),
            candidates_dir=None if start_snapshot is None else run_dir / CANDIDATES_DIR,
            keep_best_by=cfg.keep_best_by,
        )
        if earlier is not None:
            log.info("the best evaluation before the interruption (step %d) stays a candidate",
                     earlier[0])
        num_timesteps = finetune(
            model, normalizer, config, run_dir,
            [evals, EpisodeMetricsCallback()] if cfg.eval_episodes > 0 else [EpisodeMetricsCallback()],
            extra_callbacks, signals,
        )
        final_steps, final_eval = _final_weights(model, normalizer, evals, num_timesteps)
        save_policy(model, normalizer, run_dir / FINAL_POLICY, run_dir / FINAL_NORMALIZER, config,
                    num_timesteps=final_steps)
        if final_eval is None and cfg.eval_episodes > 0:
            final_eval = evaluator(model, normalizer)
        if final_eval is not None:
            record_metrics(logger, "eval/final_", final_eval, step=num_timesteps)
            log.info("final policy (the weights of step %d): %s", final_steps,
                     format_metrics(final_eval))
        new_ckpts = sorted(set((run_dir / CHECKPOINT_DIR).glob("ppo_*_steps.zip")) - ckpts_before)
        expert_steps = 0 if dataset is None else len(dataset)
        dagger_steps = dagger.env_steps if dagger else 0
        result = TrainResult(
            run_dir=str(run_dir),
            num_timesteps=num_timesteps,
            resumed_from_timesteps=resumed_from,
            bc=bc_result,
            bc_eval=bc_eval,
            start_eval=start.evaluation,
            final_eval=final_eval,
            final_policy_steps=final_steps,
            references=references,
            exploration=start.exploration,
            dataset_episode_return_mean=(
                None if dataset is None else float(_episode_returns(dataset).mean())
            ),
            checkpoints=tuple(p.name for p in new_ckpts),
            dagger=dagger,
            expert_env_steps=expert_steps,
            dagger_env_steps=dagger_steps,
            total_env_steps=expert_steps + dagger_steps + num_timesteps,
        )
        atomic_write_json(run_dir / SUMMARY, result.to_dict())
        return result
    finally:
        logger.close()
        venv.close()
        evaluator.close()


def start_weights(
    run_dir: Path,
    model: PPO,
    normalizer: VecNormalize,
    from_checkpoint: bool,
    dagger: DAggerResult | None,
    config: TrainConfig | None = None,
    log_std: float | None = None,
) -> tuple[dict[str, Any], Any]:
    """(policy weights, observation statistics) of the cloned (or DAgger, or ``init_policy``)
    policy PPO started from, the candidate ``keep_best`` falls back to: the model's own when PPO
    starts now; in a run resumed from a PPO checkpoint, the policy PPO began with (the model then
    holds the checkpoint's weights, which must not stand in for it), with the exploration noise
    ``log_std`` chosen for it (start.json's) as the first session's fallback had."""
    if not from_checkpoint:
        return copy.deepcopy(model.policy.state_dict()), normalizer.obs_rms.copy()
    if config is not None and config.init_policy is not None:
        weights, obs_rms = init_policy_weights(config)
    else:
        policy_path, norm_path = (
            (run_dir / DAGGER_POLICY, run_dir / DAGGER_NORMALIZER) if dagger is not None
            else (run_dir / BC_POLICY, run_dir / BC_NORMALIZER)
        )
        start = load_model(check_inside(run_dir, policy_path, "the starting policy"),
                           device="cpu")
        weights = start.policy.state_dict()
        obs_rms = load_normalizer(norm_path, None).obs_rms.copy()
    if log_std is not None and "log_std" in weights:
        weights["log_std"] = th.full_like(weights["log_std"], float(log_std))
    return weights, obs_rms


def init_policy_weights(config: TrainConfig) -> tuple[dict[str, Any], RunningMeanStd]:
    """(actor and critic weights, observation statistics) of ``config.init_policy``'s final
    policy, checked against this run's environment and network; nothing is unpickled (the
    weights are the zip's torch tensors, read weights-only; the statistics the artefact's)."""
    root = Path(str(config.init_policy))
    artefact = load_artefact(root / INIT_POLICY_FILES[1], env_id=config.env_id)
    cfg = config.ppo
    if (artefact.net_arch, artefact.activation) != (tuple(cfg.net_arch), cfg.activation):
        raise ValueError(
            f"init_policy {str(root)!r} has the network {list(artefact.net_arch)} "
            f"{artefact.activation}, this run's is {list(cfg.net_arch)} {cfg.activation} "
            "(--ppo-net-arch, --ppo-activation)"
        )
    if artefact.obs_clip != OBS_CLIP:
        raise ValueError(f"init_policy {str(root)!r} clips observations at {artefact.obs_clip}, "
                         f"this run at {OBS_CLIP}")
    with zipfile.ZipFile(root / INIT_POLICY_FILES[0]) as zf:
        weights = th.load(io.BytesIO(zf.read("policy.pth")), map_location="cpu", weights_only=True)
    obs_rms = RunningMeanStd(shape=artefact.obs_mean.shape)
    obs_rms.mean, obs_rms.var = artefact.obs_mean.copy(), artefact.obs_var.copy()
    return weights, obs_rms


def _final_weights(
    model: PPO, normalizer: VecNormalize, evals: SeededEvalCallback, num_timesteps: int
) -> tuple[int, dict[str, float] | None]:
    """(step of the weights kept, their evaluation). With ``keep_best`` (a start snapshot) the
    best evaluated weights no worse than the starting policy (the start itself when PPO never
    matched it) are put back; otherwise the last weights are kept."""
    last = evals.history[-1] if evals.history else None
    best = evals.best
    if best is None:  # no selection
        return num_timesteps, last[1] if last is not None and last[0] == num_timesteps else None
    if last is not None and best.step == last[0]:
        return best.step, best.metrics
    model.policy.load_state_dict(best.policy_state)
    normalizer.obs_rms = best.obs_rms.copy()
    if best is evals.start:
        log.warning("no PPO evaluation was as good as the cloned policy PPO started from "
                    "(monitoring.no_worse): the final policy is that one")
    else:
        log.info("final policy: the weights of step %d, the best evaluation no worse than the "
                 "starting policy", best.step)
    return best.step, best.metrics


@dataclass(frozen=True)
class _Start:
    """The policy PPO starts from: its evaluation, its step and the exploration noise chosen."""

    evaluation: dict[str, float] | None
    steps: int
    exploration: dict[str, Any] | None
    cloned: bool
    """Whether it was cloned, DAgger-refined or loaded (``init_policy``) rather than PPO's
    random init."""


def _policy_digest(model: PPO, normalizer: VecNormalize) -> str:
    """A hash of the weights and observation statistics the model acts with."""
    weights = {k: v.detach().cpu().numpy() for k, v in model.policy.state_dict().items()}
    rms = normalizer.obs_rms
    return config_hash({"weights": weights, "obs_mean": rms.mean, "obs_var": rms.var})


def _start_settings(config: TrainConfig, model: PPO, normalizer: VecNormalize,
                    evaluator: Evaluator, dagger: DAggerResult | None) -> dict[str, Any]:
    """What the start's evaluation and exploration choice depend on (start.json is reused only
    for these settings)."""
    return {
        "policy": _policy_digest(model, normalizer), "steps": int(model.num_timesteps),
        "env_id": config.env_id, "env_kwargs": config.env_kwargs,
        "eval_episodes": config.ppo.eval_episodes, "eval_seed": evaluator.seed,
        "bc_eval_episodes": config.bc.eval_episodes, "dagger": dagger is not None,
        "final_log_std": config.bc.final_log_std, "init_policy": config.init_policy,
        "exploration_episodes": config.bc.exploration_episodes,
        "exploration_margin": config.bc.exploration_margin,
        "exploration_seed": config.seed + _EXPLORATION_SEED_OFFSET,
        "ppo_steps": config.ppo.total_timesteps > 0,
    }


def _start_of_ppo(
    config: TrainConfig,
    run_dir: Path,
    model: PPO,
    normalizer: VecNormalize,
    evaluator: Evaluator,
    bc_eval: dict[str, float] | None,
    dagger: DAggerResult | None,
    *,
    fresh: bool,
    logger: Logger,
) -> _Start:
    """Evaluate the policy PPO starts from and, for a cloned one, choose its exploration noise
    (:mod:`wair_gym.training.exploration`). Both are stored in ``start.json`` with the settings
    they depend on (the policy's weights among them), and reused, the chosen noise set again,
    whenever a resumed run meets the same settings: a run resumed from its cloned policy does
    not repeat them, nor does one resumed from a checkpoint (whose weights are PPO's)."""
    path = run_dir / START_FILE
    if not fresh:
        if path.is_file():
            data = json.loads(path.read_text())
            return _Start(data["evaluation"], int(data["steps"]), data["exploration"],
                          bool(data["cloned"]))
        return _Start(None, 0, None, False)
    settings = _start_settings(config, model, normalizer, evaluator, dagger)
    stored = _stored(path, settings)
    if stored is not None:
        start = _Start(stored["evaluation"], int(stored["steps"]), stored["exploration"],
                       bool(stored["cloned"]))
        if start.exploration is not None:
            set_log_std(model, float(start.exploration["log_std"]))
        log.info("the starting policy's evaluation and exploration noise are those of an "
                 "earlier session (%s)", path.name)
        return start
    cloned = config.bc.epochs > 0 or dagger is not None or config.init_policy is not None
    # keep_best compares PPO's evaluations with this one: it must be of the same episodes.
    same_episodes = bc_eval is not None and config.bc.eval_episodes == config.ppo.eval_episodes
    evaluation = (
        (bc_eval if dagger is None and same_episodes else evaluator(model, normalizer))
        if config.ppo.eval_episodes > 0 else None
    )
    exploration: dict[str, Any] | None = None
    # The noise is PPO's: without PPO steps there is nothing to choose it for.
    if (cloned and config.bc.final_log_std is None and evaluator.native and evaluation is not None
            and config.ppo.total_timesteps > 0):
        choice = choose_log_std(
            model, normalizer, config.env_id, config.env_kwargs,
            deterministic_success=evaluation["success_rate"],
            episodes=config.bc.exploration_episodes, seed=config.seed + _EXPLORATION_SEED_OFFSET,
            margin=config.bc.exploration_margin,
        )
        exploration = dataclasses.asdict(choice)
        logger.record("exploration/log_std", choice.log_std)
        logger.record("exploration/stochastic_success", choice.stochastic_success[choice.log_std])
        logger.dump(step=int(model.num_timesteps))
        log.info("exploration noise: log_std %.1f (stochastic success %.0f%%, deterministic %.0f%%)",
                 choice.log_std, 100 * choice.stochastic_success[choice.log_std],
                 100 * evaluation["success_rate"])
    start = _Start(evaluation, int(model.num_timesteps), exploration, cloned)
    atomic_write_json(path, {**dataclasses.asdict(start), "settings": settings})
    return start


def _stored(path: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The JSON object at ``path`` if it records ``settings`` (its ``settings`` key), else None
    (missing, unreadable or of other settings: redo it)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("settings") != to_jsonable(settings):
        return None
    return data


def _references(
    config: TrainConfig, run_dir: Path, evaluator: Evaluator, logger: Logger,
    since: int | None = None,
) -> dict[str, dict[str, float]]:
    """The reference controllers on the evaluation's episodes, drawn as lines across the run's
    TensorBoard plots. Each controller's metrics are stored in ``references.json`` with the
    settings they depend on as soon as they are measured, and reused for the same settings, so
    a resumed run measures none again. ``since``: the step a resumed session starts from (its
    lines up to there are in the log already)."""
    names = config.ppo.reference_controllers
    if not (evaluator.native and names and config.ppo.eval_episodes > 0):
        return {}
    path = run_dir / REFERENCES_FILE
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError):
        stored = {}
    stored = stored if isinstance(stored, dict) else {}
    refs: dict[str, dict[str, float]] = {}
    for name in names:
        settings = to_jsonable({"env_id": config.env_id, "env_kwargs": config.env_kwargs,
                                "episodes": evaluator.episodes, "seed": evaluator.seed})
        done = stored.get(name)
        if isinstance(done, dict) and done.get("settings") == settings:
            refs[name] = done["metrics"]
            continue
        log.info("reference controller %s on the %d evaluation episodes", name,
                 evaluator.episodes)
        try:
            refs.update(reference_metrics(config.env_id, config.env_kwargs, evaluator.episodes,
                                          evaluator.seed, [name]))
        except ValueError as exc:  # a controller that cannot drive this env
            log.warning("no reference lines: %s", exc)
            return {}
        stored[name] = {"settings": settings, "metrics": refs[name]}
        atomic_write_json(path, stored)
    for name, m in refs.items():
        log.info("reference %s: %s", name, format_metrics(m))
    steps = [s for s in (0, config.ppo.total_timesteps) if since is None or s > since]
    log_reference_lines(logger, refs, steps)
    return refs


def _read_bc_summary(run_dir: Path) -> tuple[BCResult | None, dict[str, float] | None]:
    path = run_dir / BC_SUMMARY
    if not path.is_file():
        return None, None
    data = json.loads(path.read_text())
    bc = data.get("bc")
    result = None
    if bc is not None:
        history = tuple(BCEpoch(**h) for h in bc.pop("history", []))
        result = BCResult(**bc, history=history)
    return result, data.get("eval")












