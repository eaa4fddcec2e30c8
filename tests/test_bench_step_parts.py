"""benchmarks/bench_step_parts.py measures the env's own steps: its compiled calls driven without
the env's Python replay the env's episodes exactly, and timing the calls inside a step leaves
the env as it was."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import wair_gym  # noqa: F401
from tests._scripts import load_script


@pytest.fixture(scope="module")
def parts():
    return load_script("benchmarks/bench_step_parts.py")


@pytest.fixture(scope="module")
def recorded(parts):
    env = gym.make("WairHusky-v0", slope_deg=parts.SLOPE_DEG)
    episodes = parts._record(env, 150, first_seed=100)
    yield env, episodes
    env.close()


def test_the_compiled_calls_alone_replay_the_envs_episodes(parts, recorded) -> None:
    env, episodes = recorded
    us, worst = parts.compiled_alone(env, episodes)
    assert worst == 0.0
    assert us > 0.0


def test_the_split_times_the_envs_own_steps_and_restores_its_methods(parts, recorded) -> None:
    env, episodes = recorded
    batch = env.unwrapped._batch
    step_us, compiled_us, rewards_us = parts.split_step(env, episodes)
    assert rewards_us > 0.0 and compiled_us > 0.0 and compiled_us + rewards_us < step_us
    assert "run" not in vars(batch) and "finish" not in vars(batch)
    # The env steps as before: the same episode again from the same seed.
    _, worst = parts._time_env(env, episodes)
    assert worst == 0.0


def test_python_alone_leaves_the_compiled_calls_in_place(parts, recorded) -> None:
    env, episodes = recorded
    batch = env.unwrapped._batch
    assert parts.python_alone(env, 20) > 0.0
    assert parts.python_alone(env, 20, physics_between=True) > 0.0
    assert "run" not in vars(batch) and "finish" not in vars(batch)
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert np.isfinite(obs).all()
    _, worst = parts._time_env(env, episodes)
    assert worst == 0.0
