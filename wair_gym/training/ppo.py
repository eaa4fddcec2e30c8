"""PPO fine-tuning of the cloned policy: model construction, logging, checkpoints and resume.

Everything here extends stable-baselines3 through its own extension points (callbacks, logger
output formats, ``learn(reset_num_timesteps=False)``) instead of a forked training loop.

TensorBoard scalars use CleanRL's namespaces: SB3's ``rollout/`` and ``time/`` keys are written as
``charts/``, its ``train/`` keys as ``losses/`` (``train/learning_rate`` as
``charts/learning_rate``), evaluations as ``eval/`` and behaviour cloning as ``bc/``. The run's
hyperparameters are logged as a text table when a session starts. Every PPO update's values are
written once, at the step count of the rollout they were computed from
(:class:`UpdateLogCallback`).

A checkpoint is five files written atomically (temporary file in the same folder, then
``os.replace``): the SB3 model zip, the pickled VecNormalize statistics, the safe policy artefact
(``_policy.safetensors`` and ``_policy.json``, see :func:`artefact_path`) and a JSON manifest
that also holds the run's config (``checkpoints/config.yaml`` holds it as YAML);
``checkpoints/latest.json`` is replaced last, so it always names a complete checkpoint. A
checkpoint's step count (in its manifest, its file names and the saved model) is that of its
weights: the steps of the rollouts they were updated on, never steps collected after them (see
:class:`CheckpointCallback`).

A checkpoint is also a restart point. PPO reseeds every random generator with ``seed + steps``
where it starts (:func:`restart`), and at every checkpoint it saves between rollouts it does the
same and starts new episodes (the rollout before was bootstrapped from where its episodes were,
as at any truncation): exactly what a run resumed from that checkpoint does. So a run killed at
any point and resumed from its last checkpoint trains the same weights, step for step, as the run
that was never interrupted. (A checkpoint written on a stop signal, mid-rollout, is no such point:
a run resumed from it continues with new episodes of its own.)
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import LinearSchedule, safe_mean
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from wair_gym.core.config_hash import config_hash
from wair_gym.runs.atomic import atomic_write, atomic_write_json
from wair_gym.runs.policy_artefact import ACTIVATION_MODULES, from_sb3, save_artefact
from wair_gym.runs.run_folder import (
    CHECKPOINT_DIR,
    LATEST,
    Checkpoint,
    artefact_path,
    checkpoint_files,
    silent_logger,
)
from wair_gym.training.config import SECTIONS, PPOConfig, TrainConfig, save_config
from wair_gym.training.envs import env_action_space
from wair_gym.training.interrupt import Interrupted, StopOnRequest, StopSignals

log = logging.getLogger("wair_gym.training")

_KEY_RENAMES: tuple[tuple[str, str], ...] = (
    ("train/learning_rate", "charts/learning_rate"),
    ("train/", "losses/"),
    ("rollout/", "charts/"),
    ("time/", "charts/"),
)



def tensorboard_key(key: str) -> str:
    """The CleanRL-style name under which an SB3 logger key is written to TensorBoard."""
    for old, new in _KEY_RENAMES:
        if key == old or (old.endswith("/") and key.startswith(old)):
            return new + key[len(old) :]
    return key


class NamespacedTensorBoardFormat(TensorBoardOutputFormat):
    """SB3's TensorBoard writer with keys renamed by :func:`tensorboard_key`."""

    def write(
        self,
        key_values: dict[str, Any],
        key_excluded: dict[str, tuple[str, ...]],
        step: int = 0,
    ) -> None:
        renamed = {tensorboard_key(k): v for k, v in key_values.items()}
        excluded = {tensorboard_key(k): v for k, v in key_excluded.items()}
        if len(renamed) != len(key_values):
            raise ValueError(f"two logger keys map to one TensorBoard tag: {sorted(key_values)}")
        super().write(renamed, excluded, step)


def make_logger(tb_dir: str | Path) -> Logger:
    """An SB3 logger that writes only TensorBoard events to ``tb_dir`` (progress goes through the
    ``logging`` module, see :class:`ProgressCallback`)."""
    Path(tb_dir).mkdir(parents=True, exist_ok=True)
    return Logger(folder=str(tb_dir), output_formats=[NamespacedTensorBoardFormat(str(tb_dir))])


def hyperparameter_table(config: TrainConfig) -> str:
    """Markdown table of every config field (dotted names), as CleanRL logs it."""
    rows: list[tuple[str, Any]] = []

    def walk(d: Mapping[str, Any], prefix: str) -> None:
        for k, v in d.items():
            if isinstance(v, Mapping) and k in SECTIONS:
                walk(v, f"{k}.")
            else:
                rows.append((prefix + k, v))

    walk(config.to_dict(), "")
    return "|param|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in rows)


def log_hyperparameters(logger: Logger, config: TrainConfig, step: int = 0) -> None:
    """Write the hyperparameter table as TensorBoard text."""
    logger.record("hyperparameters", hyperparameter_table(config))
    logger.dump(step=step)


def learning_rate_schedule(config: PPOConfig) -> float | Schedule:
    """PPO's learning rate: ``config.learning_rate``, or SB3's linear schedule from it to
    ``config.learning_rate_final`` over the remaining progress (1 at step 0, 0 at the total)."""
    if config.learning_rate_final is None:
        return config.learning_rate
    return LinearSchedule(config.learning_rate, config.learning_rate_final, end_fraction=1.0)


def build_ppo(venv: VecEnv, config: PPOConfig, seed: int) -> PPO:
    """``PPO("MlpPolicy", venv)`` with separate actor and critic MLPs of ``config.net_arch``, and
    :func:`~wair_gym.runs.run_folder.silent_logger` until a run gives it its own (so that
    ``learn()`` leaves no ``SB3-*`` folder in the system temp directory)."""
    arch = list(config.net_arch)
    model = PPO(
        policy="MlpPolicy",
        env=venv,
        learning_rate=learning_rate_schedule(config),
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        policy_kwargs={
            "net_arch": {"pi": arch, "vf": arch},
            "activation_fn": ACTIVATION_MODULES[config.activation],
        },
        seed=seed,
        device=config.device,
        verbose=0,
    )
    model.set_logger(silent_logger())
    return model


def save_model(model: PPO, path: str | Path) -> Path:
    """Write the SB3 model zip atomically."""
    return atomic_write(path, lambda tmp: model.save(tmp))


def save_normalizer(normalizer: VecNormalize, path: str | Path) -> Path:
    """Write the VecNormalize statistics (pickle, without the wrapped envs) atomically."""
    return atomic_write(path, lambda tmp: normalizer.save(str(tmp)))




def save_policy(
    model: PPO,
    normalizer: VecNormalize,
    model_path: str | Path,
    normalizer_path: str | Path,
    config: TrainConfig,
    num_timesteps: int | None = None,
) -> Path:
    """Write the SB3 model zip and the pickled normalisation (what resuming loads), and beside
    them the safe artefact (what evaluation and export load; :mod:`wair_gym.runs.policy_artefact`).
    Returns the artefact's JSON path.

    :param num_timesteps: PPO steps of the weights, when not the model's own (the final policy
        can be an earlier evaluation's weights).
    """
    save_model(model, model_path)
    save_normalizer(normalizer, normalizer_path)
    artefact = from_sb3(
        model.policy, normalizer, env_id=config.env_id, env_kwargs=config.env_kwargs,
        config_hash=config_hash(config),
        num_timesteps=int(model.num_timesteps if num_timesteps is None else num_timesteps),
        env_action_space=env_action_space(config.env_id, config.env_kwargs),
    )
    return save_artefact(artefact, artefact_path(model_path))




@dataclass(frozen=True)
class TrainingState:
    """What a checkpoint restores besides the weights: the step count of the weights and the
    statistics gathered up to it (while a rollout is collected these run ahead of the weights)."""

    num_timesteps: int
    obs_rms: RunningMeanStd
    ep_info_buffer: deque[dict[str, Any]] | None

    @classmethod
    def of(cls, model: PPO, normalizer: VecNormalize) -> TrainingState:
        buffer = model.ep_info_buffer
        return cls(
            int(model.num_timesteps),
            normalizer.obs_rms.copy(),
            None if buffer is None else deque(buffer, maxlen=buffer.maxlen),
        )


@contextmanager
def _as_of(model: PPO, normalizer: VecNormalize, state: TrainingState | None) -> Iterator[None]:
    """Inside the block, ``model`` and ``normalizer`` show ``state`` (then they are restored)."""
    if state is None:
        yield
        return
    now = TrainingState(model.num_timesteps, normalizer.obs_rms, model.ep_info_buffer)
    model.num_timesteps = state.num_timesteps
    normalizer.obs_rms = state.obs_rms
    model.ep_info_buffer = state.ep_info_buffer
    try:
        yield
    finally:
        model.num_timesteps = now.num_timesteps
        normalizer.obs_rms = now.obs_rms
        model.ep_info_buffer = now.ep_info_buffer






def save_checkpoint(
    model: PPO,
    normalizer: VecNormalize,
    run_dir: str | Path,
    config: TrainConfig,
    state: TrainingState | None = None,
) -> Checkpoint:
    """Write model, normalisation stats and manifest, then point ``latest.json`` at them.

    :param state: the step count and statistics that belong to the model's current weights, when
        they are not the model's own (:class:`CheckpointCallback` passes the rollout start's).
    """
    ckpt_dir = Path(run_dir) / CHECKPOINT_DIR
    with _as_of(model, normalizer, state):
        steps = int(model.num_timesteps)
        model_path, norm_path, manifest_file = checkpoint_files(run_dir, steps)
        save_policy(model, normalizer, model_path, norm_path, config)
    manifest = {
        "num_timesteps": steps,
        "model": model_path.name,
        "vecnormalize": norm_path.name,
        "saved_unix_s": time.time(),
        "config": config.to_dict(),
    }
    manifest_path = atomic_write_json(manifest_file, manifest)
    # The YAML form too, so the checkpoint folder alone says how its weights were trained.
    save_config(config, ckpt_dir / "config.yaml")
    atomic_write_json(ckpt_dir / LATEST, manifest)
    return Checkpoint(steps, model_path, norm_path, manifest_path)




class CheckpointCallback(BaseCallback):
    """Atomic checkpoints of the weights after a PPO update, named by the steps they were
    trained on.

    SB3 adds to ``num_timesteps`` as a rollout is collected, but the weights only change in the
    update that follows it: during a rollout that started at N steps they are still the weights of
    N steps. So a checkpoint is written at a rollout start (the first one at least
    ``every_steps`` after the last checkpoint), at the end of training (after the last update), and
    when training stops or is interrupted during a rollout; then with the step count and the
    statistics of that rollout's start. An interruption during an update (weights half changed)
    writes none: the run resumes from the previous checkpoint.
    """

    def __init__(
        self, normalizer: VecNormalize, run_dir: str | Path, config: TrainConfig, every_steps: int
    ) -> None:
        super().__init__()
        self.normalizer = normalizer
        self.run_dir = Path(run_dir)
        self.config = config
        self.every_steps = every_steps
        self.last_saved = -1
        self.saved: list[Checkpoint] = []
        self._weights: TrainingState | None = None
        """The state the current weights belong to; None while an update changes them."""

    def _on_training_start(self) -> None:
        # A resumed run must not re-save the checkpoint it was loaded from.
        self.last_saved = self.model.num_timesteps
        self._weights = TrainingState.of(self.model, self.normalizer)  # type: ignore[arg-type]

    def _save(self, state: TrainingState) -> None:
        ckpt = save_checkpoint(self.model, self.normalizer, self.run_dir, self.config, state)  # type: ignore[arg-type]
        self.last_saved = ckpt.num_timesteps
        self.saved.append(ckpt)
        log.info("checkpoint at %d steps: %s", ckpt.num_timesteps, ckpt.model_path.name)

    def _on_rollout_start(self) -> None:
        self._weights = TrainingState.of(self.model, self.normalizer)  # type: ignore[arg-type]
        if self.model.num_timesteps - self.last_saved >= self.every_steps:
            self._save(self._weights)
            restart(self.model, self.config.seed)  # type: ignore[arg-type]

    def _on_rollout_end(self) -> None:
        self._weights = None  # the update on this rollout follows

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self._weights is None:
            # learn() ran to its end: the last update is complete and matches num_timesteps.
            self._weights = TrainingState.of(self.model, self.normalizer)  # type: ignore[arg-type]
        self.save_now()

    def save_now(self) -> None:
        """Save the weights unless they are saved already or half updated (on interruption)."""
        if self._weights is None:
            log.warning(
                "interrupted during a PPO update; the last checkpoint (%d steps) stands",
                self.last_saved,
            )
        elif self._weights.num_timesteps != self.last_saved:
            self._save(self._weights)


def restart(model: PPO, seed: int) -> None:
    """Make ``model``'s next rollout what a run resumed here collects: every random generator
    seeded with ``seed + num_timesteps``, and new episodes (the reset SB3's ``learn()`` does for a
    loaded model)."""
    model.set_random_seed(seed + int(model.num_timesteps))
    env = model.get_env()
    if env is None or model._last_obs is None:
        return  # learn() resets the envs itself
    model._last_obs = env.reset()  # type: ignore[assignment]
    model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        model._last_original_obs = vec_normalize.get_original_obs()


class UpdateLogCallback(BaseCallback):
    """Writes every PPO update's ``train/`` values (``losses/`` in TensorBoard) once, at the step
    count of the rollout they were computed from.

    SB3 records them at the end of its update and leaves them for the next dump: that of the
    next rollout (or of an evaluation inside it), under a later step count, and the last update's
    are never written. An update's rollout ended at the ``num_timesteps`` that holds until the
    next rollout starts, so they are written then, and at the end of training.
    """

    def _dump(self) -> None:
        if self.logger.name_to_value:
            self.logger.dump(step=self.num_timesteps)

    def _on_rollout_start(self) -> None:
        self._dump()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        self._dump()


class ProgressCallback(BaseCallback):
    """A progress line through ``logging`` every ``every_steps`` environment steps."""

    def __init__(self, total_timesteps: int, every_steps: int) -> None:
        super().__init__()
        self.total = total_timesteps
        self.every_steps = every_steps
        self._next = every_steps
        self._t0 = time.monotonic()
        self._n0 = 0

    def _on_training_start(self) -> None:
        self._t0 = time.monotonic()
        self._n0 = self.model.num_timesteps
        self._next = self._n0 + self.every_steps

    def _on_step(self) -> bool:
        n = self.model.num_timesteps
        if n >= self._next:
            self._next = n + self.every_steps
            rate = (n - self._n0) / max(time.monotonic() - self._t0, 1e-9)
            buf = self.model.ep_info_buffer
            successes = self.model.ep_success_buffer
            episodes = (
                f"mean return of the last {len(buf)} episodes {safe_mean([e['r'] for e in buf]):.2f}"
                + (f", success {100 * safe_mean(list(successes)):.0f}%" if successes else "")
                if buf
                else "no episode finished yet"
            )
            log.info(
                "ppo %d/%d steps (%.0f%%), %.0f steps/s (incl. evaluation), %s",
                n, self.total, 100.0 * n / max(self.total, 1), rate, episodes,
            )
        return True


def finetune(
    model: PPO,
    normalizer: VecNormalize,
    config: TrainConfig,
    run_dir: str | Path,
    monitors: Sequence[BaseCallback] = (),
    extra_callbacks: Sequence[BaseCallback] = (),
    signals: StopSignals | None = None,
) -> int:
    """Run PPO until ``model.num_timesteps`` reaches ``config.ppo.total_timesteps``.

    Continues the step count of a loaded model (``reset_num_timesteps=False``), checkpoints with
    :class:`CheckpointCallback`, runs the ``monitors`` (evaluations and episode metrics,
    :mod:`wair_gym.training.monitoring`) and logs progress. PPO collects whole rollouts, so it stops at the first rollout boundary at or past
    the total; a run resumed from a checkpoint (always at a boundary) stops where an uninterrupted
    one would. With ``signals`` a stop signal ends training at the next step and raises
    :class:`~wair_gym.training.interrupt.Interrupted` after the checkpoint; on any
    KeyboardInterrupt a checkpoint is written (if the weights are not half updated) before the
    exception propagates, so ``resume`` restarts from there. Returns the final ``num_timesteps``.
    """
    cfg = config.ppo
    remaining = cfg.total_timesteps - model.num_timesteps
    if remaining <= 0:
        return int(model.num_timesteps)
    ckpt_cb = CheckpointCallback(normalizer, run_dir, config, cfg.checkpoint_every_steps)
    # The update's values first: nothing else may dump them at a later step.
    callbacks: list[BaseCallback] = [UpdateLogCallback(), ckpt_cb]
    if signals is not None:
        callbacks.append(StopOnRequest(signals))
    if cfg.progress_every_steps > 0:
        callbacks.append(ProgressCallback(cfg.total_timesteps, cfg.progress_every_steps))
    callbacks.extend(monitors)
    callbacks.extend(extra_callbacks)
    # Where PPO starts, fresh or resumed: the same generators' state either way (see the module).
    model._last_obs = None  # type: ignore[assignment]
    restart(model, config.seed)
    try:
        with signals.deferred() if signals is not None else nullcontext():
            model.learn(
                total_timesteps=remaining,
                callback=CallbackList(callbacks),
                reset_num_timesteps=model.num_timesteps == 0,
                progress_bar=False,
            )
    except KeyboardInterrupt:
        log.warning("interrupted at %d steps", model.num_timesteps)
        ckpt_cb.save_now()
        raise
    if signals is not None and signals.signum is not None:
        raise Interrupted(signals.signum)
    return int(model.num_timesteps)
