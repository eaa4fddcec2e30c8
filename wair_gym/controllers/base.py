"""The controller interface shared by the baselines and by learned policies."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from wair_gym.envs.wair_husky import WairHuskyEnv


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


def edf_to_action(env: WairHuskyEnv, edf_thrust_N: np.ndarray) -> np.ndarray:
    """Normalised action of per-EDF thrust vectors (4, 3) (N, body axes) in the environment's
    per-EDF action mode: each vector over the EDF's limit (residual entries zero)."""
    if env.action_mode != "edf":
        raise ValueError(f"EDF thrust vectors need action_mode='edf', env has {env.action_mode!r}")
    f = np.asarray(edf_thrust_N, dtype=float).reshape(-1, 3) / env.params.max_thrust_per_edf_N
    thrust = f.astype(np.float32)
    # A vector at its limit may round to a float32 norm a hair above 1, which the env would
    # report as saturated: such vectors are rounded inwards instead.
    norms = np.linalg.norm(thrust.astype(np.float64), axis=1)
    over = norms > 1.0
    thrust[over] = (f[over] * ((1.0 - 4.0 * np.finfo(np.float32).eps) / norms[over])[:, None]).astype(
        np.float32
    )
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    action[: thrust.size] = np.clip(thrust.ravel(), -1.0, 1.0)
    return action


def thrust_action(env: WairHuskyEnv, wrench_body: np.ndarray) -> np.ndarray:
    """Normalised action that makes the body-frame thrust wrench [fx, fy, fz, mx, my, mz]
    (N, N m) in either action mode: the wrench itself (the env allocates it), or the per-EDF
    vectors of :meth:`~wair_gym.model.thrusters.ThrustAllocator.allocate_within_limits` (exact
    within the EDFs' limits when they can make it, the closest wrench they can when not)."""
    if env.action_mode == "wrench":
        return wrench_to_action(env, wrench_body)
    return edf_to_action(env, env.allocator.allocate_within_limits(wrench_body).edf_thrust_N)
