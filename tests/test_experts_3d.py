"""Expert data and cloning on the 3-D environment: the 6-D wrench labels replay exactly and BC
learns them."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from wair_gym.experts.dataset import ExpertDataset
from wair_gym.experts.generate import ExpertGenConfig, generate

ENV_ID = "WairHusky3D-v1"

pytestmark = pytest.mark.slow  # two 3-D plans and a cloning run: over 20 s on 2 cores


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[ExpertDataset, Path]:
    path = tmp_path_factory.mktemp("experts3d") / "experts.npz"
    # Slopes the 3-D trot climbs with friction to spare: the plans' roll and yaw moments are
    # then the labels' lateral content.
    cfg = ExpertGenConfig(
        out=str(path), env_id=ENV_ID, episodes=2, experts=("collocation",),
        slope_deg_range=(8.0, 12.0), mu_range=(0.6, 0.7), action_noise_std=0.05,
        noisy_fraction=0.5, seed=1, workers=1,
    )
    return generate(cfg, progress=False), path


def test_3d_dataset_holds_6d_wrenches_and_replays(dataset: tuple[ExpertDataset, Path]) -> None:
    _, path = dataset
    env = gym.make(ENV_ID)
    back = ExpertDataset.load(path, env=env)
    assert back.actions.shape[1] == 6 == env.action_space.shape[0]
    # The 3-D plan's lateral force and roll and yaw moments are in the labels.
    assert np.abs(back.actions[:, [1, 3, 5]]).max() > 0.0
    for ep in back.metadata["episodes"]:
        assert ep["is_success"], ep
    for sl, ep in zip(back.episode_slices(), back.metadata["episodes"], strict=True):
        env = gym.make(ENV_ID)
        obs, _ = env.reset(seed=ep["seed"], options={"slope_deg": ep["slope_deg"], "mu": ep["mu"]})
        np.testing.assert_array_equal(obs, back.observations[sl][0])
        for k, a in enumerate(back.actions_executed[sl][:-1]):
            obs, *_ = env.step(a)
            np.testing.assert_array_equal(obs, back.observations[sl][k + 1])


def test_cloning_on_3d_experts(dataset: tuple[ExpertDataset, Path], tmp_path: Path) -> None:
    from wair_gym.cli.train import main as train_main

    _, path = dataset
    out = tmp_path / "run"
    rc = train_main([
        "--env", ENV_ID, "--experts", str(path), "--out", str(out), "--seed", "0",
        "--bc-epochs", "60", "--ppo-timesteps", "0", "--bc-eval-episodes", "0",
        "--ppo-eval-episodes", "0", "--ppo-reference-controllers", "--quiet",
    ])
    assert rc == 0
    bc = json.loads((out / "train_summary.json").read_text())["bc"]
    assert bc["final_val_action_mse"] < 0.5 * bc["mean_action_val_mse"], bc
