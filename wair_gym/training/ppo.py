"""PPO fine-tuning of the cloned policy: model construction, logging, checkpoints and resume.

Everything here extends stable-baselines3 through its own extension points (callbacks, logger
output formats, ``learn(reset_num_timesteps=False)``) instead of a forked training loop.

TensorBoard scalars use CleanRL's namespaces: SB3's ``rollout/`` and ``time/`` keys are written as
``charts/``, its ``train/`` keys as ``losses/`` (``train/learning_rate`` as
``charts/learning_rate``), evaluations as ``eval/`` and behaviour cloning as ``bc/``. The run's
hyperparameters are logged once as a text table.

A checkpoint is three files written atomically (temporary file in the same folder, then
``os.replace``): the SB3 model zip, the pickled VecNormalize statistics and a JSON manifest that
also holds the run's config (``checkpoints/config.yaml`` holds it as YAML);
``checkpoints/latest.json`` is replaced last, so it always names a complete checkpoint. Checkpoints are taken at the start of a rollout, i.e. after the previous
PPO update, so the saved weights and ``num_timesteps`` describe the same moment.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from wair_gym.atomic import atomic_write, atomic_write_json
from wair_gym.training.config import SECTIONS, PPOConfig, TrainConfig, save_config

log = logging.getLogger("wair_gym.training")

_KEY_RENAMES: tuple[tuple[str, str], ...] = (
    ("train/learning_rate", "charts/learning_rate"),
    ("train/", "losses/"),
    ("rollout/", "charts/"),
    ("time/", "charts/"),
)

CHECKPOINT_DIR = "checkpoints"
LATEST = "latest.json"
_ACTIVATIONS: dict[str, type[th.nn.Module]] = {"tanh": th.nn.Tanh, "relu": th.nn.ReLU}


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


def build_ppo(venv: VecEnv, config: PPOConfig, seed: int) -> PPO:
    """``PPO("MlpPolicy", venv)`` with separate actor and critic MLPs of ``config.net_arch``."""
    arch = list(config.net_arch)
    return PPO(
        policy="MlpPolicy",
        env=venv,
        learning_rate=config.learning_rate,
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
            "activation_fn": _ACTIVATIONS[config.activation],
        },
        seed=seed,
        device=config.device,
        verbose=0,
    )


def save_model(model: PPO, path: str | Path) -> Path:
    """Write the SB3 model zip atomically."""
    return atomic_write(path, lambda tmp: model.save(tmp))


def save_normalizer(normalizer: VecNormalize, path: str | Path) -> Path:
    """Write the VecNormalize statistics (pickle, without the wrapped envs) atomically."""
    return atomic_write(path, lambda tmp: normalizer.save(str(tmp)))


@dataclass(frozen=True)
class Checkpoint:
    """A complete checkpoint on disk."""

    num_timesteps: int
    model_path: Path
    normalizer_path: Path
    manifest_path: Path


def save_checkpoint(
    model: PPO, normalizer: VecNormalize, run_dir: str | Path, config: TrainConfig
) -> Checkpoint:
    """Write model, normalisation stats and manifest, then point ``latest.json`` at them."""
    ckpt_dir = Path(run_dir) / CHECKPOINT_DIR
    stem = f"ppo_{model.num_timesteps:010d}_steps"
    model_path = save_model(model, ckpt_dir / f"{stem}.zip")
    norm_path = save_normalizer(normalizer, ckpt_dir / f"{stem}_vecnormalize.pkl")
    manifest = {
        "num_timesteps": int(model.num_timesteps),
        "model": model_path.name,
        "vecnormalize": norm_path.name,
        "saved_unix_s": time.time(),
        "config": config.to_dict(),
    }
    manifest_path = atomic_write_json(ckpt_dir / f"{stem}.json", manifest)
    # The YAML form too, so the checkpoint folder alone says how its weights were trained.
    save_config(config, ckpt_dir / "config.yaml")
    atomic_write_json(ckpt_dir / LATEST, manifest)
    return Checkpoint(int(model.num_timesteps), model_path, norm_path, manifest_path)


def latest_checkpoint(run_dir: str | Path) -> Checkpoint | None:
    """The checkpoint named by ``latest.json``, or None if the run has none yet."""
    ckpt_dir = Path(run_dir) / CHECKPOINT_DIR
    latest = ckpt_dir / LATEST
    if not latest.is_file():
        return None
    try:
        manifest = json.loads(latest.read_text())
        ckpt = Checkpoint(
            int(manifest["num_timesteps"]),
            ckpt_dir / manifest["model"],
            ckpt_dir / manifest["vecnormalize"],
            latest,
        )
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint manifest {str(latest)!r} is unreadable: {exc}") from exc
    for p in (ckpt.model_path, ckpt.normalizer_path):
        if not p.is_file():
            raise ValueError(f"checkpoint manifest {str(latest)!r} names missing file {p.name!r}")
    return ckpt


class CheckpointCallback(BaseCallback):
    """Atomic checkpoint at the first rollout start at least ``every_steps`` after the last one,
    and at the end of training."""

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

    def _on_training_start(self) -> None:
        # A resumed run must not re-save the checkpoint it was loaded from.
        self.last_saved = self.model.num_timesteps

    def _save(self) -> None:
        ckpt = save_checkpoint(self.model, self.normalizer, self.run_dir, self.config)  # type: ignore[arg-type]
        self.last_saved = ckpt.num_timesteps
        self.saved.append(ckpt)
        log.info("checkpoint at %d steps: %s", ckpt.num_timesteps, ckpt.model_path.name)

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps - self.last_saved >= self.every_steps:
            self._save()

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self.model.num_timesteps != self.last_saved:
            self._save()

    def save_now(self) -> None:
        """Save immediately (used when training is interrupted)."""
        if self.model is not None and self.model.num_timesteps != self.last_saved:
            self._save()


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
            episodes = (
                f"mean return of the last {len(buf)} episodes {safe_mean([e['r'] for e in buf]):.2f}"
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
    eval_venv: VecNormalize | None = None,
    extra_callbacks: Sequence[BaseCallback] = (),
) -> int:
    """Run PPO until ``model.num_timesteps`` reaches ``config.ppo.total_timesteps``.

    Continues the step count of a loaded model (``reset_num_timesteps=False``), checkpoints with
    :class:`CheckpointCallback`, evaluates on ``eval_venv`` every ``eval_every_steps`` and logs
    progress. On KeyboardInterrupt a checkpoint is written before the exception propagates, so
    ``resume`` restarts from there. Returns the final ``num_timesteps``.
    """
    cfg = config.ppo
    remaining = cfg.total_timesteps - model.num_timesteps
    if remaining <= 0:
        return int(model.num_timesteps)
    ckpt_cb = CheckpointCallback(normalizer, run_dir, config, cfg.checkpoint_every_steps)
    callbacks: list[BaseCallback] = [ckpt_cb]
    if cfg.progress_every_steps > 0:
        callbacks.append(ProgressCallback(cfg.total_timesteps, cfg.progress_every_steps))
    if eval_venv is not None and cfg.eval_every_steps > 0 and cfg.eval_episodes > 0:
        callbacks.append(
            EvalCallback(
                eval_venv,
                n_eval_episodes=cfg.eval_episodes,
                eval_freq=max(cfg.eval_every_steps // cfg.n_envs, 1),
                deterministic=True,
                verbose=0,
                warn=False,
            )
        )
    callbacks.extend(extra_callbacks)
    try:
        model.learn(
            total_timesteps=remaining,
            callback=CallbackList(callbacks),
            reset_num_timesteps=model.num_timesteps == 0,
            progress_bar=False,
        )
    except KeyboardInterrupt:
        log.warning("interrupted at %d steps; saving a checkpoint", model.num_timesteps)
        ckpt_cb.save_now()
        raise
    # SB3 dumps an update's losses only at the next rollout; write the last update's too.
    model.logger.dump(step=model.num_timesteps)
    return int(model.num_timesteps)
