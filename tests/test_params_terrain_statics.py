"""Parameter set, ramp geometry and slope statics, checked against first principles."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.core.statics import friction_shortfall_N, holds_without_thrust, minimum_static_thrust
from wair_gym.core.terrain import RampConfig


def test_published_numbers_are_the_defaults() -> None:
    p = HuskyParams()
    assert p.body_mass_kg == 4.4
    assert 2 * p.hip_x_m == pytest.approx(0.3949)
    assert p.femur_length_m == 0.158 and p.tibia_length_m == 0.333
    # Legs are light: the body carries most of the mass.
    assert p.body_mass_kg / p.total_mass_kg > 0.75
    # Default thrust-to-weight about 1.
    assert p.max_total_thrust_N == pytest.approx(p.total_mass_kg * GRAVITY_MPS2)


def test_leg_reach_follows_from_the_knee_limits() -> None:
    p = HuskyParams()
    a, b = p.femur_length_m, p.tibia_length_m
    k = math.radians(p.knee_range_deg[0])
    # Law of cosines with the knee at its least bend.
    assert p.max_leg_length_m == pytest.approx(math.sqrt(a * a + b * b + 2 * a * b * math.cos(k)))
    assert p.min_leg_length_m < p.nominal_leg_length_m < p.max_leg_length_m < a + b


def test_params_round_trip_through_json() -> None:
    p = HuskyParams(thrust_to_weight=1.5)
    q = HuskyParams.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q == p


@pytest.mark.parametrize(
    ("field", "value"),
    [("body_mass_kg", 0.0), ("body_mass_kg", -1.0), ("thrust_to_weight", 0.0),
     ("femur_length_m", -0.1), ("edf_time_constant_s", 0.0), ("nominal_leg_length_m", 0.6)],
)
def test_bad_params_are_refused_with_the_name(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        HuskyParams(**{field: value})


def test_unknown_param_field_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown HuskyParams fields"):
        HuskyParams.from_dict({"body_mass": 3.0})


@pytest.mark.parametrize(
    ("field", "value"),
    [("slope_deg", 85.0), ("slope_deg", 90.0), ("slope_deg", 120.0), ("slope_deg", -5.0),
     ("mu", 0.0), ("mu", -0.2), ("mu", 5.0),
     ("slope_length_m", 0.0), ("mu", float("nan"))],
)
def test_bad_ramp_is_refused_with_the_name(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        RampConfig(**{field: value})


def test_ramp_geometry_is_consistent() -> None:
    r = RampConfig(slope_deg=30.0, slope_start_m=1.0, slope_length_m=3.0)
    assert r.height_m(0.5) == 0.0
    assert r.height_m(1.0 + math.sqrt(3.0)) == pytest.approx(1.0)  # 2 m along a 30 deg slope
    assert r.surface_point(2.0) == pytest.approx([1.0 + math.sqrt(3.0), 0.0, 1.0])
    for s in (-0.5, 0.0, 1.3, 2.9):
        p = r.surface_point(s)
        assert r.height_m(p[0]) == pytest.approx(p[2])
        assert r.path_length_m(p[0]) == pytest.approx(s)
    assert r.slope_tangent @ r.slope_normal == pytest.approx(0.0)
    assert r.distance_along_slope_m(r.surface_point(1.7)) == pytest.approx(1.7)


def test_surface_points_lie_on_the_flat_the_incline_and_the_plateau() -> None:
    # Many path lengths at once (the gait's foothold grid): each row is surface_point's.
    r = RampConfig(slope_deg=25.0, slope_start_m=0.5, slope_length_m=2.0)
    s = np.linspace(-2.5, 3.5, 61)
    points = r.surface_points(s)
    assert points.shape == (61, 3) and not points[:, 1].any()
    np.testing.assert_allclose(points[:, 2], r.height_m(points[:, 0]), atol=1e-12)
    np.testing.assert_allclose([r.path_length_m(x) for x in points[:, 0]], s, atol=1e-12)
    for k in (0, 20, 30, 45, 60):  # flat, foot, incline, plateau, far plateau
        assert np.array_equal(points[k], r.surface_point(float(s[k])))


def test_minimum_thrust_matches_the_parameters_page() -> None:
    # 0.186 m g at 30 deg, mu 0.35, along (1, mu) in slope axes.
    m = 5.0
    t = minimum_static_thrust(m, 30.0, 0.35)
    assert t.norm_N / (m * GRAVITY_MPS2) == pytest.approx(0.186, abs=5e-4)
    assert t.into_slope_N / t.parallel_N == pytest.approx(0.35)
    assert np.linalg.norm(t.world_N) == pytest.approx(t.norm_N)


def test_minimum_thrust_is_the_smallest_that_balances_the_cone() -> None:
    # Brute force: over thrust directions in the slope plane, the smallest norm meeting
    # a + mu b >= shortfall is the analytic one.
    m, alpha, mu = 4.0, 35.0, 0.3
    short = friction_shortfall_N(m, alpha, mu)
    angles = np.linspace(-math.pi / 2, math.pi / 2, 20001)
    coef = np.cos(angles) + mu * np.sin(angles)
    norms = np.where(coef > 0, short / np.where(coef > 0, coef, 1.0), np.inf)
    t = minimum_static_thrust(m, alpha, mu)
    assert norms.min() == pytest.approx(t.norm_N, rel=1e-6)
    best = angles[np.argmin(norms)]
    assert math.tan(best) == pytest.approx(mu, rel=1e-3)


def test_friction_alone_holds_below_arctan_mu() -> None:
    assert holds_without_thrust(15.0, 0.35)
    assert holds_without_thrust(math.degrees(math.atan(0.35)) - 1e-6, 0.35)
    assert not holds_without_thrust(25.0, 0.35)
    assert minimum_static_thrust(5.0, 15.0, 0.35).norm_N == 0.0


def test_the_env_the_commands_and_env_kwargs_share_one_rule_per_quantity() -> None:
    """gym.make, a command's --slope-deg and a command's --env-kwargs refuse the same values
    with the same message."""
    import gymnasium as gym

    from wair_gym.core.quantities import mu_rule, slope_deg_rule

    for name, value, rule in (("slope_deg", 85.0, slope_deg_rule), ("mu", 5.0, mu_rule)):
        with pytest.raises(ValueError) as by_rule:
            rule(name, value)
        with pytest.raises(ValueError) as by_env:
            gym.make("WairHusky-v1", **{name: value})
        assert str(by_env.value) == str(by_rule.value) == (
            f"{name} must be in {'[0, 80]' if name == 'slope_deg' else '(0, 2]'}, got {value!r}"
        )
