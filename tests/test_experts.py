"""Expert dataset generation: the dataset is valid, replayable, and learnable by BC."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from wair_gym.cli.experts import main
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.experts.generate import ExpertGenConfig, episode_specs, generate


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[ExpertDataset, Path]:
    path = tmp_path_factory.mktemp("experts") / "experts.npz"
    # Slopes steeper than friction allows (tan 20 deg = 0.36 > mu): the experts must thrust,
    # so their actions carry information for the cloning check.
    cfg = ExpertGenConfig(
        out=str(path), episodes=6, slope_deg_range=(20.0, 32.0), mu_range=(0.30, 0.40),
        action_noise_std=0.05, noisy_fraction=0.5, seed=3, workers=2,
    )
    return generate(cfg, progress=False), path


def test_dataset_is_valid_and_tied_to_its_env(dataset: tuple[ExpertDataset, Path]) -> None:
    ds, path = dataset
    env = gym.make("WairHusky-v1")
    back = ExpertDataset.load(path, env=env)
    assert back.n_episodes == 6 and len(back) == len(ds) > 100
    meta = back.metadata
    assert {e["expert"] for e in meta["episodes"]} == {"collocation", "mpc"}
    assert meta["package_version"] and meta["env_config_hash"] and meta["config_hash"]
    # Clean labels differ from executed actions only in the noisy episodes.
    for sl, ep in zip(back.episode_slices(), meta["episodes"], strict=True):
        diff = np.abs(back.actions[sl] - back.actions_executed[sl]).max()
        assert (diff > 0.0) == (ep["noise_std"] > 0.0)
    with pytest.raises(ValueError, match="config hash"):
        ExpertDataset.load(path, env=gym.make("WairHusky-v1", control_period_s=0.04))


def test_replaying_stored_actions_reproduces_the_observations(
    dataset: tuple[ExpertDataset, Path],
) -> None:
    ds, _ = dataset
    for sl, ep in list(zip(ds.episode_slices(), ds.metadata["episodes"], strict=True))[:2]:
        env = gym.make("WairHusky-v1")
        obs, _ = env.reset(seed=ep["seed"], options={"slope_deg": ep["slope_deg"], "mu": ep["mu"]})
        stored_obs = ds.observations[sl]
        np.testing.assert_array_equal(obs, stored_obs[0])
        for k, a in enumerate(ds.actions_executed[sl][:-1]):
            obs, *_ = env.step(a)
            np.testing.assert_array_equal(obs, stored_obs[k + 1])


def test_experts_climb_slopes_friction_cannot_hold(dataset: tuple[ExpertDataset, Path]) -> None:
    ds, _ = dataset
    for ep in ds.metadata["episodes"]:
        assert ep["is_success"], ep


def test_behaviour_cloning_reproduces_expert_actions(
    dataset: tuple[ExpertDataset, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from wair_gym.cli.train import main as train_main

    _, path = dataset
    out = tmp_path / "run"
    rc = train_main([
        "--env", "WairHusky-v1", "--experts", str(path), "--out", str(out), "--seed", "0",
        "--bc-epochs", "60", "--ppo-timesteps", "0", "--bc-eval-episodes", "0",
        # The cloned actions are the subject here, not their episodes against the references.
        "--ppo-eval-episodes", "0", "--ppo-reference-controllers", "--quiet",
    ])
    assert rc == 0
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["exploration"] is None  # no PPO steps: no noise to choose
    bc = summary["bc"]
    with capsys.disabled():
        print(f"\nBC held-out action MSE {bc['final_val_action_mse']:.2e}, mean-action baseline "
              f"{bc['mean_action_val_mse']:.2e}")
    # Held-out expert episodes: well below predicting the mean action, and within 5 % of the
    # action range RMS (under 3 N of thrust).
    assert bc["final_val_action_mse"] < 0.5 * bc["mean_action_val_mse"], bc
    assert bc["final_val_action_mse"] ** 0.5 < 0.05, bc


def test_scenario_draws_are_reproducible_and_cover_the_ranges() -> None:
    cfg = ExpertGenConfig(episodes=50, seed=1)
    a, b = episode_specs(cfg), episode_specs(cfg)
    assert a == b
    slopes = [s.slope_deg for s in a]
    assert min(slopes) >= 0.0 and max(slopes) <= 35.0 and max(slopes) > 30.0


@pytest.mark.parametrize(
    ("argv", "name"),
    [(["--episodes", "0"], "episodes"), (["--experts", "oracle"], "oracle"),
     (["--slope-range", "10", "5"], "--slope-deg-range"), (["--out", "x.csv"], "out"),
     (["--mu-range", "0", "0.3"], "--mu-range")],
)
def test_bad_flags_exit_2_naming_the_value(argv: list[str], name: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert name in capsys.readouterr().err
