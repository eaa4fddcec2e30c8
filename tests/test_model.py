"""The MuJoCo scene built from the parameter set: numbers, conventions, ground geometry, export."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.core.params import EDF_NAMES, GRAVITY_MPS2, LEG_NAMES, LEG_SIGN_Y, HuskyParams
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.model import names
from wair_gym.model.builder import (
    build_model,
    build_spec,
    differ_in_ground_only,
    export_mjcf,
    move_ground,
)
from wair_gym.model.names import ModelIndex

PARAMS = HuskyParams()
RAMP = RampConfig(slope_deg=30.0, mu=0.35)


@pytest.fixture(scope="module", params=names.BODY_MODES)
def scene(request: pytest.FixtureRequest) -> tuple[mujoco.MjModel, ModelIndex]:
    model = build_model(PARAMS, RAMP, request.param)
    return model, ModelIndex.from_model(model)


def _body(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def _home(model: mujoco.MjModel, index: ModelIndex) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, index.home_key)
    mujoco.mj_forward(model, data)
    return data


def test_masses_and_torso_inertia_equal_the_parameters(scene) -> None:
    model, idx = scene
    assert float(np.sum(model.body_mass)) == pytest.approx(PARAMS.total_mass_kg, rel=1e-12)
    assert model.body_mass[idx.torso_body] == pytest.approx(PARAMS.body_mass_kg)
    np.testing.assert_allclose(model.body_inertia[idx.torso_body], PARAMS.body_inertia_kgm2)
    np.testing.assert_allclose(model.body_ipos[idx.torso_body], PARAMS.com_offset_m)
    for leg in LEG_NAMES:
        assert model.body_mass[_body(model, names.hip_body(leg))] == pytest.approx(
            PARAMS.hip_link_mass_kg
        )
        assert model.body_mass[_body(model, names.femur_body(leg))] == pytest.approx(
            PARAMS.femur_mass_kg
        )
        assert model.body_mass[_body(model, names.tibia_body(leg))] == pytest.approx(
            PARAMS.tibia_mass_kg
        )


def test_hips_links_and_torso_geometry_equal_the_parameters(scene) -> None:
    model, idx = scene
    ox, oy, oz = PARAMS.sagittal_hip_offset_m
    for i, leg in enumerate(LEG_NAMES):
        np.testing.assert_allclose(
            model.body_pos[_body(model, names.hip_body(leg))], PARAMS.hip_positions_m()[i]
        )
        np.testing.assert_allclose(
            model.body_pos[_body(model, names.femur_body(leg))], [ox, LEG_SIGN_Y[i] * oy, oz]
        )
        np.testing.assert_allclose(
            model.body_pos[_body(model, names.tibia_body(leg))], [0, 0, -PARAMS.femur_length_m]
        )
        np.testing.assert_allclose(model.site_pos[idx.foot_sites[i]], [0, 0, -PARAMS.tibia_length_m])
        assert model.geom_size[idx.foot_geoms[i], 0] == pytest.approx(PARAMS.foot_radius_m)
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, names.TORSO_GEOM)
    half = [PARAMS.hip_x_m, PARAMS.hip_y_m, PARAMS.torso_height_m / 2]
    np.testing.assert_allclose(model.geom_size[torso], half)
    # Lower face of the torso box on the hip plane: the HROM's hips at its lower corners.
    assert model.geom_pos[torso][2] - half[2] == pytest.approx(0.0)
    for e, pos in enumerate(PARAMS.edf_positions_m):
        np.testing.assert_allclose(model.site_pos[idx.edf_sites[e]], pos)


def test_joint_limits_and_servos_equal_the_parameters(scene) -> None:
    model, idx = scene
    ranges = np.radians(
        [PARAMS.hip_frontal_range_deg, PARAMS.hip_sagittal_range_deg, PARAMS.knee_range_deg]
    )
    for leg in range(len(LEG_NAMES)):
        for k in range(3):
            j, a = idx.leg_joints[leg, k], idx.leg_actuators[leg, k]
            assert model.jnt_limited[j]
            np.testing.assert_allclose(model.jnt_range[j], ranges[k])
            tau = PARAMS.joint_torque_limit_Nm
            np.testing.assert_allclose(model.actuator_forcerange[a], [-tau, tau])
            assert model.actuator_gainprm[a, 0] == pytest.approx(PARAMS.joint_kp_Nm_per_rad)
            assert -model.actuator_biasprm[a, 2] == pytest.approx(PARAMS.joint_kd_Nms_per_rad)
            assert model.actuator_trnid[a, 0] == j


def test_thruster_actuators_are_lagged_vectored_edfs(scene) -> None:
    model, idx = scene
    f_max = PARAMS.max_thrust_per_edf_N
    assert f_max * len(EDF_NAMES) == pytest.approx(PARAMS.thrust_to_weight * PARAMS.weight_N)
    for e in range(len(EDF_NAMES)):
        for axis in range(3):
            a = idx.thrust_actuators[e, axis]
            assert model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE
            assert model.actuator_trnid[a, 0] == idx.edf_sites[e]
            np.testing.assert_allclose(model.actuator_gear[a], np.eye(6)[axis])
            assert model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_FILTEREXACT
            assert model.actuator_dynprm[a, 0] == pytest.approx(PARAMS.edf_time_constant_s)
            np.testing.assert_allclose(model.actuator_ctrlrange[a], [-f_max, f_max])


def _foot_in_torso(model: mujoco.MjModel, idx: ModelIndex, leg: int, q: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
    data.qpos[idx.leg_qpos_adr[leg]] = q
    mujoco.mj_kinematics(model, data)
    rot = data.xmat[idx.torso_body].reshape(3, 3)
    return rot.T @ (data.site_xpos[idx.foot_sites[leg]] - data.xpos[idx.torso_body])


def test_joint_sign_conventions(scene) -> None:
    """HF positive abducts (foot away from the midline), HS positive moves the foot backward,
    K positive bends the tibia backward (knee forward): the conventions of wair_gym.core.params."""
    model, idx = scene
    base = np.array([0.0, -0.9, 1.4])
    for leg in range(len(LEG_NAMES)):
        p0 = _foot_in_torso(model, idx, leg, base)
        p_hf = _foot_in_torso(model, idx, leg, base + np.array([0.2, 0.0, 0.0]))
        assert LEG_SIGN_Y[leg] * (p_hf[1] - p0[1]) > 0.01
        p_hs = _foot_in_torso(model, idx, leg, base + np.array([0.0, 0.2, 0.0]))
        assert p_hs[0] - p0[0] < -0.01
        knee = _body(model, names.tibia_body(LEG_NAMES[leg]))
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
        data.qpos[idx.leg_qpos_adr[leg]] = base
        mujoco.mj_kinematics(model, data)
        knee_x = (data.xmat[idx.torso_body].reshape(3, 3).T
                  @ (data.xpos[knee] - data.xpos[idx.torso_body]))[0]
        assert knee_x > p0[0]  # knee ahead of the foot


def test_home_keyframe_stands_on_the_flat_at_nominal_leg_length(scene) -> None:
    model, idx = scene
    data = _home(model, idx)
    feet = data.site_xpos[idx.foot_sites]
    np.testing.assert_allclose(feet[:, 2], PARAMS.foot_radius_m, atol=1e-9)
    assert np.all(feet[:, 0] < RAMP.slope_start_m)
    sag = data.xpos[[_body(model, names.femur_body(leg)) for leg in LEG_NAMES]]
    np.testing.assert_allclose(np.linalg.norm(sag - feet, axis=1), PARAMS.nominal_leg_length_m)
    # Ground friction acts, not the feet's: the ground geoms have the higher priority.
    assert data.ncon == 4
    for c in range(data.ncon):
        assert data.contact[c].friction[0] == pytest.approx(RAMP.mu)
        assert data.contact[c].dim == 3


def test_touch_sensors_carry_the_weight_at_rest(scene) -> None:
    model, idx = scene
    data = _home(model, idx)
    for _ in range(250):  # 0.5 s to settle into the contacts
        mujoco.mj_step(model, data)
    total = float(np.sum(data.sensordata[idx.touch_adr]))
    assert total == pytest.approx(PARAMS.total_mass_kg * GRAVITY_MPS2, rel=0.01)
    quat = data.sensordata[idx.quat_adr : idx.quat_adr + 4]
    assert abs(quat[0]) == pytest.approx(1.0, abs=1e-3)
    accel = data.sensordata[idx.accel_adr : idx.accel_adr + 3]
    np.testing.assert_allclose(accel, [0.0, 0.0, GRAVITY_MPS2], atol=0.05)


def test_ground_geometry_agrees_with_the_ramp_config() -> None:
    for ramp in (RAMP, RampConfig(slope_deg=12.0, mu=0.5, slope_start_m=0.4, slope_length_m=2.0)):
        model = build_model(PARAMS, ramp)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # ground geoms only
        geomid = np.zeros(1, dtype=np.int32)
        xs = np.linspace(ramp.flat_start_x_m + 0.05, ramp.slope_end_x_m + 0.9, 41)
        for x in xs:
            for y in (-0.9, 0.0, 0.9):
                start = np.array([x, y, 10.0])
                dist = mujoco.mj_ray(model, data, start, np.array([0.0, 0.0, -1.0]), group, 1, -1,
                                     geomid)
                assert dist > 0
                assert 10.0 - dist == pytest.approx(ramp.height_m(x), abs=1e-9)
        incline = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, names.GROUND_INCLINE_GEOM)
        np.testing.assert_allclose(
            data.geom_xmat[incline].reshape(3, 3)[:, 2], ramp.slope_normal, atol=1e-12
        )
        assert model.geom_friction[incline, 0] == pytest.approx(ramp.mu)


def _model_bytes(model: mujoco.MjModel) -> np.ndarray:
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf


@pytest.mark.parametrize("body_mode", names.BODY_MODES)
@pytest.mark.parametrize("slope_deg", [0.0, 30.0])
def test_build_model_is_the_specs_model_to_the_bit(body_mode: str, slope_deg: float) -> None:
    # build_model compiles once (the home keyframe filled in on the model) and hands out copies
    # of a cached scene; the spec's own compile, keyframe included, is the reference.
    ramp = RampConfig(slope_deg=slope_deg, mu=0.35)
    reference = _model_bytes(build_spec(PARAMS, ramp, body_mode).compile())
    first = build_model(PARAMS, ramp, body_mode)
    assert np.array_equal(_model_bytes(first), reference)
    home = first.key_qpos[0].copy()
    first.key_qpos[0] += 1.0  # a robot changing its model changes nobody else's
    first.geom_friction[:] = 0.0
    second = build_model(PARAMS, ramp, body_mode)
    assert second is not first
    assert np.array_equal(_model_bytes(second), reference)
    assert np.array_equal(second.key_qpos[0], home)


def test_exported_mjcf_compiles_to_the_same_model(tmp_path) -> None:
    spec = build_spec(PARAMS, RAMP, "3d")
    original = spec.compile()
    path = tmp_path / "husky.xml"
    xml = export_mjcf(spec, path)
    assert path.read_text() == xml
    again = mujoco.MjModel.from_xml_string(xml)
    assert (again.nq, again.nv, again.nu, again.nbody, again.ngeom, again.nsensor, again.nkey) == (
        original.nq, original.nv, original.nu, original.nbody, original.ngeom, original.nsensor,
        original.nkey,
    )
    # MuJoCo writes MJCF numbers with 6 significant digits.
    np.testing.assert_allclose(again.body_mass, original.body_mass, rtol=1e-5)
    np.testing.assert_allclose(again.jnt_range, original.jnt_range, rtol=1e-5)
    np.testing.assert_allclose(again.key_qpos, original.key_qpos, rtol=1e-5, atol=1e-6)
    ModelIndex.from_model(again)
    assert not list(tmp_path.glob(".husky.xml.*"))  # no temp file left behind


def test_model_index_finds_every_name_and_the_mode(scene) -> None:
    model, idx = scene
    assert idx.body_mode in names.BODY_MODES
    assert idx.root_qpos_adr.size == (7 if idx.body_mode == "3d" else 3)
    assert len(set(idx.leg_qpos_adr.ravel().tolist())) == 12
    assert len(set(idx.thrust_actuators.ravel().tolist())) == 12
    with pytest.raises(ValueError, match="no body named 'nope'"):
        names._id(model, mujoco.mjtObj.mjOBJ_BODY, "nope")


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: RampConfig(slope_deg=90.0), r"slope_deg must be in \[0, 80\]"),
        (lambda: RampConfig(slope_deg=120.0), r"slope_deg must be in \[0, 80\]"),
        (lambda: RampConfig(mu=0.0), r"mu must be in \(0, 2\]"),
        (lambda: RampConfig(mu=-0.2), r"mu must be in \(0, 2\]"),
        (lambda: RampConfig(mu=5.0), r"mu must be in \(0, 2\]"),
        (lambda: HuskyParams(body_mass_kg=0.0), r"body_mass_kg must be in \(0, inf\)"),
        (lambda: HuskyParams(body_mass_kg=-4.0), r"body_mass_kg must be in \(0, inf\)"),
        (lambda: HuskyParams(thrust_to_weight=0.0), r"thrust_to_weight must be in \(0, inf\)"),
        (lambda: build_spec(body_mode="2d"), r"body_mode must be one of '3d', 'sagittal'"),
    ],
)
def test_bad_input_is_rejected_with_the_parameter_and_range(make, match) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_sagittal_mode_moves_only_in_the_plane() -> None:
    model = build_model(PARAMS, RAMP, "sagittal")
    idx = ModelIndex.from_model(model)
    data = _home(model, idx)
    data.xfrc_applied[idx.torso_body] = [0.0, 30.0, 0.0, 2.0, 0.0, 2.0]  # sideways push, roll, yaw
    for _ in range(100):
        mujoco.mj_step(model, data)
    rot = data.xmat[idx.torso_body].reshape(3, 3)
    assert abs(data.xpos[idx.torso_body][1]) < 1e-12
    assert math.isclose(rot[1, 1], 1.0, abs_tol=1e-12)


def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every numeric array of ``model`` by name (MjModel's attributes that are NumPy arrays)."""
    out = {}
    for name in dir(model):
        value = getattr(model, name, None)
        if not name.startswith("_") and isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
            out[name] = value
    return out


def _assert_same_model(got: mujoco.MjModel, want: mujoco.MjModel) -> None:
    """``got`` equals ``want`` array by array, in its statistics, options and visual settings,
    and in MuJoCo's own binary form of the whole model."""
    g, w = _model_arrays(got), _model_arrays(want)
    assert sorted(g) == sorted(w)
    differ = [n for n in w if g[n].shape != w[n].shape or not np.array_equal(g[n], w[n], equal_nan=True)]
    assert not differ, f"arrays that differ: {differ}"
    for part in ("stat", "opt", "vis"):
        a, b = getattr(got, part), getattr(want, part)
        for name in dir(b):
            value = getattr(b, name)
            if not name.startswith("_") and isinstance(value, int | float | np.ndarray):
                assert np.array_equal(getattr(a, name), value), f"{part}.{name}"
    assert np.array_equal(_model_bytes(got), _model_bytes(want))


def _random_grounds(body_mode: str, n: int, seed: int) -> list[YawedRamp]:
    """Random slopes and friction (and yaws, either sign, in 3-D), the flat and unturned edge
    cases first."""
    rng = np.random.default_rng(seed)
    turned = body_mode == "3d"
    grounds = [YawedRamp(RampConfig(slope_deg=0.0)), YawedRamp(RAMP)]
    if turned:
        grounds += [YawedRamp(RampConfig(slope_deg=0.0), 20.0), YawedRamp(RAMP, -45.0)]
    for k in range(n):
        ramp = RampConfig(slope_deg=float(rng.uniform(0.0, 80.0)), mu=float(rng.uniform(0.1, 1.0)))
        if k % 3 == 2:  # the other lengths too: all of it is the ground's geoms
            ramp = ramp.replace(
                slope_length_m=float(rng.uniform(2.0, 4.0)), flat_length_m=float(rng.uniform(2.0, 4.0)),
                width_m=float(rng.uniform(1.0, 3.0)),
            )
        grounds.append(YawedRamp(ramp, float(rng.uniform(-45.0, 45.0)) if turned else 0.0))
    return grounds


@pytest.mark.parametrize("body_mode", names.BODY_MODES)
def test_moving_the_ground_in_place_gives_the_compiled_model_to_the_bit(body_mode: str) -> None:
    # One model moved from ground to ground, as an environment's resets do, equals at every
    # stop the model build_model compiles for that ground, array by array.
    grounds = _random_grounds(body_mode, 12, seed=7)
    model = build_model(PARAMS, YawedRamp(RampConfig(slope_deg=17.0)), body_mode)
    data = mujoco.MjData(model)
    for ground in grounds:
        assert differ_in_ground_only(PARAMS, YawedRamp(RAMP), ground)
        move_ground(model, data, ground)
        _assert_same_model(model, build_model(PARAMS, ground, body_mode))


def test_the_ground_is_moved_only_where_nothing_else_of_the_scene_changes() -> None:
    # The home pose stands on the flat run-up a fixed distance before the incline: an incline
    # that starts elsewhere moves it.
    ground = YawedRamp(RAMP)
    assert differ_in_ground_only(PARAMS, ground, YawedRamp(RAMP.replace(slope_deg=5.0, mu=0.8), 30.0))
    assert differ_in_ground_only(PARAMS, ground, YawedRamp(RAMP.replace(flat_length_m=4.0)))
    assert not differ_in_ground_only(PARAMS, ground, YawedRamp(RAMP.replace(slope_start_m=2.0)))
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match="scene of build_model"):
        move_ground(other, mujoco.MjData(other), ground)
