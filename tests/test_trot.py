"""The scripted trot in closed loop in MuJoCo, no thrust: flat ground, a 10 deg climb, and the
30 deg, mu 0.35 slope it cannot climb (tan 30 deg = 0.58 > mu: it cannot even stand there)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig
from wair_gym.gait.schedule import TrotConfig, TrotGait
from wair_gym.gait.trot import TrotController, TrotControllerConfig, body_pitch_rad
from wair_gym.model.builder import build_model
from wair_gym.model.names import BODY_MODES, ModelIndex

PARAMS = HuskyParams()
CONTROL_PERIOD_S = 0.02  # the Gymnasium environments' control step


@dataclass
class Run:
    times_s: np.ndarray
    com_m: np.ndarray
    fell: bool
    stance_slip_m: float
    ramp: RampConfig
    gait: TrotGait

    @property
    def forward_m(self) -> float:
        return float(self.com_m[-1, 0] - self.com_m[0, 0])

    @property
    def along_slope_m(self) -> float:
        return self.ramp.distance_along_slope_m(self.com_m[-1]) - self.ramp.distance_along_slope_m(
            self.com_m[0]
        )


def _fallen(model: mujoco.MjModel, data: mujoco.MjData, idx: ModelIndex, ramp: RampConfig,
            pitch_ref: float, torso_geoms: set[int], ground: set[int]) -> bool:
    rot = data.xmat[idx.torso_body].reshape(3, 3)
    roll = math.atan2(rot[2, 1], rot[2, 2])
    centre = data.xpos[idx.torso_body]
    height = (centre - ramp.surface_point(ramp.path_length_m(float(centre[0])))) @ ramp.normal_at(
        float(centre[0])
    )
    touches = any(
        {int(data.contact[c].geom1), int(data.contact[c].geom2)} & torso_geoms
        and {int(data.contact[c].geom1), int(data.contact[c].geom2)} & ground
        for c in range(data.ncon)
    )
    return bool(
        touches or height < 0.25 or abs(roll) > math.radians(30)
        or abs(body_pitch_rad(rot) - pitch_ref) > math.radians(30)
    )


def run_trot(
    body_mode: str,
    ramp: RampConfig,
    trot: TrotConfig,
    duration_s: float,
    config: TrotControllerConfig | None = None,
) -> Run:
    model = build_model(PARAMS, ramp, body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    gait = TrotGait(PARAMS, ramp, trot)
    ctrl = TrotController(model, PARAMS, gait, config if config is not None else TrotControllerConfig())
    mujoco.mj_resetData(model, data)
    ctrl.reset(model, data)
    torso_geoms = set(np.flatnonzero(model.geom_bodyid == idx.torso_body).tolist())
    ground = set(idx.ground_geoms.tolist())
    steps = round(CONTROL_PERIOD_S / model.opt.timestep)
    times, coms, t, fell = [0.0], [data.subtree_com[idx.torso_body].copy()], 0.0, False
    slip, anchor = 0.0, {}
    while t < duration_s - 1e-9:
        data.ctrl[idx.leg_actuators] = ctrl.joint_targets(model, data, t)
        mujoco.mj_step(model, data, nstep=steps)
        t += steps * model.opt.timestep
        times.append(t)
        coms.append(data.subtree_com[idx.torso_body].copy())
        # How far a stance foot moves in the world through the middle of its stance (from a
        # fifth in, once settled after touchdown, to four fifths, before it unloads).
        for leg, in_stance in enumerate(gait.stance(t)):
            _, start, end = gait.stance_interval(leg, t)
            u = (t - start) / (end - start)
            foot = data.site_xpos[idx.foot_sites[leg]]
            if not in_stance or u > 0.8:
                anchor.pop(leg, None)
            elif leg in anchor:
                slip = max(slip, float(np.linalg.norm(foot - anchor[leg])))
            elif u >= 0.2:
                anchor[leg] = foot.copy()
        if _fallen(model, data, idx, ramp, gait.body_reference(t).pitch_rad, torso_geoms, ground):
            fell = True
            break
    return Run(np.array(times), np.array(coms), fell, slip, ramp, gait)


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_trots_over_a_metre_in_4_s_on_flat_ground(body_mode: str) -> None:
    # Start 2.5 m before the incline so that 4 s at the default 0.375 m/s stay on the flat.
    ramp = RampConfig(slope_deg=30.0, mu=0.35)
    run = run_trot(body_mode, ramp, TrotConfig(start_path_length_m=-2.5), 4.0)
    assert not run.fell
    assert run.forward_m >= 1.0
    assert np.all(run.com_m[:, 0] < ramp.slope_start_m - 0.5)
    # Stance feet stay where they stand (no sliding), as the gait's fixed footholds mean.
    assert run.stance_slip_m < 0.015
    if body_mode == "3d":
        assert np.max(np.abs(run.com_m[:, 1])) < 0.1  # walks straight


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_velocity_heuristic_footholds_walk_on_flat_ground(body_mode: str) -> None:
    """The other foothold source: the paper's heuristic on the measured hip and speed."""
    ramp = RampConfig(slope_deg=30.0, mu=0.35)
    config = TrotControllerConfig(foothold_source="measured")
    run = run_trot(body_mode, ramp, TrotConfig(start_path_length_m=-2.5), 4.0, config)
    assert not run.fell
    assert run.forward_m >= 1.0
    assert run.stance_slip_m < 0.015


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_climbs_a_10_deg_slope(body_mode: str) -> None:
    ramp = RampConfig(slope_deg=10.0, mu=0.35)
    run = run_trot(body_mode, ramp, TrotConfig(), 6.0)  # 2 s of flat, then 4 s of slope
    assert not run.fell
    end_path = ramp.path_length_m(float(run.com_m[-1, 0]))
    assert end_path > 1.0  # well up the incline (the reference ends at 1.5 m)
    assert run.com_m[-1, 2] - run.com_m[0, 2] > 0.15


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_fails_on_30_deg_with_mu_035(body_mode: str) -> None:
    ramp = RampConfig(slope_deg=30.0, mu=0.35)
    run = run_trot(body_mode, ramp, TrotConfig(), 6.0)
    end_path = ramp.path_length_m(float(run.com_m[-1, 0]))
    assert run.fell or end_path < 0.5  # the reference would be at 1.5 m


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_friction_is_what_stops_it_on_20_deg(body_mode: str) -> None:
    """20 deg is just past arctan(0.35) = 19.3 deg: with mu 0.35 the trot fails, with mu 1.0 the
    same trot climbs (tests/test_climb.py has the 30 deg climbs)."""
    slippery = RampConfig(slope_deg=20.0, mu=0.35)
    run = run_trot(body_mode, slippery, TrotConfig(), 6.0)
    assert run.fell or slippery.path_length_m(float(run.com_m[-1, 0])) < 0.5
    grippy = RampConfig(slope_deg=20.0, mu=1.0)
    run = run_trot(body_mode, grippy, TrotConfig(), 6.0)
    assert not run.fell
    assert grippy.path_length_m(float(run.com_m[-1, 0])) > 1.0


def test_reset_starts_on_the_reference_with_the_feet_still() -> None:
    ramp = RampConfig()
    model = build_model(PARAMS, ramp, "3d")
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    gait = TrotGait(PARAMS, ramp, TrotConfig())
    ctrl = TrotController(model, PARAMS, gait)
    ctrl.reset(model, data)
    ref = gait.body_reference(0.0)
    np.testing.assert_allclose(data.xpos[idx.torso_body], ref.centre_m, atol=1e-12)
    vel = np.zeros(6)
    for leg in range(4):
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, idx.foot_sites[leg], vel, 0)
        np.testing.assert_allclose(vel[3:], 0.0, atol=1e-9)
    np.testing.assert_allclose(data.qvel[idx.root_dof_adr[:3]], ref.vel_mps, atol=1e-12)
    np.testing.assert_array_equal(ctrl.stance_feet(0.1), gait.stance(0.1))
    # Deterministic: the same state and time give the same targets after a fresh reset.
    first = ctrl.joint_targets(model, data, 0.0)
    ctrl.reset(model, data)
    np.testing.assert_array_equal(ctrl.joint_targets(model, data, 0.0), first)
    assert first.shape == (4, 3)


def test_controller_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match=r"max_tracking_error_m must be in \(0, 1\]"):
        TrotControllerConfig(max_tracking_error_m=0.0)
    with pytest.raises(ValueError, match=r"lateral_velocity_gain_s must be in \[0, 1\]"):
        TrotControllerConfig(lateral_velocity_gain_s=-0.1)
    with pytest.raises(ValueError, match="foothold_source must be one of"):
        TrotControllerConfig(foothold_source="random")
    with pytest.raises(ValueError, match=r"attitude_stiffness_per_s2 must be in \[0, 10000\]"):
        TrotControllerConfig(attitude_stiffness_per_s2=-1.0)
    with pytest.raises(ValueError, match=r"early_touchdown_fraction must be in \[0, 1\]"):
        TrotControllerConfig(early_touchdown_fraction=1.5)
