"""Env versions (-v0 / -v1 rewards) and the named tasks of domain randomisation."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import wair_gym
from wair_gym.envs.randomization import (
    ROBUST,
    TASKS,
    DomainRandomization,
)
from wair_gym.envs.rewards import REWARD_VERSIONS, RewardWeights
from wair_gym.envs.step_kernels import OBSERVATION, observation_noise_std


def _rollout(env_id: str, steps: int, **kwargs: object) -> list[dict]:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    infos = []
    for _ in range(steps):
        _, reward, term, trunc, info = env.step(rng.uniform(-0.3, 0.6, env.action_space.shape))
        infos.append({**info, "reward": reward})
        if term or trunc:
            break
    env.close()
    return infos


def test_every_v0_id_has_a_v1_twin_that_differs_only_in_the_reward_version() -> None:
    for env_id, kwargs in wair_gym.ENV_IDS.items():
        if env_id.endswith("-v0"):
            twin = wair_gym.ENV_IDS[env_id.replace("-v0", "-v1")]
            assert twin == {**kwargs, "reward_version": "v1"}


def test_v1_differs_from_v0_only_in_the_thrust_effort_weight() -> None:
    v0, v1 = REWARD_VERSIONS["v0"], REWARD_VERSIONS["v1"]
    differing = [f.name for f in dataclasses.fields(RewardWeights)
                 if getattr(v0, f.name) != getattr(v1, f.name)]
    assert differing == ["thrust_effort"]
    assert v0.weighted == v1.weighted
    # Same seed and actions: the same motion; every term equal except effort, scaled by the
    # ratio of the weights, and the rewards still sum the terms.
    a, b = _rollout("WairHusky-v0", 60), _rollout("WairHusky-v1", 60)
    ratio = v1.thrust_effort / v0.thrust_effort
    assert len(a) == len(b) >= 20
    for ia, ib in zip(a, b, strict=True):
        np.testing.assert_array_equal(ia["thrust_wrench"], ib["thrust_wrench"])
        assert set(ia["reward_terms"]) == set(ib["reward_terms"]) == set(v0.weighted)
        for name in v0.weighted:
            expected = ia["reward_terms"][name] * (ratio if name == "thrust_effort" else 1.0)
            assert ib["reward_terms"][name] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        assert ib["reward"] == pytest.approx(sum(ib["reward_terms"].values()), abs=1e-12)
    assert sum(i["reward_terms"]["thrust_effort"] for i in b) < 0.0


def test_reward_weights_replace_entries_of_the_version() -> None:
    env = gym.make("WairHusky-v1", reward_weights={"progress": 3.0})
    w = env.unwrapped.weights
    assert w.progress == 3.0
    assert w.thrust_effort == REWARD_VERSIONS["v1"].thrust_effort
    env.close()
    with pytest.raises(ValueError, match="reward_version must be one of 'v0', 'v1', 'v2', 'v3'; got 'v9'"):
        gym.make("WairHusky-v0", reward_version="v9")


def test_named_tasks() -> None:
    assert DomainRandomization.from_mapping("robust") is ROBUST
    assert DomainRandomization.from_mapping("nominal") == DomainRandomization()
    with pytest.raises(ValueError, match="'windy' is not a task name; allowed: nominal, robust"):
        DomainRandomization.from_mapping("windy")
    # The ranges the issue names (friction the policy is not told, slopes, mass and gain).
    assert ROBUST.friction_mu == (0.25, 0.45) and ROBUST.slope_deg == (0.0, 35.0)
    assert ROBUST.body_mass_scale == (0.85, 1.15) and ROBUST.thrust_gain_scale == (0.85, 1.15)
    assert ROBUST.push_force_N == (10.0, 30.0) and ROBUST.observation_noise_scale > 0
    assert set(TASKS) == {"nominal", "robust", "robust3d"}
    # The 3-D task: the robust ranges on ramps turned 0-30 deg from the walk.
    assert TASKS["robust3d"] == dataclasses.replace(ROBUST, ramp_yaw_deg=(0.0, 30.0))


def test_robust_episodes_are_seeded_and_differ_between_seeds() -> None:
    env = gym.make("WairHusky-v1", domain_randomization="robust")
    base = env.unwrapped
    draws = []
    for seed in (1, 2, 1):
        obs, info = env.reset(seed=seed)
        draws.append((base.ramp.slope_deg, info["mu"], obs.copy()))
    assert draws[0][0] == draws[2][0] and draws[0][1] == draws[2][1]
    np.testing.assert_array_equal(draws[0][2], draws[2][2])
    assert draws[0][0] != draws[1][0] and draws[0][1] != draws[1][1]
    assert 0.25 <= draws[1][1] <= 0.45 and 0.0 <= draws[1][0] <= 35.0
    env.close()


def test_sensor_noise_has_the_stated_spread_on_sensed_entries_only() -> None:
    scale = 2.0
    noisy = gym.make("WairHusky-v0", domain_randomization={"observation_noise_scale": scale})
    exact = gym.make("WairHusky-v0")
    diffs = []
    for seed in range(300):
        o_noisy, _ = noisy.reset(seed=seed)
        o_exact, _ = exact.reset(seed=seed)  # the same state: noise is drawn after the reset noise
        diffs.append(o_noisy.astype(np.float64) - o_exact)
    d = np.array(diffs)
    std = observation_noise_std(noisy.action_space.shape[0], scale)
    sensed = std > 0
    assert sensed[:33].all() and not sensed[33:].any()
    np.testing.assert_array_equal(d[:, ~sensed], 0.0)
    # 300 samples: the sample std of a Gaussian is within 15 % of the true one (about 3.5
    # standard errors); gravity's entries near +-1 are clipped, so those are checked apart.
    free = sensed.copy()
    free[0:3] = False
    np.testing.assert_allclose(d[:, free].std(axis=0), std[free], rtol=0.15)
    np.testing.assert_allclose(np.abs(d[:, free].mean(axis=0)), 0.0, atol=4 * std[free].max() / np.sqrt(300))
    assert OBSERVATION[3].name == "joint_position_rad"
    assert OBSERVATION[3].noise_std * scale == pytest.approx(std[9])
    noisy.close()
    exact.close()


def test_sensor_noise_continues_every_step_and_stays_in_bounds() -> None:
    env = gym.make("WairHusky-v0", domain_randomization={"observation_noise_scale": 10.0})
    obs, _ = env.reset(seed=0)
    space = env.observation_space
    for _ in range(20):
        obs, *_ = env.step(np.zeros(env.action_space.shape))
        assert space.contains(obs)
    env.close()


def test_noise_scale_is_checked() -> None:
    with pytest.raises(ValueError, match="observation_noise_scale"):
        DomainRandomization(observation_noise_scale=-1.0)
