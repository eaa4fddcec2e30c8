"""Each reward term fires when it should and stays at zero otherwise (pure functions)."""

from __future__ import annotations

import numpy as np
import pytest

from wair_gym.envs.rewards import (
    REWARD_TERMS,
    RewardParams,
    RewardWeights,
    fall_term,
    foot_slip_term,
    friction_cone_term,
    normal_force_term,
    posture_term,
    progress_term,
    thrust_effort_term,
)

DT = 0.02
BOTH = np.array([True, False, False, True])


def test_progress_sign_follows_the_motion() -> None:
    assert progress_term(0.10, 0.13) == pytest.approx(0.03)
    assert progress_term(0.10, 0.10) == 0.0
    assert progress_term(0.10, 0.05) == pytest.approx(-0.05)


def test_posture_fires_only_off_reference() -> None:
    assert posture_term(0.0, 0.0, DT) == 0.0
    assert posture_term(0.1, 0.0, DT) == pytest.approx(0.01 * DT)
    assert posture_term(0.0, -0.2, DT) == pytest.approx(0.04 * DT)


def test_friction_cone_fires_above_the_margin_for_stance_feet_only() -> None:
    mu = 0.35
    inside = np.array([0.2, 0.34, 0.34, 0.2])  # utilisation 0.57 on stance feet
    assert friction_cone_term(inside, BOTH, mu, 0.8, DT) == 0.0
    at_edge = np.array([mu, 0.0, 0.0, mu])
    assert friction_cone_term(at_edge, BOTH, mu, 0.8, DT) == pytest.approx(2.0 * DT)
    # Swing feet never count, however large their (meaningless) ratio.
    swing_only = np.array([0.0, 1.0, 1.0, 0.0])
    assert friction_cone_term(swing_only, BOTH, mu, 0.8, DT) == 0.0


def test_foot_slip_counts_stance_distance() -> None:
    assert foot_slip_term(np.zeros(4), BOTH, DT) == 0.0
    slip = np.array([0.5, 9.0, 9.0, 0.25])
    assert foot_slip_term(slip, BOTH, DT) == pytest.approx(0.75 * DT)


def test_normal_force_fires_below_f_min() -> None:
    assert normal_force_term(np.array([10.0, 0.0, 0.0, 5.0]), BOTH, 2.0, DT) == 0.0
    assert normal_force_term(np.array([1.0, 0.0, 0.0, 0.0]), BOTH, 2.0, DT) == pytest.approx(1.5 * DT)


def test_thrust_effort_is_the_papers_quadratic_cost() -> None:
    p = RewardParams(thrust_force_scale_N=10.0, thrust_moment_scale_Nm=2.0, w1=1.0, w2=3.0)
    assert thrust_effort_term(np.zeros(3), np.zeros(3), p, DT) == 0.0
    j = thrust_effort_term(np.array([10.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0]), p, DT)
    assert j == pytest.approx((0.5 * 1.0 + 0.5 * 3.0) * DT)


def test_fall_is_one_on_fall() -> None:
    assert fall_term(False) == 0.0 and fall_term(True) == 1.0


def test_weights_cover_every_term_and_refuse_typos() -> None:
    assert set(RewardWeights().as_dict()) == set(REWARD_TERMS)
    with pytest.raises(ValueError, match="progres"):
        RewardWeights.from_mapping({"progres": 1.0})
    assert RewardWeights.from_mapping({"fall": -3.0}).fall == -3.0
    # A fresh config every time: no shared mutable default.
    assert RewardWeights.from_mapping(None) is not RewardWeights.from_mapping(None)
