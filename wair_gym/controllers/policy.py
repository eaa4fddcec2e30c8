"""A trained policy (behaviour-cloned and PPO fine-tuned) as a controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wair_gym.envs.wair_husky_v0 import WairHuskyEnv


class PolicyController:
    """Deterministic actions of the policy saved in a training run folder, with the observation
    normalisation it was trained with.

    :param run_dir: folder written by ``wair-train``.
    :param which: ``"final"`` (after PPO), ``"bc"`` (behaviour cloning only) or ``"latest"``.
    """

    def __init__(self, run_dir: str | Path, which: str = "final") -> None:
        from wair_gym.training.pipeline import load_policy

        self.name = "policy" if which == "final" else f"policy_{which}"
        self.model, self.vecnorm = load_policy(run_dir, which=which)

    def reset(self, env: WairHuskyEnv) -> None:
        if self.model.observation_space.shape != env.observation_space.shape:
            raise ValueError(
                f"policy observes {self.model.observation_space.shape}, the environment gives "
                f"{env.observation_space.shape}: it was trained on another environment"
            )

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        from wair_gym.training.pipeline import policy_action

        return np.asarray(policy_action(self.model, self.vecnorm, obs), dtype=np.float32)
