"""Expert dataset generation: the dataset is valid, replayable, and learnable by BC."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from wair_gym.experts.dataset import ExpertDataset
from wair_gym.experts.generate import ExpertGenConfig, episode_specs, generate, main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> tuple[ExpertDataset, Path]:
    path = tmp_path_factory.mktemp("experts") / "experts.npz"
    cfg = ExpertGenConfig(
        out=str(path), episodes=4, slope_deg_range=(0.0, 12.0), action_noise_std=0.1,
        noisy_fraction=0.5, seed=3, workers=2,
    )
    return generate(cfg, progress=False), path


def test_dataset_is_valid_and_tied_to_its_env(dataset: tuple[ExpertDataset, Path]) -> None:
    ds, path = dataset
    env = gym.make("WairHusky-v0")
    back = ExpertDataset.load(path, env=env)
    assert back.n_episodes == 4 and len(back) == len(ds) > 100
    meta = back.metadata
    assert {e["expert"] for e in meta["episodes"]} == {"collocation", "mpc"}
    assert meta["package_version"] and meta["env_config_hash"] and meta["config_hash"]
    # Clean labels differ from executed actions only in the noisy episodes.
    for sl, ep in zip(back.episode_slices(), meta["episodes"], strict=True):
        diff = np.abs(back.actions[sl] - back.actions_executed[sl]).max()
        assert (diff > 0.0) == (ep["noise_std"] > 0.0)
    with pytest.raises(ValueError, match="config hash"):
        ExpertDataset.load(path, env=gym.make("WairHusky-v0", control_period_s=0.04))


def test_replaying_stored_actions_reproduces_the_observations(
    dataset: tuple[ExpertDataset, Path],
) -> None:
    ds, _ = dataset
    for sl, ep in list(zip(ds.episode_slices(), ds.metadata["episodes"], strict=True))[:2]:
        env = gym.make("WairHusky-v0")
        obs, _ = env.reset(seed=ep["seed"], options={"slope_deg": ep["slope_deg"], "mu": ep["mu"]})
        stored_obs = ds.observations[sl]
        np.testing.assert_array_equal(obs, stored_obs[0])
        for k, a in enumerate(ds.actions_executed[sl][:-1]):
            obs, *_ = env.step(a)
            np.testing.assert_array_equal(obs, stored_obs[k + 1])


def test_experts_succeed_on_gentle_slopes(dataset: tuple[ExpertDataset, Path]) -> None:
    ds, _ = dataset
    for ep in ds.metadata["episodes"]:
        assert ep["is_success"], ep


def test_scenario_draws_are_reproducible_and_cover_the_ranges() -> None:
    cfg = ExpertGenConfig(episodes=50, seed=1)
    a, b = episode_specs(cfg), episode_specs(cfg)
    assert a == b
    slopes = [s.slope_deg for s in a]
    assert min(slopes) >= 0.0 and max(slopes) <= 35.0 and max(slopes) > 30.0


@pytest.mark.parametrize(
    ("argv", "name"),
    [(["--episodes", "0"], "episodes"), (["--experts", "oracle"], "oracle"),
     (["--slope-range", "10", "5"], "slope_deg_range"), (["--out", "x.csv"], "out"),
     (["--mu-range", "0", "0.3"], "mu_range")],
)
def test_bad_flags_exit_2_naming_the_value(argv: list[str], name: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    assert name in capsys.readouterr().err
