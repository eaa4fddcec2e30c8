"""Policy episodes in the vector env are the baselines' episodes, with the same metrics."""

from __future__ import annotations

import numpy as np
import pytest

from wair_gym.controllers.base import NoThrustController
from wair_gym.evaluation.metrics import METRIC_NAMES, BatchEpisodeMetrics
from wair_gym.evaluation.policy_eval import run_policy_episodes
from wair_gym.evaluation.runner import run_episodes


class _ConstantThrust(NoThrustController):
    """A fixed forward-and-down thrust (enough to walk episodes out on a gentle slope)."""

    name = "constant"

    def act(self, obs: np.ndarray, env) -> np.ndarray:  # type: ignore[no-untyped-def]
        a = np.zeros(env.action_space.shape, dtype=np.float32)
        a[0], a[1] = 0.15, -0.05
        return a


@pytest.mark.parametrize("env_kwargs", [
    {"slope_deg": 10.0, "mu": 0.6},
    {"slope_deg": 20.0, "mu": 0.4, "domain_randomization": "robust"},
])
def test_vector_episodes_equal_single_env_episodes(env_kwargs: dict) -> None:
    controller = _ConstantThrust()
    single = run_episodes(controller, "WairHusky-v1", env_kwargs, 3, seed=40, progress=False)
    action = np.zeros(3, dtype=np.float32)
    action[0], action[1] = 0.15, -0.05
    batched = run_policy_episodes(lambda obs: np.tile(action, (len(obs), 1)), "WairHusky-v1",
                                  env_kwargs, 3, seed=40)
    assert len(batched) == 3
    for a, b in zip(single.episodes, batched, strict=True):
        for name in METRIC_NAMES:
            assert b[name] == pytest.approx(a[name], rel=1e-12, abs=1e-12), name
        # The reward's terms add up to the return.
        terms = sum(v for k, v in b.items() if k.startswith("reward/"))
        assert b["return"] == pytest.approx(terms)


def test_batch_metrics_from_first_principles() -> None:
    m = BatchEpisodeMetrics(2, dt_s=0.5)
    m.reset(np.ones(2, bool), {"distance_along_slope_m": np.array([0.0, 1.0])})
    step = {
        "physics_error": np.array([False, False]),
        "distance_along_slope_m": np.array([0.2, 1.1]),
        "foot_slip_m": np.array([0.01, 0.0]),
        "stance_feet": np.array([[True, False, False, True], [False, False, False, False]]),
        "mu_eff": np.array([[0.34, 0.9, 0.0, 0.1], [0.0, 0.0, 0.0, 0.0]]),
        "normal_force_N": np.array([[6.0, 0.5, 0.0, 9.0], [0.0, 0.0, 0.0, 0.0]]),
        "mu": np.array([0.35, 0.35]),
        "thrust_wrench": np.array([[3.0, 0.0, 4.0, 9.0, 9.0, 9.0], [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]),
        "is_success": np.array([False, True]),
        "fell": np.array([False, False]),
        "reward_terms": {"progress": np.array([2.0, 1.0]), "_progress": np.ones(2, bool)},
        "thrust_saturated": np.array([True, False]),
        "edf_command_fraction": np.array([[0.2, 0.7, 0.1, 0.0], [0.3, 0.3, 0.3, 0.3]]),
    }
    m.update(step, np.array([True, True]))
    later = dict(step, thrust_saturated=np.array([False, True]),
                 edf_command_fraction=np.array([[0.5, 0.5, 0.5, 0.5], [1.0, 1.0, 1.0, 1.0]]))
    m.update(later, np.array([True, False]))
    s0, s1 = m.summary(0), m.summary(1)
    assert s0["thrust_energy"] == pytest.approx(2 * 25.0 * 0.5)  # |(3, 0, 4)|^2 dt, twice
    assert s1["thrust_energy"] == pytest.approx(0.5)
    assert s0["max_mu_eff"] == 0.34  # the swing foot's 0.9 does not count
    assert s0["min_normal_force_N"] == 6.0
    assert s0["cone_saturation_frac"] == pytest.approx(0.5)  # 0.34 > 0.95 * 0.35, 0.1 is not
    assert s1["success_rate"] == 1.0 and s0["success_rate"] == 0.0
    assert s0["return"] == 4.0 and s1["reward/progress"] == 1.0
    assert s1["min_normal_force_N"] == 0.0  # no stance foot seen: reported as 0
    assert s0["edf_peak_command_frac"] == 0.7  # the largest EDF of any step
    assert s1["edf_peak_command_frac"] == 0.3  # robot 1 did not take the second step
    assert s0["thrust_saturation_frac"] == 0.5 and s1["thrust_saturation_frac"] == 0.0


def test_a_reused_vector_env_gives_the_same_episodes_again() -> None:
    from wair_gym.evaluation.policy_eval import episodes_env

    kwargs = {"slope_deg": 20.0, "mu": 0.4, "domain_randomization": "robust"}
    rng = np.random.default_rng(0)
    bias = rng.uniform(-0.1, 0.2, 3).astype(np.float32)

    def policy(obs: np.ndarray) -> np.ndarray:
        return np.tile(bias, (len(obs), 1)) + 0.01 * obs[:, :3]

    fresh = run_policy_episodes(policy, "WairHusky-v1", kwargs, 3, seed=7)
    venv = episodes_env("WairHusky-v1", kwargs, 3)
    try:
        run_policy_episodes(policy, "WairHusky-v1", kwargs, 3, seed=99, venv=venv)  # other episodes first
        again = run_policy_episodes(policy, "WairHusky-v1", kwargs, 3, seed=7, venv=venv)
        with pytest.raises(ValueError, match="venv has 3 robots, 2 episodes"):
            run_policy_episodes(policy, "WairHusky-v1", kwargs, 2, seed=7, venv=venv)
    finally:
        venv.close()
    assert again == fresh
