"""A ramp turned from the walk in MuJoCo: the scene is the planner's yawed ground, the trot's
footholds lie on it, and a 3-D environment built on it walks and measures along its profile.

The turned geometry is checked against the plane written out here from first principles: the
incline rises at tan(a) along its fall line, which points ``yaw`` from +x, so a point (x, y) lies
u = (x - x0) cos(yaw) + y sin(yaw) up the fall line from the foot line, and its height is
clip(u, 0, L cos a) tan(a)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.controllers.collocation import collocation_config_for
from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.evaluation.thrust_bound import SlopeWindowRecorder
from wair_gym.model import names
from wair_gym.model.builder import build_model

RAMP = RampConfig(slope_deg=30.0, mu=0.35)
YAW_DEG = 20.0


def plane_height_m(ramp: RampConfig, yaw_deg: float, x: float, y: float) -> float:
    a, yaw = math.radians(ramp.slope_deg), math.radians(yaw_deg)
    u = (x - ramp.slope_start_m) * math.cos(yaw) + y * math.sin(yaw)
    return min(max(u, 0.0), ramp.slope_length_m * math.cos(a)) * math.tan(a)


def test_the_turned_scene_is_the_yawed_ground_the_planner_and_the_trot_use() -> None:
    ground = YawedRamp(RAMP, YAW_DEG)
    model = build_model(HuskyParams(), ground)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    group = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)  # ground geoms only
    geomid = np.zeros(1, dtype=np.int32)
    for x in np.linspace(-1.5, 4.5, 31):
        for y in (-0.6, -0.2, 0.0, 0.3, 0.6):
            dist = mujoco.mj_ray(model, data, np.array([x, y, 10.0]), np.array([0.0, 0.0, -1.0]),
                                 group, 1, -1, geomid)
            assert dist > 0
            want = plane_height_m(RAMP, YAW_DEG, float(x), y)
            assert 10.0 - dist == pytest.approx(want, abs=1e-9)
            # The compiled ground (the trot's, the step's and the planner's) is the same plane.
            assert ground.height_m(float(x), y) == pytest.approx(want, abs=1e-12)
    a, yaw = math.radians(RAMP.slope_deg), math.radians(YAW_DEG)
    incline = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, names.GROUND_INCLINE_GEOM)
    normal = data.geom_xmat[incline].reshape(3, 3)[:, 2]
    expected = [-math.sin(a) * math.cos(yaw), -math.sin(a) * math.sin(yaw), math.cos(a)]
    np.testing.assert_allclose(normal, expected, atol=1e-12)
    np.testing.assert_allclose(ground.normal_at(RAMP.slope_start_m + 0.5, 0.1), expected, atol=1e-12)
    # Along the walking line the incline rises at the path slope atan(tan a cos yaw).
    path = ground.path_ramp()
    assert math.tan(path.slope_rad) == pytest.approx(math.tan(a) * math.cos(yaw), rel=1e-12)
    for x in np.linspace(RAMP.slope_start_m - 0.5, path.slope_end_x_m + 0.5, 9):
        assert path.height_m(float(x)) == pytest.approx(ground.height_m(float(x), 0.0), abs=1e-12)


def test_an_unturned_ground_is_the_ramp_to_the_bit() -> None:
    flat = YawedRamp(RAMP, 0.0)
    assert np.array_equal(flat.ground_params, RAMP.ground_params)
    for x in np.linspace(-1.0, 4.0, 41):
        for y in (-0.3, 0.0, 0.4):
            assert flat.height_m(float(x), y) == RAMP.height_m(float(x))
            assert np.array_equal(flat.normal_at(float(x), y), RAMP.normal_at(float(x)))
    turned, plain = build_model(HuskyParams(), flat), build_model(HuskyParams(), RAMP)
    for field in ("geom_pos", "geom_quat", "geom_size"):
        assert np.array_equal(getattr(turned, field), getattr(plain, field))


def test_the_trots_footholds_on_a_turned_ramp_lie_on_its_surface() -> None:
    env = WairHuskyEnv(slope_deg=12.0, mu=1.0, body_mode="3d", ramp_yaw_deg=YAW_DEG)
    env.reset(seed=0)
    _, _, state = env.trot.kernel_arrays()
    seen = 0
    zero = np.zeros(env.action_space.shape)
    for _ in range(200):
        env.step(zero)
        for leg in range(4):
            x, y, z = state.target_m[leg]
            if env.ground.on_incline(float(x), float(y)):
                # The predefined footholds carry the profile's height at y = 0; across the slope
                # the foot would otherwise aim tan(cross slope) * |y| above or below it.
                assert z == pytest.approx(plane_height_m(env.ramp, YAW_DEG, x, y), abs=1e-9)
                seen += 1
    assert seen > 100


def test_a_3d_env_walks_up_a_gentle_turned_ramp_and_measures_along_its_profile() -> None:
    env = WairHuskyEnv(slope_deg=10.0, mu=1.0, body_mode="3d", ramp_yaw_deg=YAW_DEG)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape)
    for _ in range(400):
        _, _, terminated, _, info = env.step(zero)
        if terminated:
            break
    assert info["is_success"] and not info["fell"]
    com = env.data.xipos[env.index.torso_body]  # the torso COM, as the step measures it
    path = env.ground.path_ramp()
    assert info["distance_along_slope_m"] == pytest.approx(
        path.distance_along_slope_m(com), abs=1e-9
    )
    assert abs(com[1]) < 0.1  # it kept to the walking line across the slope
    # The planners take the turned ground from the environment.
    cfg = collocation_config_for(env)
    assert cfg.ramp_yaw_deg == YAW_DEG and cfg.body == "3d"
    assert env.config_dict()["ramp_yaw_deg"] == YAW_DEG
    assert "ramp_yaw_deg" not in WairHuskyEnv(body_mode="3d").config_dict()


def test_a_turned_ramp_needs_the_3d_body() -> None:
    with pytest.raises(ValueError, match="ramp_yaw_deg must be 0 with body_mode 'sagittal'"):
        WairHuskyEnv(ramp_yaw_deg=15.0)
    with pytest.raises(ValueError, match="ramp_yaw_deg"):
        WairHuskyEnv(body_mode="3d", ramp_yaw_deg=60.0)
    with pytest.raises(ValueError, match="needs body_mode '3d'"):
        build_model(HuskyParams(), YawedRamp(RAMP, 15.0), "sagittal")
    # The slope-window thrust bound is the unturned incline's.
    with pytest.raises(ValueError, match="ramp_yaw_deg must be 0"):
        SlopeWindowRecorder(WairHuskyEnv(body_mode="3d", ramp_yaw_deg=15.0))


def test_the_3d_robust_task_turns_the_ramp_per_episode_and_the_planners_see_it() -> None:
    env = WairHuskyEnv(body_mode="3d", domain_randomization="robust3d")
    yaws = []
    for seed in range(6):
        env.reset(seed=seed)
        yaw = env.ground.yaw_deg
        assert 0.0 <= yaw <= 30.0
        assert collocation_config_for(env).ramp_yaw_deg == yaw  # the planner's ramp
        # The MuJoCo scene is the drawn plane.
        x, y = env.ramp.slope_start_m + 0.5, 0.3
        dist = mujoco.mj_ray(env.model, env.data, np.array([x, y, 10.0]),
                             np.array([0.0, 0.0, -1.0]), np.array([1, 0, 0, 0, 0, 0], np.uint8),
                             1, -1, np.zeros(1, dtype=np.int32))
        assert 10.0 - dist == pytest.approx(plane_height_m(env.ramp, yaw, x, y), abs=1e-9)
        yaws.append(yaw)
    assert len(set(yaws)) == len(yaws)  # drawn, not fixed
    env.reset(seed=3)
    assert env.ground.yaw_deg == yaws[3]  # the same seed, the same ramp
    # A reset option sets it for one episode; the next draws again.
    env.reset(seed=3, options={"ramp_yaw_deg": 12.5})
    assert env.ground.yaw_deg == 12.5
    env.reset(seed=3)
    assert env.ground.yaw_deg == yaws[3]


def test_the_robust_task_of_the_plane_draws_no_yaw_and_keeps_its_stream() -> None:
    """robust3d is robust plus the yaw, drawn after the slope: the 2-D task's draws are unchanged."""
    plain = WairHuskyEnv(body_mode="3d", domain_randomization="robust")
    turned = WairHuskyEnv(body_mode="3d", domain_randomization="robust3d")
    for seed in range(3):
        plain.reset(seed=seed)
        turned.reset(seed=seed)
        assert plain.ground.yaw_deg == 0.0
        assert plain.ramp.slope_deg == turned.ramp.slope_deg


def test_a_drawn_yaw_needs_the_3d_body_and_at_most_45_deg() -> None:
    with pytest.raises(ValueError, match=r"domain_randomization.ramp_yaw_deg .* needs body_mode '3d'"):
        WairHuskyEnv(domain_randomization="robust3d")
    with pytest.raises(ValueError, match=r"ramp_yaw_deg must lie in \[0, 45\]"):
        WairHuskyEnv(body_mode="3d", domain_randomization={"ramp_yaw_deg": (0.0, 60.0)})
    with pytest.raises(ValueError, match="reset option ramp_yaw_deg"):
        WairHuskyEnv(body_mode="3d").reset(seed=0, options={"ramp_yaw_deg": 50.0})
    with pytest.raises(ValueError, match="needs body_mode '3d'"):
        WairHuskyEnv().reset(seed=0, options={"ramp_yaw_deg": 10.0})


def test_a_push_direction_range_pushes_that_way_and_keeps_the_draws() -> None:
    sideways = {"push_force_N": (20.0, 20.0), "push_probability": 1.0, "push_direction_deg": (90.0, 90.0)}
    env = WairHuskyEnv(body_mode="3d", domain_randomization=sideways)
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape))
    np.testing.assert_allclose(env.data.xfrc_applied[env.index.torso_body, :3], [0.0, 20.0, 0.0],
                               atol=1e-12)
    # Unset, the direction is drawn over the circle from the same draws as before it existed.
    assert "push_direction_deg" not in env.randomization.__class__().as_dict()
    with pytest.raises(ValueError, match=r"push_direction_deg must lie in \[0, 360\]"):
        WairHuskyEnv(body_mode="3d", domain_randomization={"push_direction_deg": (0.0, 400.0)})
