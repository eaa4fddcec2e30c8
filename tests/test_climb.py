"""Climbing the 30 deg incline in MuJoCo: the posture that keeps the leg torques within their
limit, the stance forces that stay inside the friction cones, and the climbs themselves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wair_gym.controllers.collocation import CollocationController
from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.core.rotations import rot_y
from wair_gym.core.terrain import RampConfig
from wair_gym.envs.contacts import FootContactSensor
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.gait.schedule import TrotConfig, TrotGait
from wair_gym.gait.stance import StanceForceConfig, friction_cone_rays, stance_forces
from wair_gym.model.kinematics import LegKinematics

PARAMS = HuskyParams()
WEIGHT_N = PARAMS.total_mass_kg * GRAVITY_MPS2
SLOPE = RampConfig(slope_deg=30.0, mu=0.35)
UP = np.array([0.0, 0.0, 1.0])


# --- the stance-force fit --------------------------------------------------------------------


def test_two_feet_on_flat_ground_share_the_weight_by_the_lever_rule() -> None:
    points = np.array([[0.2, 0.0, 0.0], [-0.2, 0.0, 0.0]])
    com = np.array([0.05, 0.0, 0.35])
    wrench = np.array([0.0, 0.0, WEIGHT_N, 0.0, 0.0, 0.0])
    fit = stance_forces(points, [UP, UP], com, wrench, 0.35, StanceForceConfig(), sagittal=True)
    front, hind = fit.forces_N
    # Moments about the hind foot: the front foot carries W (x_com - x_hind) / (x_front - x_hind).
    assert front[2] == pytest.approx(WEIGHT_N * 0.25 / 0.4, abs=0.05)
    assert hind[2] == pytest.approx(WEIGHT_N * 0.15 / 0.4, abs=0.05)
    np.testing.assert_allclose(fit.forces_N[:, [0, 1]], 0.0, atol=0.05)
    np.testing.assert_allclose(fit.residual, 0.0, atol=0.05)


def test_forces_stay_in_their_cones_where_friction_cannot_hold_the_weight() -> None:
    """On 30 deg with mu 0.35 the weight alone needs tan 30 = 0.58 > mu: the fit gives the
    admissible forces closest to it, every foot on the edge of its (margin-reduced) cone,
    instead of forces the feet would slide under."""
    cfg = StanceForceConfig(cone_margin=0.05, f_min_N=3.0)
    n, t = SLOPE.slope_normal, SLOPE.slope_tangent
    points = np.array([SLOPE.surface_point(0.6), SLOPE.surface_point(1.0)])
    com = SLOPE.surface_point(0.8) + 0.35 * n
    wrench = np.array([0.0, 0.0, WEIGHT_N, 0.0, 0.0, 0.0])
    fit = stance_forces(points, [n, n], com, wrench, SLOPE.mu, cfg, sagittal=True)
    mu_ctrl = (1.0 - cfg.cone_margin) * SLOPE.mu
    for f in fit.forces_N:
        assert f @ n >= cfg.f_min_N - 1e-9
        assert abs(f @ t) <= mu_ctrl * (f @ n) + 1e-9
    # Every foot uses all the friction of its cone, which starts from the minimum normal force:
    # f = f_min n + (edge-ray combination), so |f_t| = mu (f_n - f_min).
    total = fit.forces_N.sum(axis=0)
    assert total @ t == pytest.approx(mu_ctrl * (total @ n - 2 * cfg.f_min_N), rel=1e-3)
    # What is missing is the up-slope force friction cannot give.
    assert fit.residual[[0, 2]] @ t[[0, 2]] > 0.2 * WEIGHT_N * (math.sin(SLOPE.slope_rad) - mu_ctrl)


@pytest.mark.parametrize("sagittal", [True, False])
def test_cone_rays_lie_on_the_coulomb_cone(sagittal: bool) -> None:
    n = SLOPE.slope_normal
    rays = friction_cone_rays(n, 0.35, sagittal)
    assert rays.shape == (2 if sagittal else 4, 3)
    for r in rays:
        tangential = r - (r @ n) * n
        assert np.linalg.norm(tangential) / (r @ n) == pytest.approx(0.35)


def test_stance_force_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match=r"cone_margin must be in \[0, 1\)"):
        StanceForceConfig(cone_margin=1.0)
    with pytest.raises(ValueError, match="f_min_N"):
        StanceForceConfig(f_min_N=-1.0)
    with pytest.raises(ValueError, match="at least one stance foot"):
        stance_forces(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), np.zeros(6), 0.35,
                      StanceForceConfig(), sagittal=True)


# --- the posture on the incline ----------------------------------------------------------------


def _hip_on_slope(gait: TrotGait, leg: int, t_s: float) -> tuple[np.ndarray, float]:
    ref = gait.body_reference(t_s)
    return ref.centre_m + rot_y(ref.pitch_rad) @ PARAMS.sagittal_hip_positions_m()[leg], ref.pitch_rad


@pytest.mark.parametrize("lean", [0.0, 0.5, 1.0])
def test_lean_shift_leans_the_hip_to_foothold_line(lean: float) -> None:
    gait = TrotGait(PARAMS, SLOPE, TrotConfig(stance_lean=lean))
    for leg in range(4):
        assert gait.lean_shift_m(leg, 0.5) == pytest.approx(0.0, abs=1e-9)  # on the flat
        hip, _ = _hip_on_slope(gait, leg, 4.0)  # well up the incline
        height = (hip - SLOPE.surface_point(0.0)) @ SLOPE.slope_normal
        # The line from the hip at lean * alpha from the normal meets the slope this far downhill.
        expected = -height * math.tan(lean * SLOPE.slope_rad)
        assert gait.lean_shift_m(leg, 4.0) == pytest.approx(expected, abs=1e-6)


def _static_torques_Nm(lean: float, leg: int, stride_m: float, grf_dir: np.ndarray) -> np.ndarray:
    """Joint torques (3,) that hold the whole weight on one foot of the leaning posture on the
    incline (the trot's worst case: the lever rule can put nearly all of it on one foot), the
    foot ``stride_m`` along the slope from its mid-stance foothold, for a ground force along
    ``grf_dir``: tau = J^T f, J the leg's Jacobian by central differences of its kinematics."""
    gait = TrotGait(PARAMS, SLOPE, TrotConfig(stance_lean=lean))
    kin = LegKinematics(PARAMS)
    t_s = 4.0
    hip, pitch = _hip_on_slope(gait, leg, t_s)
    s = gait.ground_path_length_below_m(hip, pitch) + gait.lean_shift_m(leg, t_s) + stride_m
    foot = SLOPE.surface_point(s) + PARAMS.foot_radius_m * SLOPE.slope_normal
    foot[1] = hip[1]
    rot = rot_y(pitch)
    sol = kin.inverse(leg, rot.T @ (foot - gait.body_reference(t_s).centre_m))
    assert sol.reachable, sol.reason
    jac = np.zeros((3, 3))
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = 1e-6
        jac[:, j] = (kin.foot_position(leg, sol.angles_rad + dq)
                     - kin.foot_position(leg, sol.angles_rad - dq)) / 2e-6
    return jac.T @ (rot.T @ (WEIGHT_N * grf_dir))


def test_leaning_legs_hold_the_weight_within_the_joint_torque_limit() -> None:
    """Legs perpendicular to the 30 deg slope hold the (vertical) ground force on a long lever
    about the hip: the whole weight on one foot needs more than the 8.5 N m the drives have.
    Leaning halfway to the vertical keeps every joint within the limit over the whole stride,
    for the vertical force of friction-held climbing and for the force at the friction angle
    of the thrust-assisted climb."""
    limit = PARAMS.joint_torque_limit_Nm
    n, t = SLOPE.slope_normal, SLOPE.slope_tangent
    at_friction_angle = (n + SLOPE.mu * t) / np.linalg.norm(n + SLOPE.mu * t)
    half_stride = 0.5 * TrotConfig().speed_mps * TrotConfig().stance_duration_s
    strides = np.linspace(-half_stride, half_stride, 5)
    perpendicular = max(
        np.max(np.abs(_static_torques_Nm(0.0, 1, s, UP))) for s in strides
    )
    assert perpendicular > limit
    for grf in (UP, at_friction_angle):
        for leg in range(4):
            worst = max(np.max(np.abs(_static_torques_Nm(0.5, leg, s, grf))) for s in strides)
            assert worst < limit


# --- the climbs in MuJoCo ----------------------------------------------------------------------


def _climb(mu: float, thrust: bool, seed: int = 0, **env_kwargs: object) -> dict:
    env = WairHuskyEnv(slope_deg=30.0, mu=mu, **env_kwargs)
    obs, info = env.reset(seed=seed)
    controller = CollocationController() if thrust else None
    if controller is not None:
        controller.reset(env)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(400):  # the registered 8 s episode
        action = controller.act(obs, env) if controller is not None else zero
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            break
    return info


def test_trot_climbs_30_deg_without_thrust_when_friction_allows() -> None:
    info = _climb(mu=1.0, thrust=False)
    assert not info["fell"]
    assert info["distance_along_slope_m"] >= 1.2


def test_collocation_thrust_climbs_30_deg_at_mu_035() -> None:
    info = _climb(mu=0.35, thrust=True)
    assert not info["fell"]
    assert info["distance_along_slope_m"] >= 1.2
    assert info["foot_slip_m"] < 0.1


def test_without_thrust_mu_035_cannot_climb() -> None:
    """tan 30 deg = 0.58 > 0.35: friction cannot even hold the robot on the slope."""
    info = _climb(mu=0.35, thrust=False)
    assert info["fell"] or info["distance_along_slope_m"] < 0.5


def test_stance_feet_push_with_the_commanded_forces() -> None:
    """The servos realise the fitted stance forces: in mid-stance on the flat the ground
    forces MuJoCo measures match the commanded ones."""
    env = WairHuskyEnv(slope_deg=30.0, mu=0.35, trot=TrotConfig(start_path_length_m=-2.5))
    env.reset(seed=0)
    contacts = FootContactSensor(env.model, env.index.foot_geoms, env.index.ground_geoms)
    zero = np.zeros(3, dtype=np.float32)
    errors, loads = [], []
    for _ in range(100):
        env.step(zero)
        commanded = env.trot.last_stance_forces_N.copy()  # asked for during that step
        for leg in np.flatnonzero(env.gait.stance(env.time_s)):
            _, start, end = env.gait.stance_interval(leg, env.time_s)
            if 0.3 < (env.time_s - start) / (end - start) < 0.7:
                measured = contacts.read(env.data).grf_world_N[leg]
                errors.append(np.linalg.norm(measured - commanded[leg]))
                loads.append(np.linalg.norm(commanded[leg]))
    assert len(errors) > 20
    assert np.mean(errors) < 0.15 * np.mean(loads)


@pytest.mark.slow
def test_collocation_climb_on_five_seeds() -> None:
    for seed in range(5):
        info = _climb(mu=0.35, thrust=True, seed=seed)
        assert not info["fell"], seed
        assert info["distance_along_slope_m"] >= 1.2, seed
        assert info["foot_slip_m"] < 0.1, seed
