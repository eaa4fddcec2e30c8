"""Foot contact sensing against statics and against MuJoCo's own per-contact read-out."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.envs.contacts import FootContactSensor
from wair_gym.model.builder import build_model
from wair_gym.model.names import ModelIndex
from wair_gym.model.poses import place_standing
from wair_gym.params import GRAVITY_MPS2, HuskyParams
from wair_gym.terrain import RampConfig

PARAMS = HuskyParams()


def _settled(slope_deg: float, path_m: float) -> tuple[mujoco.MjModel, mujoco.MjData, ModelIndex,
                                                       RampConfig]:
    ramp = RampConfig(slope_deg=slope_deg, mu=0.35)
    model = build_model(PARAMS, ramp, "sagittal")
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    place_standing(model, data, idx, PARAMS, ramp, path_m)
    for _ in range(round(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return model, data, idx, ramp


@pytest.mark.parametrize(("slope_deg", "path_m"), [(0.0, -1.0), (15.0, 1.0)])
def test_ground_forces_balance_the_weight_at_rest(slope_deg: float, path_m: float) -> None:
    model, data, idx, ramp = _settled(slope_deg, path_m)
    c = FootContactSensor(model, idx.foot_geoms, idx.ground_geoms).read(data)
    weight = PARAMS.total_mass_kg * GRAVITY_MPS2
    assert c.in_contact.all()
    # At rest the ground carries the whole weight, straight up.
    np.testing.assert_allclose(c.grf_world_N.sum(axis=0), [0.0, 0.0, weight], atol=0.02 * weight)
    a = math.radians(slope_deg)
    # Split into normal and friction parts: m g cos(alpha) and m g sin(alpha) up the slope.
    assert c.normal_force_N.sum() == pytest.approx(weight * math.cos(a), rel=0.02)
    along = c.tangential_force_N.sum(axis=0) @ ramp.slope_tangent if slope_deg else 0.0
    assert along == pytest.approx(weight * math.sin(a), abs=0.02 * weight)
    assert c.slip_speed_mps.max() < 1e-3


def test_matches_mujocos_contact_force_per_contact() -> None:
    model, data, idx, _ = _settled(15.0, 1.0)
    c = FootContactSensor(model, idx.foot_geoms, idx.ground_geoms).read(data)
    f6 = np.zeros(6)
    total = np.zeros(3)
    feet = set(idx.foot_geoms.tolist())
    for i in range(data.ncon):
        con = data.contact[i]
        if con.geom1 in feet or con.geom2 in feet:
            mujoco.mj_contactForce(model, data, i, f6)
            f = con.frame.reshape(3, 3).T @ f6[:3]
            total += f if con.geom2 in feet else -f
    np.testing.assert_allclose(c.grf_world_N.sum(axis=0), total, rtol=1e-9, atol=1e-9)


def test_feet_in_the_air_read_zero() -> None:
    ramp = RampConfig()
    model = build_model(PARAMS, ramp, "sagittal")
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    place_standing(model, data, idx, PARAMS, ramp, -1.0)
    data.qpos[idx.root_qpos_adr[1]] += 0.3  # lift the whole robot
    mujoco.mj_forward(model, data)
    c = FootContactSensor(model, idx.foot_geoms, idx.ground_geoms).read(data)
    assert not c.in_contact.any() and c.mu_eff.sum() == 0.0 and c.normal_force_N.sum() == 0.0
