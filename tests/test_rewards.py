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
    pairwise_sum,
    posture_term,
    progress_term,
    raw_terms_kernel,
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


def test_pairwise_sum_equals_numpys_sum() -> None:
    rng = np.random.default_rng(0)
    for n in [*range(0, 300), 1000, 4099]:
        a = rng.standard_normal(n) * 10.0 ** rng.integers(-6, 6, n)
        # Same grouping as NumPy's pairwise summation: equal to its round-off.
        tol = 1e-15 * float(np.sum(np.abs(a)))
        assert pairwise_sum(a, 0, n) == pytest.approx(float(np.sum(a)), rel=0.0, abs=tol)
    a = rng.standard_normal(50)
    assert pairwise_sum(a, 10, 20) == pytest.approx(float(np.sum(a[10:30])), rel=1e-15)


def test_terms_equal_their_numpy_formulas_on_random_inputs() -> None:
    rng = np.random.default_rng(1)
    p = RewardParams(thrust_force_scale_N=30.0, thrust_moment_scale_Nm=4.0, w1=0.7, w2=1.3)
    for _ in range(200):
        mu_eff = rng.uniform(0.0, 0.5, 4)
        fn = rng.uniform(-1.0, 12.0, 4)
        slip = rng.uniform(0.0, 0.3, 4)
        stance = rng.uniform(size=4) < 0.5
        mu, margin, f_min = rng.uniform(0.2, 0.6), rng.uniform(0.5, 0.95), rng.uniform(0.0, 8.0)
        f, m = rng.normal(0, 20, 3), rng.normal(0, 2, 3)
        excess = np.maximum(0.0, mu_eff / mu - margin) / (1.0 - margin)
        want_cone = np.sum(np.where(stance, excess**2, 0.0)) * DT
        assert friction_cone_term(mu_eff, stance, mu, margin, DT) == pytest.approx(want_cone,
                                                                                   rel=1e-14)
        assert foot_slip_term(slip, stance, DT) == pytest.approx(
            np.sum(np.where(stance, slip, 0.0)) * DT, rel=1e-14)
        short = np.maximum(0.0, f_min - fn) / f_min
        assert normal_force_term(fn, stance, f_min, DT) == pytest.approx(
            np.sum(np.where(stance, short, 0.0)) * DT, rel=1e-14)
        fs, ms = f / p.thrust_force_scale_N, m / p.thrust_moment_scale_Nm
        assert thrust_effort_term(f, m, p, DT) == pytest.approx(
            (0.5 * p.w1 * (fs @ fs) + 0.5 * p.w2 * (ms @ ms)) * DT, rel=1e-14)
        pe, roll = rng.normal(0, 0.3, 2)
        assert posture_term(pe, roll, DT) == pytest.approx((pe**2 + roll**2) * DT, rel=1e-14)
    # Arguments broadcast as the NumPy expressions did.
    assert foot_slip_term(np.array([0.5, 0.25]), True, DT) == pytest.approx(0.75 * DT)
    assert normal_force_term(np.array([0.0, 5.0]), True, 0.0, DT) == 0.0


def test_raw_terms_kernel_reports_every_term_in_order() -> None:
    rng = np.random.default_rng(2)
    p = RewardParams()
    mu_eff, slip, fn = rng.uniform(0, 0.4, 4), rng.uniform(0, 0.1, 4), rng.uniform(0, 9, 4)
    stance, plan = np.array([True, False, True, True]), np.array([True, False, False, True])
    wrench = rng.normal(0, 5, 6)
    raw = raw_terms_kernel(0.2, 0.23, 0.05, -0.02, mu_eff, slip, fn, stance, plan, True, wrench,
                           0.35, p.as_array(), DT)
    want = {
        "progress": progress_term(0.2, 0.23),
        "posture": posture_term(0.05, -0.02, DT),
        "friction_cone": friction_cone_term(mu_eff, stance, 0.35, p.cone_margin, DT),
        "foot_slip": foot_slip_term(slip, stance, DT),
        "normal_force": normal_force_term(fn, plan, p.f_min_N, DT),
        "thrust_effort": thrust_effort_term(wrench[:3], wrench[3:], p, DT),
        "fall": fall_term(True),
    }
    assert list(want) == list(REWARD_TERMS)
    np.testing.assert_array_equal(raw, [want[k] for k in REWARD_TERMS])
    w = RewardWeights(progress=3.0, fall=-7.0)
    np.testing.assert_array_equal(w.as_array(), [w.as_dict()[k] for k in REWARD_TERMS])
