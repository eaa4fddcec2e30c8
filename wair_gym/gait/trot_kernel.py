"""The compiled control step of :class:`~wair_gym.gait.trot.TrotController`.

:func:`trot_targets` is the whole of ``TrotController.joint_targets``: the contact schedule, the
footholds picked at liftoff, the swing curves and their inverse kinematics, the body feedback,
the friction-cone force split of the stance feet and the servo targets that realise it. The
controller class builds the arrays (:class:`TrotArrays`, :class:`TrotState`) once and passes
MuJoCo's state arrays on each call; see the class for what each part does and why.

MuJoCo quantities are recomputed here from ``data`` arrays rather than by calls into MuJoCo:

* velocity of a point p fixed to body b: ``cvel[b]`` (angular; linear at the subtree COM of b's
  root) moved to p, v = v_c + omega x (p - subtree_com[root]) (what ``mj_objectVelocity``
  does);
* the 3 x 3 block of a point Jacobian for a leg's hinges: column j is axis_j x (p - anchor_j)
  (what ``mj_jac`` gives for those dofs);
* the whole robot's COM velocity: the mass-weighted velocities of the body COMs (what
  ``mj_jacSubtreeCom`` times qvel gives).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym._compiled.views import b1_1, f8_1, f8_2, i8_1, i8_2
from wair_gym.core import ground as gd
from wair_gym.gait import kernels as gk
from wair_gym.gait.stance import stance_force_fit
from wair_gym.model.contact_pairs import foot_ground_pair
from wair_gym.model.kinematics import fk_leg, ik_leg_xyz

# cp: float parameters
CP_FOOT_R = 0
CP_MAX_TRACK = 1
CP_LAT_VGAIN = 2
CP_LAT_PGAIN = 3
CP_EARLY_FRAC = 4
CP_CONE_MARGIN = 5
CP_F_MIN = 6
CP_MOMENT_WEIGHT = 7
CP_REGULARIZATION = 8
CP_BODY_KP = 9
CP_BODY_KD = 10
CP_ATT_KP = 11
CP_ATT_KD = 12
CP_MAX_VEL_ERR = 13
CP_MU = 14
CP_COM_LEAD = 15
CP_COM_HEIGHT = 16
CP_MASS = 17
CP_FEMUR = 18
CP_TIBIA = 19
CP_MIN_LEN = 20
CP_MAX_LEN = 21
CP_GRAVITY = 22
CP_SIZE = 23
# ci: integer parameters and switches
CI_VEL_FF = 0
CI_LAT_UPDATE = 1
CI_CENTRE_ON_COM = 2
CI_PLAN_SOURCE = 3
CI_SAGITTAL = 4
CI_TORSO_BODY = 5
CI_TORSO_SITE = 6
CI_SIZE = 7

REACH_INTO_GROUND_M = 0.005
"""A stance foot not yet touching aims this far into the ground, so that it does touch."""


class TrotArrays(NamedTuple):
    """What the control step needs of the model, the legs and the controller's settings."""

    cp: np.ndarray
    """(CP_SIZE,) float parameters (``CP_*``)."""
    ci: np.ndarray
    """(CI_SIZE,) int parameters and switches (``CI_*``)."""
    hip_m: np.ndarray
    """(4, 3) hip-frontal joints, body frame."""
    hs_offset_m: np.ndarray
    """(4, 3) hip-sagittal joint from the hip-frontal joint."""
    sign_y: np.ndarray
    """(4,) side of each leg."""
    limits_rad: np.ndarray
    """(3, 2) joint ranges HF, HS, K."""
    sagittal_hips_m: np.ndarray
    """(4, 3) hip-sagittal joints, body frame."""
    leg_qpos_adr: np.ndarray
    """(4, 3) int."""
    leg_dof_adr: np.ndarray
    """(4, 3) int."""
    leg_joints: np.ndarray
    """(4, 3) int joint ids."""
    foot_sites: np.ndarray
    """(4,) int."""
    foot_site_body: np.ndarray
    """(4,) int body of each foot site (the shank)."""
    subtree_bodies: np.ndarray
    """(B,) int bodies of the robot."""
    body_rootid: np.ndarray
    """(nbody,) int."""
    body_parentid: np.ndarray
    """(nbody,) int."""
    body_dofadr: np.ndarray
    """(nbody,) int."""
    body_dofnum: np.ndarray
    """(nbody,) int."""
    leg_of_geom: np.ndarray
    """(ngeom,) int leg of a foot geom, -1 for other geoms."""
    is_ground: np.ndarray
    """(ngeom,) bool."""
    kp: np.ndarray
    """(4, 3) servo stiffness."""
    kd_over_kp: np.ndarray
    """(4, 3) servo damping over stiffness (s)."""
    ctrl_lo: np.ndarray
    """(4, 3) servo target range."""
    ctrl_hi: np.ndarray
    """(4, 3)"""


class TrotState(NamedTuple):
    """The controller's memory between control steps (arrays updated in place)."""

    in_stance: np.ndarray
    """(4,) bool: the leg was in stance at the last call."""
    interval_start_s: np.ndarray
    """(4,) start of the schedule interval of the last call."""
    anchor_m: np.ndarray
    """(4, 3) where each stance foot is held (ground point)."""
    liftoff_m: np.ndarray
    """(4, 3) where each swing started (ground point)."""
    target_m: np.ndarray
    """(4, 3) foothold of each swing (ground point)."""
    reachable: np.ndarray
    """(4,) bool: the last target of each leg was reachable."""
    early_touchdown: np.ndarray
    """(4,) bool: the swing foot landed early and is held where it landed."""
    last_forces_N: np.ndarray
    """(4, 3) stance forces asked for at the last call (world)."""
    last_call_s: np.ndarray
    """(1,) time of the last call."""


class TrotMj(NamedTuple):
    """The MjModel and MjData arrays the control step reads, each under its MuJoCo name
    (:meth:`TrotController.mj_views` fetches them by these names: ``body_mass`` from the model,
    whose torso mass domain randomisation rescales, the rest from the data)."""

    xpos: np.ndarray
    xmat: np.ndarray
    xipos: np.ndarray
    cvel: np.ndarray
    cdof: np.ndarray
    subtree_com: np.ndarray
    cinert: np.ndarray
    body_mass: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qfrc_bias: np.ndarray
    site_xpos: np.ndarray
    xaxis: np.ndarray
    xanchor: np.ndarray


TROT_MJMODEL_FIELDS: tuple[str, ...] = ("body_mass",)
"""The fields of :class:`TrotMj` that are MjModel's (the others are MjData's)."""

TROT_ARRAYS_LEN = len(TrotArrays._fields)
TROT_STATE_LEN = len(TrotState._fields)
TROT_MJ_LEN = len(TrotMj._fields)


@kernel
def trot_arrays_at(t: np.ndarray, i: int) -> TrotArrays:
    """The :class:`TrotArrays` whose fields are rows ``i``... of view table ``t``, in order."""
    return TrotArrays(
        f8_1(t, i), i8_1(t, i + 1), f8_2(t, i + 2), f8_2(t, i + 3), f8_1(t, i + 4),
        f8_2(t, i + 5), f8_2(t, i + 6), i8_2(t, i + 7), i8_2(t, i + 8), i8_2(t, i + 9),
        i8_1(t, i + 10), i8_1(t, i + 11), i8_1(t, i + 12), i8_1(t, i + 13), i8_1(t, i + 14),
        i8_1(t, i + 15), i8_1(t, i + 16), i8_1(t, i + 17), b1_1(t, i + 18), f8_2(t, i + 19),
        f8_2(t, i + 20), f8_2(t, i + 21), f8_2(t, i + 22),
    )


@kernel
def trot_state_at(t: np.ndarray, i: int) -> TrotState:
    """The :class:`TrotState` whose fields are rows ``i``... of view table ``t``, in order."""
    return TrotState(
        b1_1(t, i), f8_1(t, i + 1), f8_2(t, i + 2), f8_2(t, i + 3), f8_2(t, i + 4),
        b1_1(t, i + 5), b1_1(t, i + 6), f8_2(t, i + 7), f8_1(t, i + 8),
    )


@kernel
def trot_mj_at(t: np.ndarray, i: int) -> TrotMj:
    """The :class:`TrotMj` whose fields are rows ``i``... of view table ``t``, in order."""
    return TrotMj(
        f8_2(t, i), f8_2(t, i + 1), f8_2(t, i + 2), f8_2(t, i + 3), f8_2(t, i + 4),
        f8_2(t, i + 5), f8_2(t, i + 6), f8_1(t, i + 7), f8_1(t, i + 8), f8_1(t, i + 9),
        f8_1(t, i + 10), f8_2(t, i + 11), f8_2(t, i + 12), f8_2(t, i + 13),
    )


# --- small vector helpers ---
@kernel
def pitch_of(rot: np.ndarray) -> float:
    """Pitch (rotation about world +y) of a body rotation matrix (9,) row-major, from its x axis."""
    return math.atan2(-rot[6], rot[0])


@kernel
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@kernel
def _mat_vec(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r (9,) row-major times v."""
    out = np.empty(3)
    for i in range(3):
        out[i] = r[3 * i] * v[0] + r[3 * i + 1] * v[1] + r[3 * i + 2] * v[2]
    return out


@kernel
def _mat_t_vec(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r (9,) row-major, transposed, times v."""
    out = np.empty(3)
    for i in range(3):
        out[i] = r[i] * v[0] + r[3 + i] * v[1] + r[6 + i] * v[2]
    return out


@kernel
def _mat3_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for (3, 3) arrays (NumPy's matmul would go through BLAS for nine numbers)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


@kernel
def _set_mat_t_vec(out: np.ndarray, row: int, r: np.ndarray, x: float, y: float, z: float) -> None:
    """out[row] = r (9,) row-major, transposed, times (x, y, z)."""
    for i in range(3):
        out[row, i] = r[i] * x + r[3 + i] * y + r[6 + i] * z


@kernel
def _norm(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@kernel
def solve3(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """Solution of the 3 x 3 system a x = b by Gaussian elimination with partial pivoting (as
    LAPACK's gesv); ok is False when a pivot is exactly zero (singular)."""
    m = a.copy()
    x = b.copy()
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(m[r, c]) > abs(m[p, c]):
                p = r
        if m[p, c] == 0.0:
            return x, False
        if p != c:
            for k in range(3):
                m[c, k], m[p, k] = m[p, k], m[c, k]
            x[c], x[p] = x[p], x[c]
        for r in range(c + 1, 3):
            f = m[r, c] / m[c, c]
            for k in range(c, 3):
                m[r, k] -= f * m[c, k]
            x[r] -= f * x[c]
    for c in range(2, -1, -1):
        s = x[c]
        for k in range(c + 1, 3):
            s -= m[c, k] * x[k]
        x[c] = s / m[c, c]
    return x, True


# --- MuJoCo quantities from data arrays ---
@kernel
def _point_linear_velocity(
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    rootid: np.ndarray,
    body: int,
    px: float,
    py: float,
    pz: float,
) -> tuple[float, float, float]:
    """Linear part of :func:`_point_velocity`, on scalars."""
    c = subtree_com[rootid[body]]
    dx, dy, dz = px - c[0], py - c[1], pz - c[2]
    wx, wy, wz = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    return (
        cvel[body, 3] + (wy * dz - wz * dy),
        cvel[body, 4] + (wz * dx - wx * dz),
        cvel[body, 5] + (wx * dy - wy * dx),
    )


@kernel
def _point_velocity(
    cvel: np.ndarray, subtree_com: np.ndarray, rootid: np.ndarray, body: int, p: np.ndarray
) -> np.ndarray:
    """(6,) [angular; linear] velocity of the point p fixed to ``body`` (world axes)."""
    out = np.empty(6)
    out[0], out[1], out[2] = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    out[3], out[4], out[5] = _point_linear_velocity(cvel, subtree_com, rootid, body, p[0], p[1], p[2])
    return out


@kernel
def _body_velocities(
    cdof: np.ndarray,
    qvel: np.ndarray,
    parent: np.ndarray,
    dofadr: np.ndarray,
    dofnum: np.ndarray,
) -> np.ndarray:
    """(nbody, 6) ``cvel`` for the current ``qvel``: the dof axes ``cdof`` of the last
    position update times the velocities now, summed down the tree. ``data.cvel`` holds the
    velocities of the last ``mj_forward`` stage, one integration step older; this is what
    MuJoCo's Jacobians times ``data.qvel`` give."""
    nbody = parent.size
    out = np.zeros((nbody, 6))
    for b in range(1, nbody):
        for i in range(6):
            out[b, i] = out[parent[b], i]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            for i in range(6):
                out[b, i] += cdof[j, i] * qvel[j]
    return out


@kernel
def _leg_jacobian(
    xaxis: np.ndarray, xanchor: np.ndarray, joints: np.ndarray, p: np.ndarray
) -> np.ndarray:
    """(3, 3) d(point)/d(leg joint angles) of a point moving with the shank."""
    jac = np.empty((3, 3))
    d = np.empty(3)
    for j in range(3):
        jid = joints[j]
        for i in range(3):
            d[i] = p[i] - xanchor[jid, i]
        col = _cross(xaxis[jid], d)
        for i in range(3):
            jac[i, j] = col[i]
    return jac


# --- ground ---
@kernel
def _ground_below(gp: np.ndarray, foot_r: float, p: np.ndarray) -> np.ndarray:
    """Ground contact point under a foot centre (off the centre by the radius along the
    normal, then onto the surface)."""
    n = gd.normal_at(gp, p[0], p[1])
    out = np.empty(3)
    out[0] = p[0] - foot_r * n[0]
    out[1] = p[1] - foot_r * n[1]
    out[2] = gd.height_m(gp, out[0], out[1])
    return out


@kernel
def _below_ground(gp: np.ndarray, foot_r: float, p: np.ndarray) -> bool:
    """True if a foot sphere at this centre (world) would sink into the ground."""
    depth = gd.height_m(gp, p[0], p[1]) - (p[2] - foot_r)
    return depth * gd.normal_at(gp, p[0], p[1])[2] > 0.0


# --- IK helpers ---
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
def _ik(a: TrotArrays, leg: int, foot_body: np.ndarray) -> tuple[np.ndarray, bool]:
    hf, hs, k, ok = _ik_ok(a, leg, foot_body[0], foot_body[1], foot_body[2])
    return _angles(hf, hs, k), ok


@kernel
def _lowered_swing(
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
def _partial_swing(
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


# --- footholds ---
@kernel
def _foothold_shift_m(
    g: gk.GaitArrays,
    a: TrotArrays,
    leg: int,
    t_touchdown_s: float,
    thrust_x_N: float,
    thrust_z_N: float,
) -> float:
    """Shift of ``leg``'s foothold along the path that puts the crossing of the diagonal support
    lines where the ground force's line of action through the COM meets the ground, at
    mid-stance (see ``TrotControllerConfig.centre_footholds_on_com``); the thrust (world x and
    z, N) is the one applied now."""
    if a.ci[CI_CENTRE_ON_COM] == 0:
        return 0.0
    gp = g.gp
    t_mid_s = t_touchdown_s + 0.5 * gp[gk.GP_HALF]
    cx, cz, pitch = gk.centre_at(g, gk.body_path_length_m(gp, t_mid_s))
    com_x, _, com_z = gk._com_of(g, cx, cz, pitch)
    tilt = _ground_force_tilt_rad(a, gp, com_x, thrust_x_N, thrust_z_N)
    # Unshifted, the hip-symmetric footholds of a pair cross at the footprint (along the body's
    # down axis, as the hips' footprints) of the body point at the mean hip-sagittal x.
    hip_x = g.com_offset[0] - a.cp[CP_COM_LEAD]
    px, pz = cx + math.cos(pitch) * hip_x, cz - math.sin(pitch) * hip_x
    crossing = gd.ground_path_length_below_m(gp, px, pz, pitch)
    support = gd.ground_path_length_below_m(gp, com_x, com_z, tilt) - crossing
    return support - gk.lean_shift_m(g, leg, t_mid_s)


@kernel
def _ground_force_tilt_rad(
    a: TrotArrays, gp: np.ndarray, x: float, thrust_x_N: float, thrust_z_N: float
) -> float:
    """Angle from the vertical (towards +x) of the ground force that holds the robot against
    gravity and the thrust, F = m g e_z - f_thrust, kept inside the friction cone of the ground
    under world x (the ground cannot give more).

    Two diagonal feet make no moment about the line through them, so that line must cross the
    line of action of F through the COM; without thrust F is vertical and the line passes under
    the COM's vertical projection."""
    fx = -thrust_x_N
    fz = a.cp[CP_MASS] * a.cp[CP_GRAVITY] - thrust_z_N
    if fz <= 0.0:
        return 0.0  # the thrust lifts the robot: no support to place, keep the vertical rule
    nx, nz = gd.normal_xz(gp, x, 0.0)
    normal = math.atan2(nx, nz)
    cone = math.atan(a.cp[CP_MU])
    return min(max(math.atan2(fx, fz), normal - cone), normal + cone)


@kernel
def _lateral_target_m(
    g: gk.GaitArrays,
    a: TrotArrays,
    leg: int,
    centre: np.ndarray,
    rot: np.ndarray,
    vel: np.ndarray,
    t_s: float,
    t_touchdown_s: float,
    thrust_y_N: float,
    thrust_z_N: float,
) -> float:
    """World y of a foothold across the path: Raibert's placement about the hip,
    y_hip + v_y (t_td - t) + v_y T_stance / 2 + k_v v_y + k_p y, plus the support-line shift
    across the path (:func:`_lateral_support_shift_m`)."""
    half = 0.5 * g.gp[gk.GP_HALF]
    vy = vel[1]
    hip_y = centre[1] + _mat_vec(rot, a.sagittal_hips_m[leg])[1]
    return (
        hip_y
        + vy * (t_touchdown_s - t_s)
        + vy * half
        + a.cp[CP_LAT_VGAIN] * vy
        + a.cp[CP_LAT_PGAIN] * centre[1]
        + _lateral_support_shift_m(g, a, t_touchdown_s, thrust_y_N, thrust_z_N)
    )


@kernel
def _lateral_support_shift_m(
    g: gk.GaitArrays, a: TrotArrays, t_touchdown_s: float, thrust_y_N: float, thrust_z_N: float
) -> float:
    """Shift across the path of both feet of a pair that puts their diagonal support line
    under the point where the ground force's line of action through the COM meets the ground,
    at mid-stance: the across-the-path half of the rule of :func:`_foothold_shift_m`. The
    ground force F = m g e_z - f_thrust leans across by F_y / F_z (at most mu, the cone's
    edge), so its line meets the ground the COM's height times -F_y / F_z = f_thrust_y / F_z
    beside the COM; a thrust across the walk (which a ramp turned from it asks for) would
    otherwise tip the body about the support line. The free body always follows it, also with
    the along-the-path half off (``centre_footholds_on_com=False``, ``WairHusky3D-v2``): there the
    open-loop plan climbed 2 of 5 episodes on each of the ramps turned 15 and 20 deg from the
    walk with it, none without."""
    if a.ci[CI_SAGITTAL] != 0:
        return 0.0
    fz = a.cp[CP_MASS] * a.cp[CP_GRAVITY] - thrust_z_N
    if fz <= 0.0:
        return 0.0  # the thrust lifts the robot: no support to place
    gp = g.gp
    cx, cz, pitch = gk.centre_at(g, gk.body_path_length_m(gp, t_touchdown_s + 0.5 * gp[gk.GP_HALF]))
    com_x, com_y, com_z = gk._com_of(g, cx, cz, pitch)
    lean = min(max(thrust_y_N / fz, -a.cp[CP_MU]), a.cp[CP_MU])
    return (com_z - gd.height_m(gp, com_x, com_y)) * lean


@kernel(inline=True)
def _start_swing(
    g: gk.GaitArrays,
    a: TrotArrays,
    s: TrotState,
    site_xpos: np.ndarray,
    leg: int,
    t_s: float,
    t_touchdown_s: float,
    centre: np.ndarray,
    rot: np.ndarray,
    vel: np.ndarray,
    thrust_x_N: float,
    thrust_y_N: float,
    thrust_z_N: float,
) -> None:
    """Liftoff: remember where the foot leaves from and pick its foothold (``thrust_*``: the
    applied thrust force, world, N)."""
    gp = g.gp
    s.liftoff_m[leg] = _ground_below(gp, a.cp[CP_FOOT_R], site_xpos[a.foot_sites[leg]])
    normal = gd.normal_at(gp, centre[0], centre[1])
    speed = vel[0] * normal[2] - vel[2] * normal[0]  # along the tangent (n_z, 0, -n_x)
    pitch = pitch_of(rot)
    hip = centre + _mat_vec(rot, a.sagittal_hips_m[leg])
    hip_s = gd.ground_path_length_below_m(gp, hip[0], hip[2], pitch)
    if a.ci[CI_PLAN_SOURCE] != 0:
        # The plan's foothold for the hip where it will really be: the reference hip at
        # touchdown, moved back by how far the measured hip trails the reference now.
        lag = gk.hip_path_length_m(g, leg, t_s) - hip_s
        hip_s_touchdown = (
            gk.hip_path_length_m(g, leg, t_touchdown_s) - lag
            + _foothold_shift_m(g, a, leg, t_touchdown_s, thrust_x_N, thrust_z_N)
        )
        s.target_m[leg] = gk.select_foothold(g, leg, t_touchdown_s, hip_s_touchdown, gp[gk.GP_SPEED])
    else:
        travel = gk.body_path_length_m(gp, t_touchdown_s) - gk.body_path_length_m(gp, t_s)
        hip_s_touchdown = hip_s + travel + _foothold_shift_m(
            g, a, leg, t_touchdown_s, thrust_x_N, thrust_z_N
        )
        s.target_m[leg] = gk.select_foothold(g, leg, t_touchdown_s, hip_s_touchdown, speed)
    # The predefined footholds have the height of the walking line's profile (y = 0): on a
    # turned ramp the foothold is lifted to the surface where it is (nothing on an unturned one).
    x = s.target_m[leg, 0]
    y = _lateral_target_m(g, a, leg, centre, rot, vel, t_s, t_touchdown_s, thrust_y_N, thrust_z_N)
    s.target_m[leg, 1] = y
    s.target_m[leg, 2] += gd.cross_slope_lift_m(gp, x, 0.0, y)


# --- stance ---
@kernel
def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of a (3, 3) rotation matrix."""
    cos_a = min(max(0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0), -1.0), 1.0)
    angle = math.acos(cos_a)
    v = np.empty(3)
    v[0], v[1], v[2] = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    sn = math.sin(angle)
    if sn < 1e-9:
        return 0.5 * v  # small angles (the near-pi case does not occur in walking)
    return v * (0.5 * angle / sn)


@kernel
def _body_wrench_request(
    g: gk.GaitArrays,
    a: TrotArrays,
    t_s: float,
    centre: np.ndarray,
    rot: np.ndarray,
    omega: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    cinert: np.ndarray,
    body_mass: np.ndarray,
    thrust: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(wrench (6,) the ground must apply about the COM, the COM (3,)), world frame: weight
    less thrust, plus PD feedback towards the gait's reference."""
    cp = a.cp
    torso = a.ci[CI_TORSO_BODY]
    ref, acc_ref = gk.body_reference_and_acceleration(g, t_s)
    com = subtree_com[torso].copy()
    # The whole robot's COM velocity: the swing legs move the torso to and fro but not the
    # COM, and feeding that back would ask the ground for forces the legs' motion does not need.
    vx = vy = vz = mass = 0.0
    for b in a.subtree_bodies:
        px, py, pz = _point_linear_velocity(
            cvel, subtree_com, a.body_rootid, b, xipos[b, 0], xipos[b, 1], xipos[b, 2]
        )
        m = body_mass[b]
        mass += m
        vx += m * px
        vy += m * py
        vz += m * pz
    vel = np.empty(3)
    vel[0], vel[1], vel[2] = vx / mass, vy / mass, vz / mass
    e_p = ref[0:3] - centre
    n_p = _norm(e_p)
    if n_p > cp[CP_MAX_TRACK]:
        e_p *= cp[CP_MAX_TRACK] / n_p
    e_v = ref[9:12] - vel
    n_v = _norm(e_v)
    if n_v > cp[CP_MAX_VEL_ERR]:
        e_v *= cp[CP_MAX_VEL_ERR] / n_v
    acc = acc_ref[0:3] + cp[CP_BODY_KP] * e_p + cp[CP_BODY_KD] * e_v
    # Attitude error as a rotation vector (world axes) from the measured to the reference
    # orientation R_y(pitch_ref) rot^T; the reference has no roll or yaw.
    c, sn = math.cos(ref[12]), math.sin(ref[12])
    ry = np.zeros((3, 3))
    ry[0, 0], ry[0, 2], ry[1, 1], ry[2, 0], ry[2, 2] = c, sn, 1.0, -sn, c
    e_r = _rotation_vector(_mat3_mul(ry, rot.reshape(3, 3).T))
    alpha = np.empty(3)
    for i in range(3):
        omega_ref_i = ref[13] if i == 1 else 0.0
        pitch_acc_ref_i = acc_ref[3] if i == 1 else 0.0
        alpha[i] = (
            pitch_acc_ref_i + cp[CP_ATT_KP] * e_r[i] + cp[CP_ATT_KD] * (omega_ref_i - omega[i])
        )
    ci = np.zeros(6)
    for b in a.subtree_bodies:
        for k in range(6):
            ci[k] += cinert[b, k]
    inertia = np.empty((3, 3))
    inertia[0, 0], inertia[1, 1], inertia[2, 2] = ci[0], ci[1], ci[2]
    inertia[0, 1] = inertia[1, 0] = ci[3]
    inertia[0, 2] = inertia[2, 0] = ci[4]
    inertia[1, 2] = inertia[2, 1] = ci[5]
    f_thrust = _mat_vec(rot, thrust[0:3])
    m_thrust = _mat_vec(rot, thrust[3:6]) + _cross(xipos[torso] - com, f_thrust)
    wrench = np.empty(6)
    for i in range(3):
        wrench[i] = cp[CP_MASS] * (acc[i] + (cp[CP_GRAVITY] if i == 2 else 0.0)) - f_thrust[i]
    moment = np.empty(3)
    for i in range(3):
        moment[i] = (
            inertia[i, 0] * alpha[0] + inertia[i, 1] * alpha[1] + inertia[i, 2] * alpha[2]
        ) - m_thrust[i]
    wrench[3:6] = moment
    return wrench, com


@kernel(inline=True)
def _stance_force_targets(
    g: gk.GaitArrays,
    a: TrotArrays,
    s: TrotState,
    t_s: float,
    centre: np.ndarray,
    rot: np.ndarray,
    omega: np.ndarray,
    pushing: np.ndarray,
    hold_s: float,
    qpos: np.ndarray,
    qvel: np.ndarray,
    qfrc_bias: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    cinert: np.ndarray,
    body_mass: np.ndarray,
    site_xpos: np.ndarray,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    thrust: np.ndarray,
    targets: np.ndarray,
) -> None:
    """Servo targets of the ``pushing`` legs (written into ``targets``) that make them push with
    the fitted stance forces: tau = bias - J^T f through target q + qdot h/2 + (tau + kd qdot)/kp,
    with qdot the joint velocity that keeps the contact point still."""
    cp = a.cp
    gp = g.gp
    wrench, com = _body_wrench_request(
        g, a, t_s, centre, rot, omega, xipos, cvel, subtree_com, cinert, body_mass, thrust
    )
    k = 0
    for leg in range(4):
        if pushing[leg]:
            k += 1
    legs = np.empty(k, dtype=np.int64)
    points = np.empty((k, 3))
    normals = np.empty((k, 3))
    k = 0
    for leg in range(4):
        if pushing[leg]:
            legs[k] = leg
            points[k] = _ground_below(gp, cp[CP_FOOT_R], site_xpos[a.foot_sites[leg]])
            normals[k] = gd.normal_at(gp, points[k, 0], points[k, 1])
            k += 1
    forces = stance_force_fit(
        points, normals, com, wrench, (1.0 - cp[CP_CONE_MARGIN]) * cp[CP_MU], cp[CP_F_MIN],
        cp[CP_MOMENT_WEIGHT], cp[CP_REGULARIZATION], a.ci[CI_SAGITTAL] != 0,
    )
    for k in range(legs.size):
        leg = legs[k]
        jac = _leg_jacobian(xaxis, xanchor, a.leg_joints[leg], points[k])
        v = _point_velocity(cvel, subtree_com, a.body_rootid, a.foot_site_body[leg], points[k])
        dofs = a.leg_dof_adr[leg]
        f = forces[k]
        qdot_leg = np.empty(3)
        tau = np.empty(3)
        for j in range(3):
            qdot_leg[j] = qvel[dofs[j]]
            tau[j] = qfrc_bias[dofs[j]] - (jac[0, j] * f[0] + jac[1, j] * f[1] + jac[2, j] * f[2])
        # The joint velocity that keeps the contact point still (J_leg qdot cancels the point's
        # velocity from everything else): the servo's damping then acts on the foot's sliding.
        dq, ok = solve3(jac, v[3:6])
        qdot = qdot_leg - dq if ok else qdot_leg  # singular (stretched) leg: keep its velocity
        for j in range(3):
            kp = a.kp[leg, j]
            kd = a.kd_over_kp[leg, j] * kp
            q = qpos[a.leg_qpos_adr[leg, j]]
            targets[leg, j] = q + 0.5 * hold_s * qdot[j] + (tau[j] + kd * qdot[j]) / kp
        s.last_forces_N[leg] = f


# --- the control step ---
@kernel(inline=True)
def trot_targets(
    g: gk.GaitArrays,
    a: TrotArrays,
    s: TrotState,
    t_s: float,
    mj: TrotMj,
    contact_geoms: np.ndarray,
    thrust: np.ndarray,
) -> np.ndarray:
    """Joint position targets (4, 3) for the servos at ``t_s`` (see ``joint_targets``)."""
    xpos, xmat, xipos, cvel, cdof = mj.xpos, mj.xmat, mj.xipos, mj.cvel, mj.cdof
    subtree_com, cinert, body_mass, qpos, qvel = (
        mj.subtree_com, mj.cinert, mj.body_mass, mj.qpos, mj.qvel
    )
    qfrc_bias, site_xpos, xaxis, xanchor = mj.qfrc_bias, mj.site_xpos, mj.xaxis, mj.xanchor
    cp, ci, gp = a.cp, a.ci, g.gp
    foot_r = cp[CP_FOOT_R]
    torso = ci[CI_TORSO_BODY]
    centre = xpos[torso].copy()
    rot = xmat[torso].copy()
    site = ci[CI_TORSO_SITE]
    v6 = _point_velocity(cvel, subtree_com, a.body_rootid, torso, site_xpos[site])
    omega = v6[0:3].copy()
    vel = v6[3:6].copy()
    thrust_world = _mat_vec(rot, thrust[0:3])
    contact = np.zeros(4, dtype=np.bool_)
    for c in range(contact_geoms.shape[0]):
        leg, _ = foot_ground_pair(a.leg_of_geom, a.is_ground, contact_geoms[c, 0], contact_geoms[c, 1])
        if leg >= 0:
            contact[leg] = True
    since = t_s - s.last_call_s[0]
    hold_s = since if 0.0 < since < 1.0 else 0.0
    s.last_call_s[0] = t_s
    feet_body = np.zeros((4, 3))
    feet_vel_body = np.zeros((4, 3))
    swing_down = np.zeros((4, 3))
    swing_lift = np.zeros(4)
    stance_now = np.zeros(4, dtype=np.bool_)
    early = np.zeros(4, dtype=np.bool_)
    for leg in range(4):
        in_stance, start, end = gk.stance_interval(g, leg, t_s)
        stance_now[leg] = in_stance
        new_interval = start != s.interval_start_s[leg]
        s.interval_start_s[leg] = start
        if in_stance:
            if new_interval and not s.in_stance[leg]:
                # Touchdown: hold the foot where it is (on the ground under it), so the stance
                # leg does not drag the foot to a point it missed.
                s.anchor_m[leg] = _ground_below(gp, foot_r, site_xpos[a.foot_sites[leg]])
            s.in_stance[leg] = True
            # Until it touches, reach for the ground a little into it, the foot held still in
            # the world so that it does not land sliding.
            nx, nz = gd.normal_xz(gp, s.anchor_m[leg, 0], s.anchor_m[leg, 1])
            k = foot_r - REACH_INTO_GROUND_M
            rx = s.anchor_m[leg, 0] + k * nx - centre[0]
            ry = s.anchor_m[leg, 1] - centre[1]
            rz = s.anchor_m[leg, 2] + k * nz - centre[2]
            _set_mat_t_vec(feet_body, leg, rot, rx, ry, rz)
            _set_mat_t_vec(
                feet_vel_body, leg, rot,
                -vel[0] - (omega[1] * rz - omega[2] * ry),
                -vel[1] - (omega[2] * rx - omega[0] * rz),
                -vel[2] - (omega[0] * ry - omega[1] * rx),
            )
            continue
        s.in_stance[leg] = False
        if new_interval:
            _start_swing(
                g, a, s, site_xpos, leg, t_s, end, centre, rot, vel, thrust_world[0],
                thrust_world[1], thrust_world[2],
            )
            s.early_touchdown[leg] = False
        u = (t_s - start) / (end - start)
        if contact[leg] and (s.early_touchdown[leg] or u >= cp[CP_EARLY_FRAC]):
            # Landed before the schedule's touchdown: from here on a stance foot, held where it
            # landed, instead of being dragged along the ground to the end of its curve.
            if not s.early_touchdown[leg]:
                s.anchor_m[leg] = _ground_below(gp, foot_r, site_xpos[a.foot_sites[leg]])
                s.early_touchdown[leg] = True
            early[leg] = True
            continue
        ty = s.target_m[leg, 1]
        if ci[CI_LAT_UPDATE] != 0:
            ty = _lateral_target_m(
                g, a, leg, centre, rot, vel, t_s, end, thrust_world[1], thrust_world[2]
            )
        lo_x, lo_y, lo_z = s.liftoff_m[leg, 0], s.liftoff_m[leg, 1], s.liftoff_m[leg, 2]
        tx = s.target_m[leg, 0]
        # Moved across the path in the swing, the foothold stays on the surface (a turned ramp's
        # rises across it).
        tz = s.target_m[leg, 2] + gd.cross_slope_lift_m(gp, tx, s.target_m[leg, 1], ty)
        px, py, pz = gk.swing_point_xyz(g, lo_x, lo_y, lo_z, tx, ty, tz, u)
        n0x, n0z = gd.normal_xz(gp, lo_x, lo_y)
        n1x, n1z = gd.normal_xz(gp, tx, ty)
        nx, nz = (1.0 - u) * n0x + u * n1x, (1.0 - u) * n0z + u * n1z
        nn = math.sqrt(nx * nx + nz * nz)
        nx, ny, nz = nx / nn, 0.0, nz / nn
        rx = px + foot_r * nx - centre[0]
        ry = py + foot_r * ny - centre[1]
        rz = pz + foot_r * nz - centre[2]
        _set_mat_t_vec(feet_body, leg, rot, rx, ry, rz)
        _set_mat_t_vec(swing_down, leg, rot, nx, ny, nz)
        swing_lift[leg] = max((pz - gd.height_m(gp, px, py)) * nz, 0.0)
        du = 1e-3
        u_hi, u_lo = min(u + du, 1.0), max(u - du, 0.0)
        hx, hy, hz = gk.swing_point_xyz(g, lo_x, lo_y, lo_z, tx, ty, tz, u_hi)
        lx, ly, lz = gk.swing_point_xyz(g, lo_x, lo_y, lo_z, tx, ty, tz, u_lo)
        # The leg moves the foot relative to the body, which moves too: without the body's
        # velocity here the foot would land moving with the body.
        dt_curve = (u_hi - u_lo) * (end - start)
        fvx, fvy, fvz = (hx - lx) / dt_curve, (hy - ly) / dt_curve, (hz - lz) / dt_curve
        _set_mat_t_vec(
            feet_vel_body, leg, rot,
            fvx - vel[0] - (omega[1] * rz - omega[2] * ry),
            fvy - vel[1] - (omega[2] * rx - omega[0] * rz),
            fvz - vel[2] - (omega[0] * ry - omega[1] * rx),
        )
    pushing = np.zeros(4, dtype=np.bool_)
    for leg in range(4):
        pushing[leg] = (stance_now[leg] or early[leg]) and contact[leg]
    targets = np.zeros((4, 3))
    for leg in range(4):
        if pushing[leg]:
            continue
        q, ok = _ik(a, leg, feet_body[leg])
        if not ok and not stance_now[leg] and swing_lift[leg] > 0.0:
            q, ok = _lowered_swing(a, leg, feet_body[leg], swing_down[leg], swing_lift[leg])
        if not ok and not stance_now[leg]:
            foot = centre + _mat_vec(
                rot, fk_leg(a.hip_m[leg], a.hs_offset_m[leg], a.sign_y[leg], cp[CP_FEMUR],
                            cp[CP_TIBIA], q)
            )
            if _below_ground(gp, foot_r, foot):
                foot_now = _mat_t_vec(rot, site_xpos[a.foot_sites[leg]] - centre)
                q, ok = _partial_swing(a, leg, foot_now, feet_body[leg])
        targets[leg] = q
        s.reachable[leg] = ok
    if ci[CI_VEL_FF] != 0:
        # Planned joint velocities of the position-servoed legs: with target
        # q_des + (kd/kp + h/2) qdot_des held for h, the torque is on average
        # kp (q_des(t) - q) + kd (qdot_des - qdot) for the moving q_des(t).
        for leg in range(4):
            if pushing[leg]:
                continue
            jac = _leg_jacobian(xaxis, xanchor, a.leg_joints[leg], site_xpos[a.foot_sites[leg]])
            jac_body = _mat3_mul(rot.reshape(3, 3).T, jac)
            qdot, ok = solve3(jac_body, feet_vel_body[leg])
            if not ok:
                continue  # singular leg (fully stretched): no feedforward this step
            for j in range(3):
                targets[leg, j] += (a.kd_over_kp[leg, j] + 0.5 * hold_s) * qdot[j]
    s.last_forces_N[:] = 0.0
    any_pushing = False
    for leg in range(4):
        any_pushing = any_pushing or pushing[leg]
    if any_pushing:
        # The stance legs act on the velocities of now (see _body_velocities); the torso
        # velocity above, like the contact list, is that of the last forward stage.
        cvel_now = _body_velocities(cdof, qvel, a.body_parentid, a.body_dofadr, a.body_dofnum)
        _stance_force_targets(
            g, a, s, t_s, centre, rot, omega, pushing, hold_s, qpos, qvel, qfrc_bias, xipos,
            cvel_now, subtree_com, cinert, body_mass, site_xpos, xaxis, xanchor, thrust, targets,
        )
        for leg in range(4):
            if pushing[leg]:
                s.reachable[leg] = True
    for leg in range(4):
        for j in range(3):
            targets[leg, j] = min(max(targets[leg, j], a.ctrl_lo[leg, j]), a.ctrl_hi[leg, j])
    return targets
