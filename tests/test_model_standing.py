"""Standing still under PD, no thrust: flat ground, and slopes either side of tan(alpha) = mu.

Coulomb's law says a body at rest on slope alpha with friction mu holds if tan(alpha) <= mu, and
otherwise slides with acceleration g (sin(alpha) - mu cos(alpha)).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.core.statics import holds_without_thrust
from wair_gym.core.terrain import RampConfig
from wair_gym.envs.contacts import foot_contacts
from wair_gym.model.builder import build_model
from wair_gym.model.names import BODY_MODES, ModelIndex
from wair_gym.model.poses import hold_targets, place_standing, standing_body_pose

PARAMS = HuskyParams()
MU = 0.35
SLOPE_PATH_M = 1.0  # where on the incline the robot is put (feet all on the incline)


def _ramp(slope_deg: float) -> RampConfig:
    return RampConfig(slope_deg=slope_deg, mu=MU)


def _drift_along_slope(
    slope_deg: float, duration_s: float, body_mode: str
) -> tuple[np.ndarray, np.ndarray]:
    """Times and COM displacement along the slope (m, up positive) of the robot let go there."""
    ramp = _ramp(slope_deg)
    model = build_model(PARAMS, ramp, body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    place_standing(model, data, idx, PARAMS, ramp, SLOPE_PATH_M)
    start = ramp.distance_along_slope_m(data.subtree_com[idx.torso_body])
    times, disp = [], []
    for _ in range(round(duration_s / model.opt.timestep)):
        mujoco.mj_step(model, data)
        times.append(data.time)
        disp.append(ramp.distance_along_slope_m(data.subtree_com[idx.torso_body]) - start)
    return np.array(times), np.array(disp)


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_stands_on_flat_ground_for_5_s(body_mode: str) -> None:
    model = build_model(PARAMS, _ramp(30.0), body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
    mujoco.mj_forward(model, data)
    start = data.xpos[idx.torso_body].copy()
    feet = data.site_xpos[idx.foot_sites].copy()
    for _ in range(round(5.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.xpos[idx.torso_body] - start) < 0.01
    assert np.max(np.linalg.norm(data.site_xpos[idx.foot_sites] - feet, axis=1)) < 0.01


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_holds_on_15_deg_where_tan_alpha_is_below_mu(body_mode: str) -> None:
    assert holds_without_thrust(15.0, MU)  # tan 15 deg = 0.27 < 0.35
    _, disp = _drift_along_slope(15.0, 2.0, body_mode)
    assert np.max(np.abs(disp)) < 0.01
    # No creep: the last second moves less than a millimetre.
    assert abs(disp[-1] - disp[len(disp) // 2]) < 1e-3


@pytest.mark.parametrize("slope_deg", [25.0, 30.0])
@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_slides_where_tan_alpha_exceeds_mu_at_the_coulomb_rate(
    slope_deg: float, body_mode: str
) -> None:
    assert not holds_without_thrust(slope_deg, MU)
    times, disp = _drift_along_slope(slope_deg, 2.0, body_mode)
    assert disp[-1] < -0.05
    # Fit the sliding acceleration before the robot reaches the foot of the incline.
    a = math.radians(slope_deg)
    expected = -GRAVITY_MPS2 * (math.sin(a) - MU * math.cos(a))
    window = (times > 0.2) & (disp > -(SLOPE_PATH_M - 0.35))
    fitted = 2.0 * np.polyfit(times[window], disp[window], 2)[0]
    assert fitted == pytest.approx(expected, rel=0.05)


def test_hold_targets_put_the_standing_pose_in_static_equilibrium() -> None:
    """With the gravity-compensated targets every generalized force balances at the pose: the
    servo torques equal what gravity and the chosen ground forces need."""
    ramp = _ramp(15.0)
    model = build_model(PARAMS, ramp, "3d")
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    place_standing(model, data, idx, PARAMS, ramp, SLOPE_PATH_M)
    centre, pitch = standing_body_pose(PARAMS, ramp, SLOPE_PATH_M)
    np.testing.assert_allclose(data.xpos[idx.torso_body], centre, atol=1e-12)
    assert pitch == pytest.approx(-ramp.slope_rad)
    np.testing.assert_allclose(data.site_xpos[idx.foot_sites] @ ramp.slope_normal
                               - ramp.slope_normal @ ramp.surface_point(SLOPE_PATH_M),
                               PARAMS.foot_radius_m, atol=1e-9)
    targets = hold_targets(model, data, idx)
    np.testing.assert_allclose(targets, data.ctrl[idx.leg_actuators])
    # Every stance foot uses the same share of its cone: tan(alpha).
    for _ in range(250):
        mujoco.mj_step(model, data)
    contacts = foot_contacts(model, data, idx.foot_geoms, idx.ground_geoms)
    np.testing.assert_allclose(contacts.mu_eff, math.tan(ramp.slope_rad), rtol=0.05)
    assert contacts.normal_force_N.sum() == pytest.approx(
        PARAMS.total_mass_kg * GRAVITY_MPS2 * math.cos(ramp.slope_rad), rel=0.01
    )


def test_standing_pose_rejects_feet_across_a_ground_edge() -> None:
    with pytest.raises(ValueError, match="path_length_m must keep all feet on one ground face"):
        standing_body_pose(PARAMS, _ramp(30.0), 0.05)
    with pytest.raises(ValueError, match=r"path_length_m must be in"):
        standing_body_pose(PARAMS, _ramp(30.0), -10.0)
