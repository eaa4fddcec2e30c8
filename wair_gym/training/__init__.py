"""Training pipeline: behaviour cloning on stable-baselines3's own policy, then PPO fine-tuning.

``train(TrainConfig(...))`` (or ``wair-train``) runs both stages and writes a run folder;
evaluation reads its policies' safe artefacts (``wair_gym.runs.policy_artefact``), while
``load_policy(run_dir)`` and ``policy_action(model, vecnorm, obs)`` unpickle and run the SB3
files of a trusted run; a run stopped by SIGINT or SIGTERM raises ``Interrupted`` after saving a
checkpoint.
"""

from wair_gym.runs.run_folder import load_policy, policy_action
from wair_gym.training.bc import BCEpoch, BCResult, behaviour_clone, discounted_returns
from wair_gym.training.config import (
    BCConfig,
    PPOConfig,
    TrainConfig,
    load_config,
    save_config,
)
from wair_gym.training.envs import make_env, make_vec_env
from wair_gym.training.interrupt import Interrupted
from wair_gym.training.run import TrainResult, train

__all__ = [
    "BCConfig",
    "BCEpoch",
    "BCResult",
    "Interrupted",
    "PPOConfig",
    "TrainConfig",
    "TrainResult",
    "behaviour_clone",
    "discounted_returns",
    "load_config",
    "load_policy",
    "make_env",
    "make_vec_env",
    "policy_action",
    "save_config",
    "train",
]
