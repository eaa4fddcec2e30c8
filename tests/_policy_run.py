"""A tiny WairHusky-v1 training run and observations recorded with its policy (shared by the
artefact, evaluation and export tests)."""

from __future__ import annotations

import pickle
import shutil
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO

from wair_gym.runs.policy_artefact import load_artefact
from wair_gym.runs.run_folder import FINAL_NORMALIZER, FINAL_POLICY, artefact_path, load_normalizer
from wair_gym.training.config import BCConfig, PPOConfig, TrainConfig
from wair_gym.training.envs import make_vec_env
from wair_gym.training.ppo import save_policy
from wair_gym.training.run import train

ENV_ID = "WairHusky-v1"
ENV_KWARGS = {"slope_deg": 20.0, "mu": 0.5}
ACTION_GAIN = 40.0
"""The random init's mean actions are about 0.01; scaled up, many leave [-1, 1] and are clipped."""


@dataclass(frozen=True)
class PolicyRun:
    run_dir: Path
    observations: np.ndarray
    """1,000 observations of the run's final policy driving the env (seeded episodes)."""


def tiny_config(out: Path) -> TrainConfig:
    """PPO from scratch on running statistics: 2 rollouts of 4 batched robots."""
    return TrainConfig(
        env_id=ENV_ID, env_kwargs=ENV_KWARGS, experts_path=None, out_dir=str(out), seed=7,
        bc=BCConfig(epochs=0, eval_episodes=0),
        ppo=PPOConfig(total_timesteps=256, n_envs=4, n_steps=32, batch_size=64, n_epochs=1,
                      net_arch=(16, 16), checkpoint_every_steps=128, eval_every_steps=0,
                      eval_episodes=0, reference_controllers=(), progress_every_steps=0),
    )


def make_policy_run(out: Path, observations: int = 1000) -> PolicyRun:
    """Train, then re-save the final policy with its mean action scaled by ACTION_GAIN through
    the run's own writer (zip, pickle and artefact alike), and record observations."""
    config = tiny_config(out)
    train(config)
    model = PPO.load(out / FINAL_POLICY, device="cpu")
    venv = make_vec_env(ENV_ID, ENV_KWARGS, 1, "dummy")  # VecNormalize saves only with one
    normalizer = load_normalizer(out / FINAL_NORMALIZER, venv)
    with th.no_grad():
        model.policy.action_net.weight.mul_(ACTION_GAIN)
        model.policy.action_net.bias.add_(0.3)
    save_policy(model, normalizer, out / FINAL_POLICY, out / FINAL_NORMALIZER, config)
    venv.close()
    artefact = load_artefact(artefact_path(out / FINAL_POLICY))
    env = gym.make(ENV_ID, **ENV_KWARGS)
    rows: list[np.ndarray] = []
    seed = 0
    while len(rows) < observations:
        obs, _ = env.reset(seed=seed)
        done = False
        while not done and len(rows) < observations:
            rows.append(obs)
            obs, _, term, trunc, _ = env.step(artefact.deterministic_action(obs))
            done = term or trunc
        seed += 1
    env.close()
    return PolicyRun(out, np.array(rows, dtype=np.float32))


def copy_run(run: PolicyRun, dest: Path) -> Path:
    shutil.copytree(run.run_dir, dest)
    return dest


class WritesMarker:
    """Unpickling this creates the marker file: what a malicious pickle could do instead."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return open, (str(self.marker), "w")


def malicious_pickle(marker: Path) -> bytes:
    return pickle.dumps(WritesMarker(marker))
