"""Foot contact sensing against statics and against MuJoCo's own per-contact read-out."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.core.terrain import RampConfig
from wair_gym.envs.contacts import FootContactSensor, touching_kernel
from wair_gym.model.builder import build_model
from wair_gym.model.names import ModelIndex
from wair_gym.model.poses import place_standing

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


def _reference_read(model: mujoco.MjModel, data: mujoco.MjData, idx: ModelIndex) -> dict:
    """Per-foot contacts from MuJoCo's own per-contact functions: mj_contactForce for the force
    in the contact frame, mj_objectVelocity for the foot geom's velocity."""
    feet = {int(g): leg for leg, g in enumerate(idx.foot_geoms)}
    ground = set(idx.ground_geoms.tolist())
    normal, slip = np.zeros(4), np.zeros(4)
    tangential, grf = np.zeros((4, 3)), np.zeros((4, 3))
    f6, vel6 = np.zeros(6), np.zeros(6)
    for i in range(data.ncon):
        con = data.contact[i]
        g1, g2 = int(con.geom1), int(con.geom2)
        if g1 in feet and g2 in ground:
            leg, sign = feet[g1], -1.0
        elif g2 in feet and g1 in ground:
            leg, sign = feet[g2], 1.0
        else:
            continue
        if con.efc_address < 0:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame = con.frame.reshape(3, 3)
        f = sign * frame.T @ f6[:3]
        n_hat = sign * frame[0]
        fn = f @ n_hat
        normal[leg] += fn
        tangential[leg] += f - fn * n_hat
        grf[leg] += f
        geom = int(idx.foot_geoms[leg])
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_GEOM, geom, vel6, 0)
        v = vel6[3:] + np.cross(vel6[:3], con.pos - data.geom_xpos[geom])
        slip[leg] = max(slip[leg], np.linalg.norm(v - (v @ n_hat) * n_hat))
    in_contact = normal > 1e-9
    mu = np.zeros(4)
    mu[in_contact] = np.linalg.norm(tangential[in_contact], axis=1) / normal[in_contact]
    slip[~in_contact] = 0.0
    return {"in_contact": in_contact, "normal_force_N": normal, "tangential_force_N": tangential,
            "mu_eff": mu, "slip_speed_mps": slip, "grf_world_N": grf}


@pytest.mark.parametrize("body_mode", ["sagittal", "3d"])
def test_compiled_read_matches_mujocos_per_contact_functions(body_mode: str) -> None:
    # Walking with random thrust gives contacts on both sides of every pair, sliding feet and
    # feet touching down and lifting off.
    from wair_gym.envs.wair_husky import WairHuskyEnv

    env = WairHuskyEnv(slope_deg=25.0, body_mode=body_mode)
    env.reset(seed=4)
    rng = np.random.default_rng(5)
    sensor = FootContactSensor(env.model, env.index.foot_geoms, env.index.ground_geoms)
    checked = 0
    for _ in range(120):
        _, _, term, _, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        if term:
            env.reset(seed=int(rng.integers(100)))
        got = sensor.read(env.data)
        ref = _reference_read(env.model, env.data, env.index)
        for name, want in ref.items():
            np.testing.assert_allclose(getattr(got, name), want, rtol=1e-12, atol=1e-12,
                                       err_msg=name)
        # The environment's own fused read is the same kernel.
        for name in ref:
            np.testing.assert_array_equal(getattr(env._contacts, name), getattr(got, name))
        checked += int(got.in_contact.sum())
    assert checked > 100


def test_contacts_without_condim_3_are_refused() -> None:
    model, data, idx, _ = _settled(0.0, -1.0)
    # The ground geoms have the higher priority, so theirs is the contacts' condim.
    model.geom_condim[idx.ground_geoms] = 6
    mujoco.mj_forward(model, data)
    assert (data.contact.dim == 6).all()
    with pytest.raises(ValueError, match="condim 3"):
        FootContactSensor(model, idx.foot_geoms, idx.ground_geoms).read(data)


def test_touching_kernel_finds_pairs_in_either_order() -> None:
    model, data, idx, _ = _settled(0.0, -1.0)
    feet = np.zeros(model.ngeom, dtype=bool)
    feet[idx.foot_geoms] = True
    ground = np.zeros(model.ngeom, dtype=bool)
    ground[idx.ground_geoms] = True
    torso = model.geom_bodyid == idx.torso_body
    con = data.contact
    assert touching_kernel(con.geom1, con.geom2, feet, ground)
    assert touching_kernel(con.geom1, con.geom2, ground, feet)
    assert not touching_kernel(con.geom1, con.geom2, torso, ground)
    # Lower the standing robot until the torso rests on the ground.
    data.qpos[idx.root_qpos_adr[1]] -= 0.5
    mujoco.mj_forward(model, data)
    pairs = {(int(c.geom1), int(c.geom2)) for c in (data.contact[i] for i in range(data.ncon))}
    expected = any((torso[a] and ground[b]) or (torso[b] and ground[a]) for a, b in pairs)
    assert expected
    con = data.contact
    assert touching_kernel(con.geom1, con.geom2, torso, ground) == expected
