"""The baselines in MuJoCo: none, the open-loop collocation plan, and the receding-horizon MPC."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.controllers.base import NoThrustController, wrench_to_action
from wair_gym.controllers.collocation import CollocationController
from wair_gym.controllers.mpc import (
    MPCConfig,
    MPCController,
    measured_com_state,
    measured_com_state_3d,
)
from wair_gym.core.rotations import rot_y
from wair_gym.envs.step_kernels import body_rpy_kernel
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.hrom.dynamics import wrench_world_to_body
from wair_gym.hrom.kinematics import rotation_matrix


def _episode(controller, seed: int = 0, **env_kwargs) -> tuple[dict, WairHuskyEnv]:
    env = WairHuskyEnv(**env_kwargs)
    obs, info = env.reset(seed=seed)
    controller.reset(env)
    for _ in range(400):
        obs, _, term, trunc, info = env.step(controller.act(obs, env))
        if term or trunc:
            break
    return info, env


def _assert_acts_in_the_torso_frame(ctl, obs: np.ndarray, env: WairHuskyEnv) -> None:
    """``ctl``'s action is its (latest) plan's world wrench at the lookahead, in the measured
    torso frame."""
    action = ctl.act(obs, env)
    w = ctl.plan.thrust_at(env.time_s + ctl._lookahead)
    rot = env.data.xmat[env.index.torso_body].reshape(3, 3)
    np.testing.assert_allclose(action[:3] * env.force_limit_N, rot.T @ w[:3], atol=1e-5)
    np.testing.assert_allclose(action[3:] * env.moment_limit_Nm, rot.T @ w[3:], atol=1e-5)


def test_headline_slope_none_fails_collocation_climbs() -> None:
    none, _ = _episode(NoThrustController())
    assert not none["is_success"] and (none["fell"] or none["distance_along_slope_m"] < 0.5)
    coll, _ = _episode(CollocationController())
    assert coll["is_success"] and not coll["fell"]
    assert coll["distance_along_slope_m"] >= 1.2
    assert coll["foot_slip_m"] < 0.10


def test_mpc_climbs_and_replans_at_its_rate() -> None:
    ctl = MPCController()
    info, _ = _episode(ctl)
    assert info["is_success"] and info["foot_slip_m"] < 0.10
    expected = info["time_s"] / MPCConfig().replan_period_s
    assert abs(len(ctl.stats.solve_times_s) - expected) <= 2
    assert ctl.stats.failures == 0


def test_measured_state_is_the_whole_robot_com() -> None:
    env = WairHuskyEnv(slope_deg=0.0)
    env.reset(seed=0)
    x = measured_com_state(env)
    masses = env.model.body_mass[1:]
    com = (env.data.xipos[1:] * masses[:, None]).sum(axis=0) / masses.sum()
    np.testing.assert_allclose(x[[0, 1]], com[[0, 2]], atol=1e-9)
    assert x[2] == pytest.approx(0.0, abs=0.05)


def test_world_to_body_wrench_rotation() -> None:
    pitch = -math.radians(30.0)
    f_world = np.array([3.0, 0.0, 4.0])
    b = wrench_world_to_body(np.array([3.0, 4.0, 0.5]), pitch)
    np.testing.assert_allclose([b[0], 0.0, b[1]], rot_y(pitch).T @ f_world, atol=1e-12)
    assert b[2] == 0.5


def test_wrench_to_action_scales_and_clips() -> None:
    env = WairHuskyEnv()
    a = wrench_to_action(env, np.array([env.force_limit_N / 2, 0, -2 * env.force_limit_N, 0,
                                        env.moment_limit_Nm / 4, 0]))
    np.testing.assert_allclose(a, [0.5, -1.0, 0.25], atol=1e-6)
    with pytest.raises(ValueError, match="action_mode"):
        wrench_to_action(WairHuskyEnv(action_mode="edf"), np.zeros(6))


def test_collocation_on_a_3d_env_replays_the_3d_plan_in_the_torso_frame() -> None:
    env = WairHuskyEnv(body_mode="3d")
    obs, _ = env.reset(seed=0)
    ctl = CollocationController()
    ctl.reset(env)
    assert ctl.plan is not None and ctl.plan.body.name == "3d"
    for _ in range(30):
        obs, *_ = env.step(ctl.act(obs, env))
    _assert_acts_in_the_torso_frame(ctl, obs, env)
    # Per-EDF actions on the 3-D env: the four EDFs' vectors make that torso-frame wrench
    # (forces add up, moments r_i x f_i about the COM).
    edf_env = WairHuskyEnv(body_mode="3d", action_mode="edf")
    obs, _ = edf_env.reset(seed=0)
    edf_ctl = CollocationController()
    edf_ctl.reset(edf_env)
    for _ in range(30):
        obs, *_ = edf_env.step(edf_ctl.act(obs, edf_env))
    p = edf_env.params
    f = edf_ctl.act(obs, edf_env)[:12].reshape(4, 3).astype(float) * p.max_thrust_per_edf_N
    r = np.asarray(p.edf_positions_m) - np.asarray(p.com_offset_m)
    w = edf_ctl.plan.thrust_at(edf_env.time_s + edf_ctl._lookahead)
    rot = edf_env.data.xmat[edf_env.index.torso_body].reshape(3, 3)
    np.testing.assert_allclose(f.sum(axis=0), rot.T @ w[:3], atol=1e-4)
    np.testing.assert_allclose(np.cross(r, f).sum(axis=0), rot.T @ w[3:], atol=1e-4)
    # The sagittal plan can still be asked for there; a 3-D plan needs a 3-D environment.
    sag = CollocationController(body="sagittal")
    sag.reset(env)
    assert sag.plan is not None and sag.plan.body.name == "sagittal"
    with pytest.raises(ValueError, match="body_mode '3d'"):
        CollocationController(body="3d").reset(WairHuskyEnv())


def test_the_measured_3d_state_is_the_com_and_the_euler_angles_with_their_rates() -> None:
    env = WairHuskyEnv(body_mode="3d", slope_deg=0.0)
    env.reset(seed=0)
    d, torso = env.data, env.index.torso_body
    # A known body motion: the free joint's angular velocity (body frame) and a tilt.
    d.qpos[3:7] = [np.cos(0.1), np.sin(0.1) * 0.6, np.sin(0.1) * 0.0, np.sin(0.1) * 0.8]
    d.qvel[0:6] = [0.3, -0.2, 0.1, 0.7, -0.4, 0.5]
    mujoco.mj_forward(env.model, d)
    x = measured_com_state_3d(env)
    masses = env.model.body_mass[1:]
    com = (d.xipos[1:] * masses[:, None]).sum(axis=0) / masses.sum()
    np.testing.assert_allclose(x[0:3], com, atol=1e-9)
    # The Euler angles rebuild the torso's rotation (HROM's Z-Y-X convention).
    np.testing.assert_allclose(rotation_matrix(x[3:6]), d.xmat[torso].reshape(3, 3), atol=1e-9)
    # Their rates are the angles' change over a short step of the same motion.
    h = 1e-6
    qpos = d.qpos.copy()
    mujoco.mj_integratePos(env.model, qpos, d.qvel, h)
    later = mujoco.MjData(env.model)
    later.qpos[:] = qpos
    mujoco.mj_kinematics(env.model, later)
    ahead = np.array(body_rpy_kernel(later.xmat, torso))
    np.testing.assert_allclose((ahead - x[3:6]) / h, x[9:12], rtol=1e-4, atol=1e-4)
    # The sagittal state is the 3-D one's x, z, pitch and their rates on a level, unrolled body.
    env.reset(seed=0)
    x3, x2 = measured_com_state_3d(env), measured_com_state(env)
    np.testing.assert_allclose(x2[[0, 1, 2, 3, 4]], x3[[0, 2, 4, 6, 8]], atol=1e-12)


def test_a_3d_mpc_replans_the_3d_problem_at_its_own_rate() -> None:
    env = WairHuskyEnv(body_mode="3d")
    obs, _ = env.reset(seed=0)
    ctl = MPCController()
    ctl.reset(env)
    assert ctl.plan is not None and ctl.plan.body.name == "3d"
    steps = 12
    for _ in range(steps):
        obs, *_ = env.step(ctl.act(obs, env))
    period = MPCConfig().replan_period_3d_s
    assert len(ctl.stats.solve_times_s) == math.ceil(round(steps * env.dt / period, 9))
    assert ctl.plan.body.name == "3d" and ctl.plan.config.start_time_s > 0.0
    # The action is the latest plan's world wrench in the measured torso frame.
    _assert_acts_in_the_torso_frame(ctl, obs, env)
    # The sagittal MPC can still be asked for there; a 3-D one needs a 3-D environment.
    sag = MPCController(body="sagittal")
    sag.reset(env)
    assert sag.plan is not None and sag.plan.body.name == "sagittal"
    with pytest.raises(ValueError, match="body_mode '3d'"):
        MPCController(body="3d").reset(WairHuskyEnv())
    with pytest.raises(ValueError, match="body"):
        MPCController(body="planar")


@pytest.mark.slow  # about 30 s of re-solves on 2 cores
def test_the_3d_mpc_climbs_the_3d_headline() -> None:
    info, _ = _episode(MPCController(), body_mode="3d")
    assert info["is_success"] and not info["fell"]
    assert info["distance_along_slope_m"] >= 1.2


@pytest.mark.slow  # about 40 s of re-solves on 2 cores
def test_the_3d_mpc_climbs_the_headline_slope_turned_20_deg_from_the_walk() -> None:
    # Seed 1 fell (0.46 m) while the trot's support lines ignored the plan's sideways thrust.
    ctl = MPCController()
    info, _ = _episode(ctl, seed=1, body_mode="3d", ramp_yaw_deg=20.0)
    assert ctl._base.ramp_yaw_deg == 20.0
    assert info["is_success"] and not info["fell"]
    assert info["distance_along_slope_m"] >= 1.2


def test_the_plan_cache_is_bounded_and_keeps_the_most_recent(monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    from wair_gym.controllers import collocation as coll
    from wair_gym.envs.wair_husky import WairHuskyEnv

    solved: list[float] = []

    def fake_solve(cfg, params):
        solved.append(cfg.slope_deg)
        return SimpleNamespace(converged=True, slope_deg=cfg.slope_deg)

    monkeypatch.setattr(coll, "solve_collocation", fake_solve)
    monkeypatch.setattr(coll, "PLAN_CACHE_SIZE", 3)
    monkeypatch.setattr(coll, "_PLAN_CACHE", coll.OrderedDict())
    env = WairHuskyEnv()
    configs = [coll.collocation_config_for(env, slope_deg=s) for s in (10.0, 15.0, 20.0, 25.0)]
    for cfg in configs:
        assert coll.plan_for(env, cfg).slope_deg == cfg.slope_deg
    assert len(coll._PLAN_CACHE) == 3 and solved == [10.0, 15.0, 20.0, 25.0]
    coll.plan_for(env, configs[1])  # still kept: reused, and now the most recent
    assert solved == [10.0, 15.0, 20.0, 25.0]
    coll.plan_for(env, configs[0])  # the oldest was dropped: solved again
    assert solved[-1] == 10.0 and len(coll._PLAN_CACHE) == 3
