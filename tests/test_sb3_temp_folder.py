"""No training path of the project leaves an ``SB3-<date and time>`` folder in the system temp
directory.

A stable-baselines3 model without a logger of its own gets SB3's default one when ``learn()``
starts, and that makes an empty folder in ``tempfile.gettempdir()`` every time, even though it
writes nothing: every run, test and benchmark left one behind. The models this project builds
(``build_ppo``) and loads (``load_model``) carry a silent logger instead, and a training run
gives its model the run's own. Here the temp directory is a fresh folder, and PPO from scratch
through ``train`` (fresh, then resumed from its checkpoint) and ``finetune`` of a built and of a
loaded model (without ``train``'s logger, as ``benchmarks/bench_vec.py`` calls it) must leave it
without such a folder.
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

import pytest

from wair_gym.runs.run_folder import load_model
from wair_gym.training.config import BCConfig, PPOConfig, TrainConfig
from wair_gym.training.envs import make_vec_env, running_normalizer
from wair_gym.training.pendulum_expert import PENDULUM_ID
from wair_gym.training.ppo import build_ppo, finetune, save_model
from wair_gym.training.run import train

ROLLOUT = 64

TINY_PPO = PPOConfig(
    total_timesteps=ROLLOUT,
    n_envs=1,
    n_steps=ROLLOUT,
    batch_size=ROLLOUT,
    n_epochs=1,
    net_arch=(8,),
    checkpoint_every_steps=ROLLOUT,
    eval_episodes=0,
    eval_every_steps=0,
    progress_every_steps=0,
    reference_controllers=(),
)
"""One update of an 8-unit MLP on Pendulum-v1: the least that runs ``learn()``."""


@pytest.fixture
def system_temp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty folder as the system temp directory: ``tempfile.gettempdir()``, which SB3's
    default logger asks, and ``TMPDIR`` for any child process."""
    folder = tmp_path / "system-temp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    monkeypatch.setenv("TMPDIR", str(folder))
    return folder


def sb3_folders(system_temp: Path) -> list[str]:
    """The ``SB3-*`` folders in the temp directory (still the test's)."""
    assert tempfile.gettempdir() == str(system_temp)
    return sorted(p.name for p in system_temp.glob("SB3-*"))


def _config(run_dir: Path, total_timesteps: int = ROLLOUT, resume: bool = False) -> TrainConfig:
    ppo = replace(TINY_PPO, total_timesteps=total_timesteps)
    return TrainConfig(
        env_id=PENDULUM_ID,
        experts_path=None,
        out_dir=str(run_dir),
        seed=0,
        bc=BCConfig(epochs=0),
        ppo=ppo,
        resume=resume,
    )


def test_a_training_run_and_its_resumption_leave_no_sb3_folder(
    system_temp: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    assert train(_config(run)).num_timesteps == ROLLOUT
    # Resumed from its checkpoint: the model is loaded from the zip, which keeps no logger.
    assert train(_config(run, 2 * ROLLOUT, resume=True)).num_timesteps == 2 * ROLLOUT
    assert sb3_folders(system_temp) == []


def test_finetune_of_a_built_or_a_loaded_model_leaves_no_sb3_folder(
    system_temp: Path, tmp_path: Path
) -> None:
    config = _config(tmp_path / "run")
    normalizer = running_normalizer(make_vec_env(PENDULUM_ID, {}, 1, "dummy"), 0.99)
    model = build_ppo(normalizer, config.ppo, seed=0)
    assert finetune(model, normalizer, config, tmp_path / "run") == ROLLOUT
    saved = save_model(model, tmp_path / "model.zip")
    loaded = load_model(saved, env=normalizer, device="cpu")
    longer = replace(config, ppo=replace(config.ppo, total_timesteps=2 * ROLLOUT))
    assert finetune(loaded, normalizer, longer, tmp_path / "run") == 2 * ROLLOUT
    normalizer.close()
    assert sb3_folders(system_temp) == []
