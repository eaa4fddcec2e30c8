"""A trained policy (behaviour-cloned, DAgger-refined, PPO fine-tuned) as a controller."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wair_gym.envs.wair_husky_v0 import WairHuskyEnv

if TYPE_CHECKING:
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import BasePolicy
    from stable_baselines3.common.vec_env import VecNormalize


class PolicyController:
    """Deterministic actions of the policy saved in a training run folder, with the observation
    normalisation it was trained with.

    :param run_dir: folder written by ``wair-train``.
    :param which: ``"final"`` (after PPO), ``"bc"`` (behaviour cloning only), ``"dagger"``
        (after DAgger) or ``"latest"``.
    """

    def __init__(self, run_dir: str | Path, which: str = "final") -> None:
        from wair_gym.training.pipeline import load_policy

        self.name = "policy" if which == "final" else f"policy_{which}"
        self.model: PPO | BasePolicy
        self.model, self.vecnorm = load_policy(run_dir, which=which)

    @classmethod
    def from_model(
        cls, model: PPO | BasePolicy, vecnorm: VecNormalize, name: str = "policy"
    ) -> PolicyController:
        """A controller of a policy in memory (DAgger's learner). Given the bare SB3 policy
        (``PPO.policy``) it pickles, so worker processes can run it; the VecNormalize pickles
        without its environments."""
        self = cls.__new__(cls)
        self.name, self.model, self.vecnorm = name, model, vecnorm
        return self

    def reset(self, env: WairHuskyEnv) -> None:
        if self.model.observation_space.shape != env.observation_space.shape:
            raise ValueError(
                f"policy observes {self.model.observation_space.shape}, the environment gives "
                f"{env.observation_space.shape}: it was trained on another environment"
            )

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        from wair_gym.training.pipeline import policy_action

        return np.asarray(policy_action(self.model, self.vecnorm, obs), dtype=np.float32)
