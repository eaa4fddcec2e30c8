"""Rotations and leg kinematics of the HROM.

Body orientation uses Z-Y-X Euler angles, stored in the order ``(roll, pitch, yaw)``:
``R_B = R_z(yaw) R_y(pitch) R_x(roll)`` maps body-frame vectors into the world frame. Pitch is a
right-handed rotation about world +y, so with x forward and z up a nose-up body on the incline has
a *negative* pitch (pitch = -slope).

Each massless leg is the paper's spherical hip (``phi`` about the body y axis, then ``gamma`` about
the rotated x axis) followed by a prismatic length ``l``:

    p_f = p_B + R_B l_h + R_B R_y(phi) R_x(gamma) [0, 0, -l]^T

with ``p_B`` the COM and ``l_h`` the hip (frontal joint) position from the COM in body axes
(:meth:`HuskyParams.hip_positions_from_com_m`). The leg end ``p_f`` is the centre of the sphere
foot. With phi = gamma = 0 the leg points straight down the body z axis.

Every function here accepts NumPy arrays; the ``*_sx`` variants build CasADi SX expressions for the
symbolic model in :mod:`wair_gym.hrom.dynamics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wair_gym.core.params import HuskyParams
from wair_gym.core.rotations import rot_x, rot_y, rot_z
from wair_gym.core.validation import check_positive


def rotation_matrix(euler_rad: np.ndarray) -> np.ndarray:
    """Body-to-world rotation R_B for Z-Y-X Euler angles ``(roll, pitch, yaw)`` in radians."""
    roll, pitch, yaw = (float(a) for a in euler_rad)
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def euler_rate_matrix(euler_rad: np.ndarray) -> np.ndarray:
    """E(Phi) with omega_B^B = E(Phi) d/dt(roll, pitch, yaw): body-frame angular velocity."""
    roll, pitch, _ = (float(a) for a in euler_rad)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])


def rotation_matrix_sx(euler: ca.SX) -> ca.SX:
    """Symbolic R_B for Z-Y-X Euler angles ``(roll, pitch, yaw)``."""
    roll, pitch, yaw = euler[0], euler[1], euler[2]
    cr, sr = ca.cos(roll), ca.sin(roll)
    cp, sp = ca.cos(pitch), ca.sin(pitch)
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    return rz @ ry @ rx


def euler_rate_matrix_sx(euler: ca.SX) -> ca.SX:
    """Symbolic E(Phi), see :func:`euler_rate_matrix`."""
    roll, pitch = euler[0], euler[1]
    cr, sr = ca.cos(roll), ca.sin(roll)
    cp, sp = ca.cos(pitch), ca.sin(pitch)
    return ca.vertcat(
        ca.horzcat(1, 0, -sp), ca.horzcat(0, cr, sr * cp), ca.horzcat(0, -sr, cr * cp)
    )


def euler_rate_matrix_inverse_sx(euler: ca.SX) -> ca.SX:
    """Symbolic E(Phi)^-1 in closed form: d/dt(roll, pitch, yaw) = E^-1 omega_B^B."""
    roll, pitch = euler[0], euler[1]
    cr, sr = ca.cos(roll), ca.sin(roll)
    cp, tp = ca.cos(pitch), ca.tan(pitch)
    return ca.vertcat(
        ca.horzcat(1, sr * tp, cr * tp), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr / cp, cr / cp)
    )


@dataclass(frozen=True)
class LegState:
    """The paper's leg coordinates (phi_i, gamma_i, l_i) of one massless leg."""

    phi_rad: float
    """Hip rotation about the body y axis; positive swings the foot backward (-x)."""
    gamma_rad: float
    """Hip rotation about the once-rotated x axis; positive moves the foot towards +y."""
    length_m: float
    """Prismatic length from the hip frontal joint to the foot centre."""


def leg_vector_body(leg: LegState) -> np.ndarray:
    """l_f^B = R_y(phi) R_x(gamma) [0, 0, -l]: hip-to-foot-centre vector in body axes, metres."""
    return rot_y(leg.phi_rad) @ rot_x(leg.gamma_rad) @ np.array([0.0, 0.0, -leg.length_m])


def foot_position_m(
    com_m: np.ndarray, euler_rad: np.ndarray, hip_from_com_m: np.ndarray, leg: LegState
) -> np.ndarray:
    """The paper's forward kinematics: world position of the foot centre, metres."""
    r = rotation_matrix(euler_rad)
    return np.asarray(com_m, float) + r @ np.asarray(hip_from_com_m, float) + r @ leg_vector_body(
        leg
    )


def leg_state_from_foot(
    com_m: np.ndarray, euler_rad: np.ndarray, hip_from_com_m: np.ndarray, foot_m: np.ndarray
) -> LegState:
    """Inverse of :func:`foot_position_m`: the massless leg's (phi, gamma, l) that put the foot
    centre at ``foot_m``. The legs carry no dynamics of their own, so this is how the collocation
    problem recovers the paper's leg states q_L from the body pose and the pinned footholds."""
    r = rotation_matrix(euler_rad)
    d = r.T @ (np.asarray(foot_m, float) - np.asarray(com_m, float)) - np.asarray(
        hip_from_com_m, float
    )
    length = float(np.linalg.norm(d))
    check_positive("hip-to-foot distance", length)
    # From l_f = [-l cos(gamma) sin(phi), l sin(gamma), -l cos(gamma) cos(phi)].
    gamma = math.asin(max(-1.0, min(1.0, d[1] / length)))
    phi = math.atan2(-d[0], -d[2])
    return LegState(phi, gamma, length)


def hip_frontal_angle_sx(d: ca.SX, side: float, sagittal_offset_m: float) -> ca.SX:
    """The real leg's hip frontal (HF) joint angle, abduction positive, that puts the foot centre
    at ``d`` (3,) from the HF joint in body axes; ``side`` +1 for a left leg, -1 for a right one.

    Beyond the HF joint the leg is the hip sagittal joint, ``sagittal_offset_m`` outward, and a
    femur and tibia moving in the plane that joint turns in: in the body's y-z plane the foot sits
    that far out of the leg's line and h = sqrt(y^2 + z^2 - offset^2) below it, so the HF angle
    is atan2(y, -z) - atan2(side offset, h), measured outward. The HROM's own leg angle gamma
    (:func:`leg_state_from_foot`) ignores the offset.
    """
    y, z = d[1], d[2]
    h = ca.sqrt(y**2 + z**2 - sagittal_offset_m**2)
    return side * (ca.atan2(y, -z) - ca.atan2(side * sagittal_offset_m, h))


def sagittal_hip_from_com_m(params: HuskyParams) -> np.ndarray:
    """Hip *sagittal* joint positions relative to the COM in body axes with hip frontal angles at
    zero, shape (4, 3). HuskyParams measures its leg-length limits from this joint, so the
    collocation's reach constraint uses this point (the HROM's prismatic ``l`` starts at the hip
    frontal joint, 0.053 m further in)."""
    return params.sagittal_hip_positions_m() - np.asarray(params.com_offset_m)
