"""A Gymnasium vector environment as a stable-baselines3 ``VecEnv``.

stable-baselines3 steps its environments through its own ``VecEnv`` interface (one list of info
dicts per step, the episode's last observation in ``info["terminal_observation"]``, reset in the
same step). :class:`GymVectorAdapter` gives that interface to any Gymnasium ``VectorEnv`` made in
``SameStep`` autoreset mode, so SB3's ``VecNormalize``, ``VecMonitor``, checkpoints and
evaluation callbacks work on top unchanged, while the robots step in one call.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from wair_gym.envs.vector import info_row

SUCCESS_KEY = "is_success"


class GymVectorAdapter(VecEnv):
    """SB3's ``VecEnv`` over a Gymnasium ``VectorEnv`` (``SameStep`` autoreset).

    Each step's per-env info dict holds ``"is_success"`` (when the vector env reports it) and
    ``"TimeLimit.truncated"``; when an episode ends it holds the whole final info of that episode
    and ``"terminal_observation"``, as SB3's own vector envs do. The stacked info of the last
    step (Gymnasium's dict of arrays, every key) is in :attr:`last_infos`, for callbacks that log
    per-step quantities without building a dict per env.
    """

    def __init__(self, venv: VectorEnv) -> None:
        mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"the vector env must autoreset in SameStep mode, has {mode!r}")
        self.venv = venv
        self.render_mode = venv.render_mode
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None
        self.last_infos: dict[str, Any] = {}

    def reset(self) -> np.ndarray:
        seeds = self._seeds
        seed: list[int | None] | None = None if all(s is None for s in seeds) else list(seeds)
        options = self._options[0] if self._options and self._options[0] else None
        if any(opt != self._options[0] for opt in self._options):
            raise ValueError("GymVectorAdapter takes one set of reset options for every env")
        obs, infos = self.venv.reset(seed=seed, options=options)
        self.last_infos = infos
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called before step_async()")
        obs, reward, terminated, truncated, infos = self.venv.step(self._actions)
        self._actions = None
        self.last_infos = infos
        dones = terminated | truncated
        success = infos.get(SUCCESS_KEY)
        out: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
            for i in range(self.num_envs)
        ]
        if success is not None:
            for i in range(self.num_envs):
                out[i][SUCCESS_KEY] = bool(success[i])
        final_obs, final_info = infos.get("final_obs"), infos.get("final_info", {})
        for i in np.flatnonzero(dones):
            out[i].update(info_row(final_info, int(i)))
            out[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            out[i]["terminal_observation"] = final_obs[i]
        return obs, reward.astype(np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    def _targets(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        values = self.venv.get_attr(attr_name)
        return [values[i] for i in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        robots = _sub_envs(self.venv)
        for i in self._targets(indices):
            setattr(robots[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        robots = _sub_envs(self.venv)
        return [
            getattr(robots[i], method_name)(*method_args, **method_kwargs)
            for i in self._targets(indices)
        ]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        # The robots of a native vector env are bare environments.
        return [False for _ in self._targets(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render() or ()
        return list(frames)


def _sub_envs(venv: VectorEnv) -> Sequence[Any]:
    robots = getattr(venv, "robots", None) or getattr(venv, "envs", None)
    if robots is None:
        raise AttributeError(f"{type(venv).__name__} does not expose its sub-environments")
    return robots
