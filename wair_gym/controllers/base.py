"""The controller interface shared by the baselines and by learned policies."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from wair_gym.envs.wair_husky_v0 import WairHuskyEnv


@runtime_checkable
class Controller(Protocol):
    """Chooses the environment's (normalised) action every control step.

    Model-based controllers read the simulator state from ``env`` (the unwrapped environment); a
    learned policy uses only ``obs``. ``reset`` is called after every ``env.reset``.
    """

    name: str

    def reset(self, env: WairHuskyEnv) -> None: ...

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray: ...


class NoThrustController:
    """Zero thrust (and no leg residual): the legs on the scripted trot alone."""

    name = "none"

    def reset(self, env: WairHuskyEnv) -> None:
        self._zero = np.zeros(env.action_space.shape, dtype=np.float32)

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        return self._zero


def wrench_to_action(env: WairHuskyEnv, wrench_body: np.ndarray) -> np.ndarray:
    """Normalised action of a body-frame thrust wrench [fx, fy, fz, mx, my, mz] (N, N m) in the
    environment's wrench action mode (clipped to the Box; residual entries zero)."""
    if env.action_mode != "wrench":
        raise ValueError(f"wrench controllers need action_mode='wrench', env has {env.action_mode!r}")
    w = np.asarray(wrench_body, dtype=float)
    if env.body_mode == "sagittal":
        thrust = np.array([w[0] / env.force_limit_N, w[2] / env.force_limit_N,
                           w[4] / env.moment_limit_Nm])
    else:
        thrust = np.concatenate([w[:3] / env.force_limit_N, w[3:] / env.moment_limit_Nm])
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[: thrust.size] = np.clip(thrust, -1.0, 1.0)
    return action
