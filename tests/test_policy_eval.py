"""Policy episodes in the vector env are the baselines' episodes, with the same metrics."""

from __future__ import annotations

import numpy as np
import pytest

from wair_gym.controllers.base import NoThrustController
from wair_gym.evaluation.metrics import METRIC_NAMES, BatchEpisodeMetrics
from wair_gym.evaluation.policy_eval import run_policies_episodes, run_policy_episodes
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


def test_policies_in_one_vector_env_have_the_episodes_each_has_alone(policy_run) -> None:  # type: ignore[no-untyped-def]
    """Two trained policies (the tiny run's last checkpoint and its re-scaled final policy),
    loaded from their safe artefacts, each in its block of one vector env: per episode, the
    metrics of the sequential evaluation (one gym.make env, one episode after another)."""
    from wair_gym.controllers.policy import PolicyController

    kwargs = {"slope_deg": 20.0, "mu": 0.5, "domain_randomization": "robust"}
    controllers = [PolicyController(policy_run.run_dir, which) for which in ("latest", "final")]
    batched = run_policies_episodes(
        [c.artefact.deterministic_action for c in controllers], "WairHusky-v1", kwargs, 3, seed=21,
    )
    assert [len(rows) for rows in batched] == [3, 3]
    for controller, rows in zip(controllers, batched, strict=True):
        alone = run_episodes(controller, "WairHusky-v1", kwargs, 3, seed=21, progress=False)
        for a, b in zip(alone.episodes, rows, strict=True):
            assert set(b) == set(a)
            for name in ("success_rate", "falls"):
                assert b[name] == a[name], name
            for name in a:
                # The policy's float32 matrix products over a block of 3 rows and over 1 row
                # round apart (measured: at most 2.3e-6 relative, after an episode of contacts).
                assert b[name] == pytest.approx(a[name], rel=1e-5, abs=1e-9), name
    # The two policies fly differently, so a block given the other policy's actions would fail.
    assert batched[0][0]["thrust_energy"] != pytest.approx(batched[1][0]["thrust_energy"], rel=1e-3)


def test_a_vector_env_that_resets_robots_itself_is_refused() -> None:
    import gymnasium as gym

    venv = gym.make_vec("WairHusky-v1", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep")
    try:
        with pytest.raises(ValueError, match="autoreset_mode 'Disabled'"):
            run_policy_episodes(lambda obs: np.zeros((len(obs), 3), np.float32), "WairHusky-v1",
                                None, 2, seed=0, venv=venv)
        with pytest.raises(ValueError, match="venv has 2 robots, 1 episodes x 3 policies"):
            run_policies_episodes([lambda obs: obs[:, :3]] * 3, "WairHusky-v1", None, 1, seed=0,
                                  venv=venv)
    finally:
        venv.close()
