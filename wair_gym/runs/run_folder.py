"""A training run's folder: the name of every file in it, which policy each one holds, and
how they are loaded.

Training (:mod:`wair_gym.training`) writes these files; evaluation, the policy controller and
``wair-export`` read them. Their names live here, below all of those, so that none of the
readers imports the trainer.
"""

from __future__ import annotations

import json
import os
import pickle
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from wair_gym.runs.paths import bare_file_in, check_inside

POLICY_KINDS: tuple[str, ...] = ("final", "bc", "dagger", "latest")
"""The policies a run folder holds: after PPO, after cloning, after DAgger, the last checkpoint;
any checkpoint is also named by the steps its weights were trained on (:func:`checkpoint_kind`)."""


_CHECKPOINT_KIND = re.compile(r"ckpt_(\d+)")


POLICY_KIND_METAVAR = "{" + ",".join(POLICY_KINDS) + ",ckpt_<steps>}"
"""How a command line shows the policy kinds."""


def checkpoint_kind(steps: int) -> str:
    """The policy kind of the checkpoint whose weights were trained on ``steps`` env steps."""
    return f"ckpt_{int(steps)}"


def checkpoint_steps(kind: str) -> int | None:
    """The steps of a :func:`checkpoint_kind` (None for the named kinds)."""
    found = _CHECKPOINT_KIND.fullmatch(kind) if isinstance(kind, str) else None
    return None if found is None else int(found.group(1))


def check_policy_kind(name: str, value: Any) -> str:
    """``value`` if it names a policy of a run folder (one of POLICY_KINDS or ``ckpt_<steps>``),
    else a one-line ValueError naming ``name``."""
    if value in POLICY_KINDS or checkpoint_steps(value) is not None:
        return value
    raise ValueError(
        f"{name} must be one of {', '.join(POLICY_KINDS)} or ckpt_<steps> (a checkpoint); "
        f"got {value!r}"
    )


CONFIG_FILE = "config.yaml"


BC_POLICY = "bc_policy.zip"


BC_NORMALIZER = "bc_vecnormalize.pkl"


FINAL_POLICY = "final_policy.zip"


FINAL_NORMALIZER = "vecnormalize.pkl"


def _corrupt(path: Path, what: str, exc: BaseException) -> ValueError:
    reason = (str(exc).splitlines() or [""])[0] or type(exc).__name__
    return ValueError(f"{str(path)!r} is corrupt or not {what} ({reason})")


def load_normalizer(path: Path, venv: VecEnv | None, training: bool = False) -> VecNormalize:
    """Saved statistics, frozen (evaluation, fine-tuning the clone) or, with ``training``, still
    running (PPO from scratch without a dataset); rewards are never normalised. A file that does
    not unpickle is a one-line ValueError naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"normalisation statistics {str(path)!r} do not exist")
    try:
        with path.open("rb") as f:
            normalizer = pickle.load(f)
    except Exception as exc:  # a corrupt pickle fails in any of its opcodes
        raise _corrupt(path, "an SB3 VecNormalize pickle", exc) from exc
    if not isinstance(normalizer, VecNormalize):
        raise ValueError(f"{str(path)!r} is not an SB3 VecNormalize pickle (it holds a "
                         f"{type(normalizer).__name__})")
    # Set from the run's kind rather than trusted from the pickle.
    normalizer.training = training
    normalizer.norm_reward = False
    if venv is not None:
        normalizer.set_venv(venv)
    return normalizer


def silent_logger() -> Logger:
    """An SB3 logger that writes nothing and has no folder: what every PPO model this project
    makes or loads carries until a training run gives it its own.

    A model without a logger of its own gets SB3's default when ``learn()`` starts, and that one
    makes an empty ``SB3-<date and time>`` folder in the system temp directory every time, even
    when it writes nothing (``stable_baselines3.common.logger.configure(folder=None)``)."""
    return Logger(folder=None, output_formats=[])


def load_model(path: Path, **kwargs: Any) -> PPO:
    """``PPO.load(path, **kwargs)`` with :func:`silent_logger` (SB3 does not save a model's
    logger); a file that does not load is a one-line ValueError naming it (a zip of the wrong
    kind fails in zip, JSON, pickle or torch code alike)."""
    if not path.is_file():
        raise FileNotFoundError(f"policy {str(path)!r} does not exist")
    try:
        model = PPO.load(path, **kwargs)
    except Exception as exc:
        raise _corrupt(path, "an SB3 PPO model zip", exc) from exc
    model.set_logger(silent_logger())
    return model


@dataclass(frozen=True)
class PolicyFiles:
    """The files of one of a run's policies."""

    run: Path
    """The run folder."""
    model: Path
    """SB3 model zip (unpickled when loaded)."""
    normalizer: Path
    """Pickled VecNormalize statistics."""
    artefact: Path
    """The safe artefact's JSON (its weights beside it)."""


def policy_files(run_dir: str | Path, which: str = "final") -> PolicyFiles:
    """Where a run keeps its ``which`` policy: 'final' (after PPO), 'bc' (after cloning),
    'dagger' (after DAgger), 'latest' (last checkpoint) or 'ckpt_<steps>' (the checkpoint
    trained on that many steps); nothing is loaded."""
    check_policy_kind("which", which)
    run = Path(run_dir)
    if not run.is_dir():
        raise ValueError(f"run_dir {str(run)!r} is not a folder")
    steps = checkpoint_steps(which)
    if steps is not None:
        model_path, norm_path, _ = checkpoint_files(run, steps)
        if not model_path.is_file() and not artefact_path(model_path).is_file():
            raise FileNotFoundError(f"run {str(run)!r} has no checkpoint of {steps} steps "
                                    f"({model_path.name})")
    elif which == "latest":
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
    files = PolicyFiles(run, model_path, norm_path, artefact_path(model_path))
    for path in (files.model, files.normalizer, files.artefact):
        if path.exists() or path.is_symlink():
            check_inside(run, path, f"the {which} policy's file")
    return files


def untrusted_pickles(files: PolicyFiles) -> ValueError | FileNotFoundError:
    """The refusal for a policy whose safe artefact is missing: it names the artefact and what
    to do (trust the pickles, or convert them once with ``wair-export``)."""
    if not files.model.is_file():
        return FileNotFoundError(f"policy artefact {str(files.artefact)!r} does not exist (nor "
                                 f"{files.model.name})")
    return ValueError(
        f"policy artefact {str(files.artefact)!r} does not exist, only the pickles "
        f"{files.model.name} and {files.normalizer.name}, which can run code when loaded: pass "
        f"--trust-pickle if you trust the folder, or convert them once with "
        f"wair-export {files.run!s} --format safe --trust-pickle"
    )


def load_policy(
    run_dir: str | Path, which: str = "final", venv: VecEnv | None = None
) -> tuple[PPO, VecNormalize]:
    """Load a run's SB3 policy and its observation normalisation. Both are unpickled, which can
    run code: for folders one did not write, load the safe artefact instead
    (:func:`policy_files`, :func:`~wair_gym.runs.policy_artefact.load_artefact`).

    :param run_dir: a run folder written by :func:`train`.
    :param which: 'final' (after PPO), 'bc' (after cloning), 'dagger' (after DAgger) or
        'latest' (last checkpoint).
    :param venv: optional vector env to attach to the returned VecNormalize (not needed by
        :func:`policy_action`).
    :return: ``(model, vecnormalize)`` with ``training=False, norm_reward=False``.
    """
    files = policy_files(run_dir, which)
    if not files.model.is_file():
        raise FileNotFoundError(f"policy {str(files.model)!r} does not exist")
    normalizer = load_normalizer(files.normalizer, venv)
    model = load_model(files.model, device="cpu")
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


DAGGER_POLICY = "dagger_policy.zip"


DAGGER_NORMALIZER = "dagger_vecnormalize.pkl"


CHECKPOINT_DIR = "checkpoints"


LATEST = "latest.json"


def artefact_path(model_path: str | Path) -> Path:
    """The safe artefact's JSON beside an SB3 model zip: ``final_policy.zip`` ->
    ``final_policy.json``, ``ppo_<steps>_steps.zip`` -> ``ppo_<steps>_steps_policy.json`` (that
    checkpoint's ``.json`` is its manifest); the weights are beside it as ``.safetensors``."""
    p = Path(model_path)
    stem = p.stem if p.stem.endswith("_policy") else f"{p.stem}_policy"
    return p.with_name(f"{stem}.json")


@dataclass(frozen=True)
class Checkpoint:
    """A complete checkpoint on disk."""

    num_timesteps: int
    """Environment steps of the rollouts the weights were trained on."""
    model_path: Path
    normalizer_path: Path
    manifest_path: Path


def checkpoint_files(run_dir: str | Path, steps: int) -> tuple[Path, Path, Path]:
    """The model zip, normalisation pickle and manifest of a run's checkpoint whose weights were
    trained on ``steps`` environment steps (whether or not they exist)."""
    stem = Path(run_dir) / CHECKPOINT_DIR / f"ppo_{int(steps):010d}_steps"
    return (stem.with_name(f"{stem.name}.zip"), stem.with_name(f"{stem.name}_vecnormalize.pkl"),
            stem.with_name(f"{stem.name}.json"))


def checkpoint_steps_of(path: str | Path) -> int | None:
    """The steps of the checkpoint ``path`` is one of the files of (:func:`checkpoint_files` and
    its safe artefact), or None."""
    p = Path(path)
    found = re.match(r"ppo_(\d+)_steps", p.name)
    if found is None:
        return None
    steps = int(found.group(1))
    model_path, norm_path, manifest_path = checkpoint_files(p.parent.parent, steps)
    artefact = artefact_path(model_path)
    files = (model_path, norm_path, manifest_path, artefact, artefact.with_suffix(".safetensors"))
    return steps if p in files else None


def latest_checkpoint(run_dir: str | Path) -> Checkpoint | None:
    """The checkpoint named by ``latest.json``, or None if the run has none yet. The manifest
    may name only bare file names in ``checkpoints/`` that stay inside the run folder; anything
    else is a one-line ValueError, raised before any file is opened."""
    run = Path(run_dir)
    ckpt_dir = run / CHECKPOINT_DIR
    latest = ckpt_dir / LATEST
    if not latest.is_file():
        return None
    check_inside(run, latest, "checkpoint manifest")
    try:
        manifest = json.loads(latest.read_text())
        steps = int(manifest["num_timesteps"])
        names = (manifest["model"], manifest["vecnormalize"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"checkpoint manifest {str(latest)!r} is unreadable: {exc}") from exc
    where = f"checkpoint manifest {str(latest)!r}:"
    model_path = bare_file_in(ckpt_dir, names[0], f"{where} model", root=run)
    norm_path = bare_file_in(ckpt_dir, names[1], f"{where} vecnormalize", root=run)
    ckpt = Checkpoint(steps, model_path, norm_path, latest)
    for p in (ckpt.model_path, ckpt.normalizer_path):
        if not p.is_file():
            raise ValueError(f"checkpoint manifest {str(latest)!r} names missing file {p.name!r}")
    return ckpt


def to_env_action(action_unit: np.ndarray, space: gym.spaces.Box) -> np.ndarray:
    """Map an action in [-1, 1] to ``space`` (the inverse of the normalisation of the dataset)."""
    a = np.clip(np.asarray(action_unit, dtype=np.float64), -1.0, 1.0)
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    return (low + 0.5 * (a + 1.0) * (high - low)).astype(space.dtype)


def read_config_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The mapping in a YAML config file, as written (fields it leaves out are absent)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"config file {str(p)!r} does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"config file {str(p)!r} is not valid YAML: {exc}") from exc
    if data is not None and not isinstance(data, Mapping):
        raise ValueError(f"config file {str(p)!r} must hold a mapping, got {type(data).__name__}")
    return dict(data or {})
