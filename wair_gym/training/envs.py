"""Environments as the policy sees them: actions in [-1, 1], observations normalised by frozen
statistics of an expert dataset (or, for PPO from scratch without one, running statistics).

Expert datasets store actions in the environment's normalised space [-1, 1]. Environments of this
package already act in that space; for any other Box-action environment (e.g. Pendulum-v1, torque
in [-2, 2] N m) :func:`make_env` adds Gymnasium's affine ``RescaleAction`` so that the policy, the
dataset labels and the PPO updates all use the same action scale.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RescaleAction
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecMonitor,
    VecNormalize,
)

from wair_gym.core.validation import check_choice
from wair_gym.training.vec_adapter import GymVectorAdapter

# VecNormalize's default clip: a feature beyond 10 std of the dataset is far off the data anyway.
OBS_CLIP = 10.0


def make_raw_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """``gymnasium.make`` with the package's ids registered; a Box action space is required."""
    import wair_gym  # noqa: F401  (registers the WairHusky ids)

    try:
        env = gym.make(env_id, **(env_kwargs or {}))
    except gym.error.Error as exc:
        raise ValueError(f"env_id {env_id!r} cannot be made: {exc}") from exc
    if not isinstance(env.action_space, gym.spaces.Box):
        env.close()
        raise ValueError(f"env_id {env_id!r} must have a Box action space, has {env.action_space}")
    if not isinstance(env.observation_space, gym.spaces.Box):
        env.close()
        raise ValueError(
            f"env_id {env_id!r} must have a Box observation space, has {env.observation_space}"
        )
    return env


_ACTION_SPACES: dict[tuple[str, str], gym.spaces.Box] = {}


def env_action_space(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.spaces.Box:
    """The environment's own action Box (before :func:`make_env`'s rescaling), made once per
    id and kwargs (every saved policy records it)."""
    key = (env_id, json.dumps(env_kwargs or {}, sort_keys=True, default=repr))
    if key not in _ACTION_SPACES:
        env = make_raw_env(env_id, env_kwargs)
        _ACTION_SPACES[key] = env.action_space  # type: ignore[assignment]
        env.close()
    return _ACTION_SPACES[key]


def is_unit_box(space: gym.spaces.Box) -> bool:
    """True when every action bound is exactly -1 or +1."""
    return bool(np.all(space.low == -1.0) and np.all(space.high == 1.0))


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """The environment in the policy's action space [-1, 1], with episode statistics (Monitor)."""
    env = make_raw_env(env_id, env_kwargs)
    if not is_unit_box(env.action_space):  # type: ignore[arg-type]
        if not (np.all(np.isfinite(env.action_space.low)) and np.all(np.isfinite(env.action_space.high))):
            env.close()
            raise ValueError(f"env_id {env_id!r} has an unbounded action space; cannot normalise it")
        shape = env.action_space.shape
        env = RescaleAction(
            env, -np.ones(shape, dtype=np.float32), np.ones(shape, dtype=np.float32)
        )
    return Monitor(env)


def _env_factory(env_id: str, env_kwargs: dict[str, Any]) -> gym.Env:
    return make_env(env_id, env_kwargs)


def has_vector_entry_point(env_id: str) -> bool:
    """Whether ``env_id`` is registered with a native vector environment."""
    import wair_gym  # noqa: F401  (registers the WairHusky ids)

    spec = gym.registry.get(env_id)
    return spec is not None and spec.vector_entry_point is not None


def make_vec_env(
    env_id: str, env_kwargs: dict[str, Any] | None, n_envs: int, kind: str = "batched"
) -> VecEnv:
    """``n_envs`` environments for SB3: ``"batched"``, the id's native vector env
    (:class:`~wair_gym.training.vec_adapter.GymVectorAdapter` under SB3's ``VecMonitor``; a
    DummyVecEnv for ids without one), or copies of :func:`make_env` in a DummyVecEnv or
    SubprocVecEnv."""
    check_choice("vec_env", kind, ("batched", "dummy", "subproc"))
    if kind == "batched" and has_vector_entry_point(env_id):
        venv = gym.make_vec(
            env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
            autoreset_mode="SameStep", **dict(env_kwargs or {}),
        )
        return VecMonitor(GymVectorAdapter(venv))
    # A partial of a module-level function pickles, which SubprocVecEnv needs.
    fns: list[Callable[[], gym.Env]] = [
        functools.partial(_env_factory, env_id, dict(env_kwargs or {})) for _ in range(n_envs)
    ]
    if kind == "subproc":
        return SubprocVecEnv(fns)
    return DummyVecEnv(fns)


def frozen_normalizer(venv: VecEnv, obs_rms: RunningMeanStd, gamma: float) -> VecNormalize:
    """Wrap ``venv`` in a VecNormalize that normalises observations with ``obs_rms`` and never
    updates them, and leaves rewards alone (the cloned weights only make sense for these stats)."""
    vn = VecNormalize(
        venv, training=False, norm_obs=True, norm_reward=False, clip_obs=OBS_CLIP, gamma=gamma
    )
    vn.obs_rms = obs_rms.copy()
    return vn


def running_normalizer(venv: VecEnv, gamma: float) -> VecNormalize:
    """Wrap ``venv`` in a VecNormalize whose observation statistics start empty and are updated on
    every observation it returns (PPO from scratch, without a dataset to fit them on); rewards
    are left alone. Evaluation copies them frozen."""
    return VecNormalize(
        venv, training=True, norm_obs=True, norm_reward=False, clip_obs=OBS_CLIP, gamma=gamma
    )


def observation_stats(observations: np.ndarray, std_min: float) -> RunningMeanStd:
    """Mean and variance of a dataset's observations, with the variance floored at ``std_min**2``
    so a feature that is constant in the data (a flag, a fixed target) maps to finite values."""
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or len(obs) < 2:
        raise ValueError(f"observation stats need an (N >= 2, dim) array, got shape {obs.shape}")
    rms = RunningMeanStd(shape=obs.shape[1:])
    rms.mean = obs.mean(axis=0)
    rms.var = np.maximum(obs.var(axis=0), std_min**2)
    rms.count = float(len(obs))
    return rms


