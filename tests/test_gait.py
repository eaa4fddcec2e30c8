"""The shared trot gait: schedule, footholds, swing curves and the body reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wair_gym.core.params import TROT_PAIRS, HuskyParams
from wair_gym.core.rotations import rot_y
from wair_gym.core.terrain import RampConfig
from wair_gym.gait.schedule import TrotConfig, TrotGait


@pytest.fixture(scope="module")
def gait() -> TrotGait:
    return TrotGait(HuskyParams(), RampConfig(slope_deg=30.0, mu=0.35), TrotConfig())


def test_trot_schedule_has_one_diagonal_pair_in_stance(gait: TrotGait) -> None:
    for t in np.linspace(0.0, 6.0, 601):
        s = gait.stance(t)
        assert s.sum() == 2
        pair = tuple(int(i) for i in np.flatnonzero(s))
        assert pair in {tuple(sorted(p)) for p in TROT_PAIRS}
    assert gait.stance(0.0)[0] and gait.stance(0.0)[3]  # (FR, HL) first
    assert gait.stance(0.3)[1] and gait.stance(0.3)[2]


def test_stance_interval_agrees_with_schedule(gait: TrotGait) -> None:
    for t in np.linspace(0.01, 5.99, 97):
        for leg in range(4):
            in_stance, start, end = gait.stance_interval(leg, t)
            assert in_stance == bool(gait.stance(t)[leg])
            assert start <= t < end
            assert end - start == pytest.approx(gait.config.stance_duration_s)


def test_footholds_lie_on_the_ground(gait: TrotGait) -> None:
    for leg in range(4):
        f = gait.footholds(leg)
        np.testing.assert_allclose(f[:, 2], gait.ramp.height_m(f[:, 0]), atol=1e-12)


def test_stance_feet_stay_on_their_foothold(gait: TrotGait) -> None:
    plan = gait.plan(np.arange(0.0, 6.0, 0.01))
    for leg in range(4):
        for k in range(1, plan.times_s.size):
            if plan.stance[k, leg] and plan.stance[k - 1, leg]:
                np.testing.assert_allclose(plan.foot_pos_m[k, leg], plan.foot_pos_m[k - 1, leg])
    footholds = [set(map(tuple, gait.footholds(leg).round(9))) for leg in range(4)]
    for k in range(plan.times_s.size):
        for leg in np.flatnonzero(plan.stance[k]):
            assert tuple(plan.foot_pos_m[k, leg].round(9)) in footholds[leg]


def test_swing_curve_ends_apex_and_zero_end_velocity(gait: TrotGait) -> None:
    p0 = np.array([0.0, 0.1, 0.0])
    p1 = np.array([0.2, 0.1, 0.0])
    np.testing.assert_allclose(gait.swing_point(p0, p1, 0.0), p0)
    np.testing.assert_allclose(gait.swing_point(p0, p1, 1.0), p1)
    apex = gait.swing_point(p0, p1, 0.5)
    assert apex[2] == pytest.approx(gait.config.swing_height_m, rel=1e-9)
    du = 1e-6
    v0 = (gait.swing_point(p0, p1, du) - p0) / du
    v1 = (p1 - gait.swing_point(p0, p1, 1.0 - du)) / du
    v_mid = (gait.swing_point(p0, p1, 0.5 + du) - gait.swing_point(p0, p1, 0.5)) / du
    assert np.linalg.norm(v0) < 1e-4 * np.linalg.norm(v_mid)
    assert np.linalg.norm(v1) < 1e-4 * np.linalg.norm(v_mid)


def test_body_reference_parallel_to_ground_at_body_height(gait: TrotGait) -> None:
    h = gait.body_height_m
    ref = gait.body_reference(0.0)  # well before the incline
    assert ref.pitch_rad == pytest.approx(0.0)
    assert ref.centre_m[2] == pytest.approx(h)
    ref = gait.body_reference(5.0)  # well up the incline
    a = math.radians(gait.ramp.slope_deg)
    assert ref.pitch_rad == pytest.approx(-a)
    foot_of_slope = np.array([gait.ramp.slope_start_m, 0.0, 0.0])
    height_along_normal = (ref.centre_m - foot_of_slope) @ gait.ramp.slope_normal
    # Lowered so that a leg leaning by stance_lean * alpha from the normal keeps its flat length.
    leg = h - gait.params.foot_radius_m
    lean = gait.config.stance_lean * a
    assert height_along_normal == pytest.approx(h - leg * (1.0 - math.cos(lean)), abs=1e-3)
    # Body x axis is parallel to the incline: R_y(pitch) maps x to the slope tangent.
    np.testing.assert_allclose(rot_y(ref.pitch_rad)[:, 0], gait.ramp.slope_tangent, atol=1e-9)


def test_body_reference_moves_at_constant_speed_and_is_consistent(gait: TrotGait) -> None:
    dt = 1e-3
    for t in np.linspace(0.0, 5.9, 60):
        ref = gait.body_reference(t)
        assert np.linalg.norm(ref.vel_mps) == pytest.approx(gait.config.speed_mps, rel=2e-3)
        nxt = gait.body_reference(t + dt)
        np.testing.assert_allclose((nxt.centre_m - ref.centre_m) / dt, ref.vel_mps, atol=5e-3)
        assert (nxt.pitch_rad - ref.pitch_rad) / dt == pytest.approx(ref.pitch_rate_radps, abs=5e-3)


def test_velocity_heuristic_moves_footholds_with_speed(gait: TrotGait) -> None:
    s_hip = 0.3
    slow = gait.select_foothold(0, 1.0, s_hip, 0.2)
    fast = gait.select_foothold(0, 1.0, s_hip, 0.8)
    assert fast[0] > slow[0]
    # Nominal case: half the stance travel ahead of the hip, to the nearest predefined foothold.
    nominal = gait.select_foothold(0, 1.0, s_hip, gait.config.speed_mps)
    expected = s_hip + 0.5 * gait.config.speed_mps * gait.config.stance_duration_s
    s_nominal = gait.ramp.path_length_m(nominal[0])
    assert abs(s_nominal - expected) <= 0.5 * gait.config.foothold_spacing_m + 1e-12


def test_headline_plan_keeps_stance_legs_in_reach(gait: TrotGait) -> None:
    p = gait.params
    plan = gait.plan(np.linspace(0.0, 6.0, 241))
    hips = p.sagittal_hip_positions_m()
    for k in range(plan.times_s.size):
        r = rot_y(plan.pitch_rad[k])
        for leg in np.flatnonzero(plan.stance[k]):
            foot_centre = plan.foot_pos_m[k, leg] + p.foot_radius_m * plan.foot_normal[k, leg]
            d = np.linalg.norm(foot_centre - (plan.centre_m[k] + r @ hips[leg]))
            assert p.min_leg_length_m < d < p.max_leg_length_m


@pytest.mark.parametrize(
    ("field", "value"),
    [("speed_mps", -0.1), ("cycle_period_s", 0.0), ("foothold_spacing_m", 0.0),
     ("swing_height_m", -0.01), ("duration_s", 0.0)],
)
def test_bad_config_is_refused(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        TrotConfig(**{field: value})
