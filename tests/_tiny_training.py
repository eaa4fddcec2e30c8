"""The smallest real training run of WairHusky-v1, for tests that need a trained policy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

TINY_TRAINING: dict[str, Any] = {
    "experts_path": None, "env_kwargs": {"slope_deg": 10.0}, "bc": {"epochs": 0},
    "ppo": {"total_timesteps": 256, "n_envs": 4, "n_steps": 64, "batch_size": 64,
            "n_epochs": 1, "net_arch": [16, 16], "eval_episodes": 2, "eval_every_steps": 256,
            "checkpoint_every_steps": 256, "reference_controllers": [],
            "progress_every_steps": 0},
}
"""PPO from scratch for one update of four robots at 10 deg."""


def train_tiny(run_dir: Path, seed: int) -> Path:
    from wair_gym.training.config import TrainConfig
    from wair_gym.training.run import train

    train(TrainConfig.from_dict({**TINY_TRAINING, "seed": seed, "out_dir": str(run_dir)}))
    return run_dir
