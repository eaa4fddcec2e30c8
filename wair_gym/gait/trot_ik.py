"""Where the trot step puts a foot: the foot sphere against the ground, and the joint angles
that put a foot at a target.

:func:`ground_below` and :func:`below_ground` relate a foot centre to the ground (stance anchors,
liftoff points and footholds are ground points; the step aims the centre a radius off them).
:func:`ik` is the leg's inverse kinematics (:func:`~wair_gym.model.kinematics.ik_leg_xyz`) for a
body-frame foot target, with whether the target is reachable; a swing target out of reach falls
back to :func:`lowered_swing` (less clearance, the same progress) and, where that fails too and
its joint angles would put the foot into the ground, to :func:`partial_swing` (less progress at
the current clearance).
"""

from __future__ import annotations

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core import ground as gd
from wair_gym.gait.trot_tables import CP_FEMUR, CP_MAX_LEN, CP_MIN_LEN, CP_TIBIA, TrotArrays
from wair_gym.model.kinematics import ik_leg_xyz


# --- the foot sphere and the ground ---
@kernel
def ground_below(gp: np.ndarray, foot_r: float, p: np.ndarray) -> np.ndarray:
    """Ground contact point under a foot centre (off the centre by the radius along the
    normal, then onto the surface)."""
    n = gd.normal_at(gp, p[0], p[1])
    out = np.empty(3)
    out[0] = p[0] - foot_r * n[0]
    out[1] = p[1] - foot_r * n[1]
    out[2] = gd.height_m(gp, out[0], out[1])
    return out


@kernel
def below_ground(gp: np.ndarray, foot_r: float, p: np.ndarray) -> bool:
    """True if a foot sphere at this centre (world) would sink into the ground."""
    depth = gd.height_m(gp, p[0], p[1]) - (p[2] - foot_r)
    return depth * gd.normal_at(gp, p[0], p[1])[2] > 0.0


# --- inverse kinematics ---
@kernel
def _ik_ok(a: TrotArrays, leg: int, x: float, y: float, z: float) -> tuple[float, float, float, bool]:
    """IK of ``leg`` for the body-frame foot target (x, y, z): (HF, HS, K, reachable)."""
    cp = a.cp
    hf, hs, k, flags, _, _, _, _ = ik_leg_xyz(
        a.hip_m[leg], a.hs_offset_m[leg], a.sign_y[leg], cp[CP_FEMUR], cp[CP_TIBIA],
        a.limits_rad, cp[CP_MIN_LEN], cp[CP_MAX_LEN], x, y, z,
    )
    return hf, hs, k, flags == 0


@kernel
def _angles(hf: float, hs: float, k: float) -> np.ndarray:
    q = np.empty(3)
    q[0], q[1], q[2] = hf, hs, k
    return q


@kernel
def ik(a: TrotArrays, leg: int, foot_body: np.ndarray) -> tuple[np.ndarray, bool]:
    hf, hs, k, ok = _ik_ok(a, leg, foot_body[0], foot_body[1], foot_body[2])
    return _angles(hf, hs, k), ok


@kernel
def lowered_swing(
    a: TrotArrays, leg: int, foot_body: np.ndarray, normal_body: np.ndarray, lift_m: float
) -> tuple[np.ndarray, bool]:
    """IK of the highest reachable point between a swing target and the ground below it.

    Near its front edge the leg's workspace is low (the HS joint limit stops the femur from
    swinging further forward), so a swing apex can lie outside it; lowering the foot along the
    ground normal keeps the step's progress and gives up clearance only."""
    lo, hi = 0.0, lift_m
    f, n = foot_body, normal_body
    b0, b1, b2, ok = _ik_ok(a, leg, f[0] - hi * n[0], f[1] - hi * n[1], f[2] - hi * n[2])
    if not ok:
        return _angles(b0, b1, b2), ok
    for _ in range(8):  # lift resolved to 1/256 of the apex height
        mid = 0.5 * (lo + hi)
        q0, q1, q2, ok_mid = _ik_ok(
            a, leg, f[0] - mid * n[0], f[1] - mid * n[1], f[2] - mid * n[2]
        )
        if ok_mid:
            hi, b0, b1, b2 = mid, q0, q1, q2
        else:
            lo = mid
    return _angles(b0, b1, b2), True


@kernel
def partial_swing(
    a: TrotArrays, leg: int, foot_now_body: np.ndarray, target_body: np.ndarray
) -> tuple[np.ndarray, bool]:
    """IK of the furthest reachable point on the segment from the foot's current position to
    its swing target (body frame): the foot gets as far as the joints allow at its current
    clearance instead of being dragged. Never reported reachable."""
    p, t = foot_now_body, target_body
    b0, b1, b2, ok = _ik_ok(a, leg, p[0], p[1], p[2])
    if not ok:
        return _angles(b0, b1, b2), False
    lo, hi = 0.0, 1.0  # fraction of the way to the target: lo reachable, hi not
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        q0, q1, q2, ok_mid = _ik_ok(
            a, leg, p[0] + mid * (t[0] - p[0]), p[1] + mid * (t[1] - p[1]),
            p[2] + mid * (t[2] - p[2]),
        )
        if ok_mid:
            lo, b0, b1, b2 = mid, q0, q1, q2
        else:
            hi = mid
    return _angles(b0, b1, b2), False
