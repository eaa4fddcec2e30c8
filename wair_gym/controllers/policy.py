"""A trained policy (behaviour-cloned, DAgger-refined, PPO fine-tuned) as a controller."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wair_gym.envs.wair_husky import WairHuskyEnv

if TYPE_CHECKING:
    from stable_baselines3 import PPO
    from stable_baselines3.common.policies import BasePolicy
    from stable_baselines3.common.vec_env import VecNormalize

    from wair_gym.runs.policy_artefact import PolicyArtefact


class PolicyController:
    """Deterministic actions of the policy saved in a training run folder, with the observation
    normalisation it was trained with.

    By default the run's safe artefact is loaded (:mod:`wair_gym.runs.policy_artefact`: weights and
    JSON, nothing unpickled); a folder that holds only the SB3 zip and pickles is refused unless
    ``trust_pickle``, which loads those instead (they can run code when unpickled).

    :param run_dir: folder written by ``wair-train``.
    :param which: ``"final"`` (after PPO), ``"bc"`` (behaviour cloning only), ``"dagger"``
        (after DAgger) or ``"latest"``.
    :param trust_pickle: load the SB3 model zip and pickled VecNormalize instead of the artefact.
    :param env_id: refuse a policy trained on another environment (None: no check).
    """

    def __init__(
        self,
        run_dir: str | Path,
        which: str = "final",
        *,
        trust_pickle: bool = False,
        env_id: str | None = None,
    ) -> None:
        from wair_gym.runs.policy_artefact import load_artefact
        from wair_gym.runs.run_folder import load_policy, policy_files, untrusted_pickles

        self.name = "policy" if which == "final" else f"policy_{which}"
        files = policy_files(run_dir, which)
        self.artefact: PolicyArtefact | None = None
        self.model: PPO | BasePolicy | None = None
        self.vecnorm: VecNormalize | None = None
        if not trust_pickle:
            if not files.artefact.is_file():
                raise untrusted_pickles(files)
            self.artefact = load_artefact(files.artefact, env_id=env_id)
            return
        if env_id is not None:
            from wair_gym.runs.run_folder import CONFIG_FILE, read_config_file

            config_path = files.run / CONFIG_FILE
            trained_on = read_config_file(config_path).get("env_id") if config_path.is_file() else None
            if trained_on is not None and trained_on != env_id:
                raise ValueError(f"run config {str(config_path)!r}: the policy was trained on "
                                 f"{trained_on}, not {env_id}")
        self.model, self.vecnorm = load_policy(run_dir, which=which)

    @classmethod
    def from_model(
        cls, model: PPO | BasePolicy, vecnorm: VecNormalize, name: str = "policy"
    ) -> PolicyController:
        """A controller of a policy in memory (DAgger's learner). Given the bare SB3 policy
        (``PPO.policy``) it pickles, so worker processes can run it; the VecNormalize pickles
        without its environments."""
        self = cls.__new__(cls)
        self.name, self.model, self.vecnorm, self.artefact = name, model, vecnorm, None
        return self

    @property
    def obs_shape(self) -> tuple[int, ...]:
        if self.artefact is not None:
            return (self.artefact.obs_dim,)
        assert self.model is not None
        return tuple(self.model.observation_space.shape)  # type: ignore[arg-type]

    def weights_hash(self) -> str:
        """A hash of the weights and observation statistics this controller acts with (a
        retrained run is another policy)."""
        from wair_gym.core.config_hash import config_hash

        if self.artefact is not None:
            a = self.artefact
            weights = {k: v.detach().cpu().numpy() for k, v in a.weights.items()}
            return config_hash({"weights": weights, "obs_mean": a.obs_mean, "obs_var": a.obs_var})
        assert self.model is not None and self.vecnorm is not None
        policy = getattr(self.model, "policy", self.model)
        weights = {k: v.detach().cpu().numpy() for k, v in policy.state_dict().items()}
        rms = self.vecnorm.obs_rms
        return config_hash({"weights": weights, "obs_mean": rms.mean, "obs_var": rms.var})

    def reset(self, env: WairHuskyEnv) -> None:
        if self.obs_shape != env.observation_space.shape:
            raise ValueError(
                f"policy observes {self.obs_shape}, the environment gives "
                f"{env.observation_space.shape}: it was trained on another environment"
            )

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        if self.artefact is not None:
            return np.asarray(self.artefact.deterministic_action(obs), dtype=np.float32)
        from wair_gym.runs.run_folder import policy_action

        assert self.model is not None and self.vecnorm is not None
        return np.asarray(policy_action(self.model, self.vecnorm, obs), dtype=np.float32)
