"""Expert datasets: atomic save, schema checks, matching to the environment."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from wair_gym.experts.dataset import ExpertDataset, dataset_metadata


def _dataset(env: gym.Env, episodes: int = 4, steps: int = 10) -> ExpertDataset:
    rng = np.random.default_rng(0)
    n = episodes * steps
    obs_dim = env.observation_space.shape[0]
    act_dim = env.action_space.shape[0]
    starts = np.zeros(n, dtype=bool)
    starts[::steps] = True
    return ExpertDataset(
        rng.normal(size=(n, obs_dim)).astype(np.float32),
        rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32),
        rng.normal(size=n).astype(np.float32),
        starts,
        dataset_metadata(env, experts=["test"]),
    )


def test_round_trip_and_env_check(tmp_path: Path) -> None:
    env = gym.make("Pendulum-v1")
    ds = _dataset(env)
    path = ds.save(tmp_path / "d.npz")
    back = ExpertDataset.load(path, env=env)
    np.testing.assert_array_equal(back.observations, ds.observations)
    np.testing.assert_array_equal(back.episode_starts, ds.episode_starts)
    assert back.metadata["experts"] == ["test"]
    assert len(back.episode_slices()) == 4
    assert not list(tmp_path.glob(".d.npz*"))  # no temporary left behind


def test_split_is_by_episode(tmp_path: Path) -> None:
    ds = _dataset(gym.make("Pendulum-v1"), episodes=5)
    train, val = ds.split(0.4, seed=0)
    assert train.n_episodes + val.n_episodes == 5 and val.n_episodes == 2
    assert len(train) + len(val) == len(ds)


def test_mismatched_environment_is_refused(tmp_path: Path) -> None:
    ds = _dataset(gym.make("Pendulum-v1"))
    path = ds.save(tmp_path / "d.npz")
    with pytest.raises(ValueError, match="config hash"):
        ExpertDataset.load(path, env=gym.make("Pendulum-v1", g=3.0))
    with pytest.raises(ValueError, match="shape"):
        ExpertDataset.load(path, env=gym.make("MountainCarContinuous-v0"))


def test_truncated_file_is_a_clear_error(tmp_path: Path) -> None:
    path = _dataset(gym.make("Pendulum-v1")).save(tmp_path / "d.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated or corrupt"):
        ExpertDataset.load(path)


def test_bad_contents_are_refused() -> None:
    env = gym.make("Pendulum-v1")
    ds = _dataset(env)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        ExpertDataset(ds.observations, ds.actions * 3, ds.rewards, ds.episode_starts)
    bad = ds.observations.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ExpertDataset(bad, ds.actions, ds.rewards, ds.episode_starts)
    with pytest.raises(ValueError, match="rows"):
        ExpertDataset(ds.observations, ds.actions[:-1], ds.rewards, ds.episode_starts)
