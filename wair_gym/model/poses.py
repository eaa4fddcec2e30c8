"""Standing poses on the ramp and the PD targets that hold them against gravity.

A PD servo only produces torque when its joint is off target, so a robot whose servo targets equal
its pose sags (about 0.1 rad at the knees here) and shuffles its feet while settling. The targets
of :func:`hold_targets` add the static joint torques divided by kp, so the pose they hold is the
commanded one and the robot starts at rest.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from wair_gym.core.params import LEG_NAMES, HuskyParams
from wair_gym.core.terrain import RampConfig
from wair_gym.core.validation import check_range
from wair_gym.model.kinematics import LegKinematics
from wair_gym.model.names import ModelIndex

PLATEAU_LENGTH_M = 1.0
"""Length of the flat plateau after the top of the incline (the scene's last ground box)."""


def quat_y(angle_rad: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation about +y."""
    return np.array([math.cos(angle_rad / 2.0), 0.0, math.sin(angle_rad / 2.0), 0.0])


def body_pitch_on_ground_rad(ramp: RampConfig, path_length_m: float) -> float:
    """Pitch that keeps the body parallel to the ground under ``path_length_m`` (nose-up on the
    incline is negative: rotation about world +y)."""
    return -ramp.slope_rad if 0.0 <= path_length_m <= ramp.slope_length_m else 0.0


def standing_body_pose(
    params: HuskyParams, ramp: RampConfig, path_length_m: float
) -> tuple[np.ndarray, float]:
    """Body-centre world position (m) and pitch (rad) of the standing pose at a path length.

    The body is parallel to the ground face under it, its hip plane
    ``nominal_leg_length_m + foot_radius_m`` above that face along the normal, so every foot
    (straight below its hip sagittal joint) touches the same face. Raises ValueError if the feet
    would straddle the foot or the top of the incline.
    """
    reach = params.hip_x_m + abs(params.sagittal_hip_offset_m[0]) + params.foot_radius_m
    s = check_range("path_length_m", path_length_m, -ramp.flat_length_m + reach, None)
    faces = (
        (-ramp.flat_length_m, 0.0),
        (0.0, ramp.slope_length_m),
        (ramp.slope_length_m, ramp.slope_length_m + PLATEAU_LENGTH_M),
    )
    if not any(lo + reach <= s <= hi - reach for lo, hi in faces):
        allowed = ", ".join(f"[{lo + reach:g}, {hi - reach:g}]" for lo, hi in faces)
        raise ValueError(
            f"path_length_m must keep all feet on one ground face, in one of {allowed}; got {s!r}"
        )
    pitch = body_pitch_on_ground_rad(ramp, s)
    normal = np.array([math.sin(pitch), 0.0, math.cos(pitch)])  # body z after the pitch
    centre = ramp.surface_point(s) + normal * (params.nominal_leg_length_m + params.foot_radius_m)
    return centre, pitch


def root_qpos(body_mode: str, centre_m: np.ndarray, pitch_rad: float) -> np.ndarray:
    """Root-joint qpos of a body-centre position and pitch: 7 values (free joint) or 3 (x, z,
    pitch) for the sagittal joints."""
    if body_mode == "3d":
        return np.concatenate([np.asarray(centre_m, dtype=float), quat_y(pitch_rad)])
    return np.array([centre_m[0], centre_m[2], pitch_rad], dtype=float)


def hold_targets(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    index: ModelIndex,
    extra_qfrc: np.ndarray | None = None,
    stance: np.ndarray | None = None,
    scratch: mujoco.MjData | None = None,
) -> np.ndarray:
    """Leg servo targets (4, 3) that hold the pose in ``data`` at rest under gravity.

    The ground forces on the ``stance`` feet (default: all four) balance gravity plus
    ``extra_qfrc`` (a generalized force on the robot, e.g. thrust, N or N m per dof) on the root
    coordinates, all parallel to their total; each joint then needs the static torque left over
    on its row, and its target is the current angle plus that torque over the servo's kp.
    ``data`` is not modified. ``scratch``, an MjData of ``model`` to work in (reset here), saves
    allocating one per call (an env reset calls this every episode).
    """
    if scratch is None:
        scratch = mujoco.MjData(model)
    else:
        mujoco.mj_resetData(model, scratch)
    scratch.qpos[:] = data.qpos
    mujoco.mj_forward(model, scratch)  # qvel = 0: qfrc_bias is gravity alone
    feet = np.arange(len(LEG_NAMES)) if stance is None else np.flatnonzero(stance)
    if feet.size == 0:
        raise ValueError("stance must hold at least one foot in contact")
    up = scratch.xmat[index.torso_body].reshape(3, 3)[:, 2]
    jac = np.zeros((3, model.nv))
    cols = []
    for leg in feet:
        site = index.foot_sites[leg]
        radius = model.geom_size[index.foot_geoms[leg], 0]
        point = scratch.site_xpos[site] - radius * up
        mujoco.mj_jac(model, scratch, jac, None, point, model.site_bodyid[site])
        cols.append(jac.copy())
    jt = np.concatenate(cols, axis=0).T  # nv x 3k: generalized force of the stacked foot forces
    need = scratch.qfrc_bias.copy()
    if extra_qfrc is not None:
        need -= np.asarray(extra_qfrc, dtype=float)
    root = index.root_dof_adr
    # Every foot force is taken parallel to the total ground force, so all stance feet use the
    # same fraction of their friction cone (on a slope: tan(alpha) each). A plain least-norm split
    # would load the uphill feet's cones more and let them slip while the pose settles.
    total = np.linalg.lstsq(jt[root], need[root], rcond=None)[0].reshape(-1, 3).sum(axis=0)
    direction = total / max(float(np.linalg.norm(total)), 1e-12)
    per_foot = np.stack(
        [jt[:, 3 * i : 3 * i + 3] @ direction for i in range(feet.size)], axis=1
    )  # nv x k: generalized force of a unit force along `direction` at each foot
    magnitudes = np.linalg.lstsq(per_foot[root], need[root], rcond=None)[0]
    torque = need - per_foot @ magnitudes
    legs = index.leg_dof_adr
    kp = model.actuator_gainprm[index.leg_actuators, 0]
    targets = data.qpos[index.leg_qpos_adr] + torque[legs] / kp
    lo = model.actuator_ctrlrange[index.leg_actuators, 0]
    hi = model.actuator_ctrlrange[index.leg_actuators, 1]
    return np.clip(targets, lo, hi)


def place_standing(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    index: ModelIndex,
    params: HuskyParams,
    ramp: RampConfig,
    path_length_m: float,
    *,
    hold: bool = True,
    thrust_world_N: np.ndarray | None = None,
) -> None:
    """Put the robot at rest in the standing pose at ``path_length_m`` (body parallel to the
    ground), leg servos holding the pose (gravity-compensated if ``hold``).

    Thrusters are off, unless ``thrust_world_N`` gives a force (world frame) to hold at the
    torso COM: then the servos' targets account for it too, but the thrust commands and EDF
    states are left for the caller to set.
    """
    centre, pitch = standing_body_pose(params, ramp, path_length_m)
    mujoco.mj_resetData(model, data)
    data.qpos[index.root_qpos_adr] = root_qpos(index.body_mode, centre, pitch)
    angles = LegKinematics(params).standing_angles_rad()
    data.qpos[index.leg_qpos_adr] = angles
    data.ctrl[index.thrust_actuators] = 0.0
    mujoco.mj_forward(model, data)
    extra = None
    if thrust_world_N is not None:
        extra = np.zeros(model.nv)
        mujoco.mj_applyFT(
            model, data, np.asarray(thrust_world_N, dtype=float), np.zeros(3),
            data.xipos[index.torso_body].copy(), index.torso_body, extra,
        )
    data.ctrl[index.leg_actuators] = hold_targets(model, data, index, extra) if hold else angles
    mujoco.mj_forward(model, data)
