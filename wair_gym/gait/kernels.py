"""Compiled geometry of the trot: the per-time functions of :class:`TrotGait`.

:class:`~wair_gym.gait.schedule.TrotGait` keeps its tables and settings in plain arrays
(:class:`GaitArrays`) and calls these kernels, and so does the compiled trot controller, which
evaluates the gait several times per leg and control step. Everything here is a function of
those arrays and of time; nothing holds state.

``gp`` is the gait's parameter vector, indexed by the ``GP_*`` constants: the ground's entries
first (:mod:`wair_gym.core.ground`, whose functions take the vector too), then the gait's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym._compiled.views import f8_1, f8_2, f8_3, i8_1
from wair_gym.core.ground import (
    GROUND_SIZE,
    ground_path_length_below_m,
    normal_xz,
)

GP_START_S, GP_SPEED, GP_CYCLE, GP_HALF, GP_SWING_HEIGHT, GP_VELOCITY_GAIN, GP_LEAN, GP_SIZE = range(
    GROUND_SIZE, GROUND_SIZE + 8
)
"""The gait's own entries of the parameter vector, after the ground's (:mod:`wair_gym.core.ground`):
the start path length, speed, cycle and stance durations, swing height, velocity gain and lean."""

DIFF_STEP_S = 1e-4
"""Base step of the reference's finite differences (velocity: 10x, acceleration: 100x)."""
BEZIER_APEX_FACTOR = 32.0 / 20.0
"""Lift of the middle Bezier control points that puts the curve's apex at swing_height: for
control points (p0, p0, p0+c n, p1+c n, p1, p1) the apex height is c * 20/32."""


class GaitArrays(NamedTuple):
    """A gait as the kernels see it."""

    gp: np.ndarray
    """(GP_SIZE,) parameters (see the ``GP_*`` indices)."""
    sigma: np.ndarray
    """(S,) arc length of the tabulated body-centre path."""
    centre_x: np.ndarray
    """(S,) body-centre x along the path."""
    centre_z: np.ndarray
    """(S,) body-centre z along the path."""
    incl: np.ndarray
    """(S,) inclination of the path (rad); the body's pitch is its negative."""
    com_offset: np.ndarray
    """(3,) COM in the body frame."""
    sagittal_hips: np.ndarray
    """(4, 3) hip-sagittal joints in the body frame."""
    pair_of_leg: np.ndarray
    """(4,) int: trot pair of each leg."""
    foothold_s: np.ndarray
    """(K,) path lengths of the predefined footholds."""
    footholds: np.ndarray
    """(4, K, 3) the predefined footholds of each leg (ground contact points)."""


GAIT_ARRAYS_LEN = len(GaitArrays._fields)


@kernel
def gait_arrays_at(t: np.ndarray, i: int) -> GaitArrays:
    """The :class:`GaitArrays` whose fields are rows ``i``... of view table ``t``
    (:class:`~wair_gym._compiled.views.ViewTable`), in field order."""
    return GaitArrays(
        f8_1(t, i), f8_1(t, i + 1), f8_1(t, i + 2), f8_1(t, i + 3), f8_1(t, i + 4),
        f8_1(t, i + 5), f8_2(t, i + 6), i8_1(t, i + 7), f8_1(t, i + 8), f8_3(t, i + 9),
    )


# --- contact schedule ---
@kernel
def phase(gp: np.ndarray, t_s: float) -> float:
    """Gait phase in [0, 1) at ``t_s``."""
    return (t_s / gp[GP_CYCLE]) % 1.0


@kernel
def stance_interval(g: GaitArrays, leg: int, t_s: float) -> tuple[bool, float, float]:
    """(in_stance, start_s, end_s) of the stance or swing interval of ``leg`` containing t_s."""
    half = g.gp[GP_HALF]
    offset = 0.0 if g.pair_of_leg[leg] == 0 else half
    k = math.floor((t_s - offset) / half)
    start = offset + k * half
    return (k % 2) == 0, start, start + half


# --- body reference ---
@kernel
def body_path_length_m(gp: np.ndarray, t_s: float) -> float:
    return gp[GP_START_S] + gp[GP_SPEED] * t_s


@kernel
def centre_at(g: GaitArrays, s_m: float) -> tuple[float, float, float]:
    """(x, z, pitch) of the body-centre reference at path length ``s_m``: ``np.interp`` of the
    three tables, sharing one search for the interval.

    The tables have some 10^4 rows at nearly even spacing, so the search starts at the row the
    mean spacing predicts and walks from there: a bisection would touch a dozen cache lines of
    a 100 kB table per lookup, several lookups per control step."""
    xp = g.sigma
    last = xp.size - 1
    if s_m <= xp[0]:
        return g.centre_x[0], g.centre_z[0], -g.incl[0]
    if s_m >= xp[last]:
        return g.centre_x[last], g.centre_z[last], -g.incl[last]
    # The interval [xp[lo], xp[lo + 1]) holding s_m (xp strictly increasing).
    lo = int((s_m - xp[0]) / (xp[last] - xp[0]) * last)
    lo = min(max(lo, 0), last - 1)
    while xp[lo] > s_m:
        lo -= 1
    while xp[lo + 1] <= s_m:
        lo += 1
    hi = lo + 1
    w = s_m - xp[lo]
    dx = xp[hi] - xp[lo]
    # NumPy's form: slope * (x - xp[j]) + fp[j].
    x = (g.centre_x[hi] - g.centre_x[lo]) / dx * w + g.centre_x[lo]
    z = (g.centre_z[hi] - g.centre_z[lo]) / dx * w + g.centre_z[lo]
    incl = (g.incl[hi] - g.incl[lo]) / dx * w + g.incl[lo]
    return x, z, -incl


@kernel
def _com_of(g: GaitArrays, x: float, z: float, pitch: float) -> tuple[float, float, float]:
    c, s = math.cos(pitch), math.sin(pitch)
    o = g.com_offset
    return x + (c * o[0] + s * o[2]), o[1], z + (-s * o[0] + c * o[2])


@kernel
def body_reference_and_acceleration(g: GaitArrays, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`body_reference`, :func:`body_acceleration`) at ``t_s``, sharing the lookup at
    ``t_s`` itself (the trot needs both every control step)."""
    gp = g.gp
    x0, z0, p0 = centre_at(g, body_path_length_m(gp, t_s))
    c0 = _com_of(g, x0, z0, p0)
    # Velocities by central differences of DIFF_STEP_S * 10.
    dt = DIFF_STEP_S * 10.0
    xm, zm, pm = centre_at(g, body_path_length_m(gp, t_s - dt))
    xp, zp, pp = centre_at(g, body_path_length_m(gp, t_s + dt))
    cxm, cym, czm = _com_of(g, xm, zm, pm)
    cxp, cyp, czp = _com_of(g, xp, zp, pp)
    ref = np.empty(14)
    ref[0], ref[1], ref[2] = x0, 0.0, z0
    ref[3], ref[4], ref[5] = c0[0], c0[1], c0[2]
    ref[6], ref[7], ref[8] = (xp - xm) / (2.0 * dt), 0.0, (zp - zm) / (2.0 * dt)
    ref[9] = (cxp - cxm) / (2.0 * dt)
    ref[10] = (cyp - cym) / (2.0 * dt)
    ref[11] = (czp - czm) / (2.0 * dt)
    ref[12] = p0
    ref[13] = (pp - pm) / (2.0 * dt)
    # Accelerations by second differences of DIFF_STEP_S * 100.
    dt2 = DIFF_STEP_S * 100.0
    xm, zm, pm = centre_at(g, body_path_length_m(gp, t_s - dt2))
    xp, zp, pp = centre_at(g, body_path_length_m(gp, t_s + dt2))
    am = _com_of(g, xm, zm, pm)
    ap = _com_of(g, xp, zp, pp)
    acc = np.empty(4)
    for i in range(3):
        acc[i] = (ap[i] - 2.0 * c0[i] + am[i]) / (dt2 * dt2)
    acc[3] = (pp - 2.0 * p0 + pm) / (dt2 * dt2)
    return ref, acc


@kernel
def body_reference(g: GaitArrays, t_s: float) -> np.ndarray:
    """(14,) reference at ``t_s``: centre (3), COM (3), centre velocity (3), COM velocity (3),
    pitch, pitch rate (velocities by central differences)."""
    return body_reference_and_acceleration(g, t_s)[0]


@kernel
def body_acceleration(g: GaitArrays, t_s: float) -> np.ndarray:
    """(4,) reference COM acceleration (3, m/s^2) and pitch acceleration (rad/s^2) at ``t_s``,
    by second differences."""
    return body_reference_and_acceleration(g, t_s)[1]


# --- footholds ---
@kernel
def _hip_footprint_s(g: GaitArrays, leg: int, t_s: float, pitch_scale: float) -> float:
    """Footprint path length of ``leg``'s reference hip at ``t_s`` along the body's down axis
    pitched by ``pitch_scale`` times the reference pitch."""
    x, z, pitch = centre_at(g, body_path_length_m(g.gp, t_s))
    h = g.sagittal_hips[leg]
    c, s = math.cos(pitch), math.sin(pitch)
    hx = x + (c * h[0] + s * h[2])
    hz = z + (-s * h[0] + c * h[2])
    return ground_path_length_below_m(g.gp, hx, hz, pitch_scale * pitch)


@kernel
def hip_path_length_m(g: GaitArrays, leg: int, t_s: float) -> float:
    """Reference ground path length below ``leg``'s hip-sagittal joint at ``t_s``."""
    return _hip_footprint_s(g, leg, t_s, 1.0)


@kernel
def lean_shift_m(g: GaitArrays, leg: int, t_s: float) -> float:
    """Posture shift of ``leg``'s foothold along the path (see ``TrotGait.lean_shift_m``)."""
    s_axis = _hip_footprint_s(g, leg, t_s, 1.0)
    s_lean = _hip_footprint_s(g, leg, t_s, 1.0 - g.gp[GP_LEAN])
    return s_lean - s_axis


@kernel
def select_foothold(
    g: GaitArrays, leg: int, t_touchdown_s: float, hip_path_length: float, body_speed_mps: float
) -> np.ndarray:
    """The velocity heuristic's predefined foothold (see ``TrotGait.select_foothold``)."""
    gp = g.gp
    half = gp[GP_HALF]
    target = (
        hip_path_length
        + 0.5 * body_speed_mps * half
        + gp[GP_VELOCITY_GAIN] * (body_speed_mps - gp[GP_SPEED])
        + lean_shift_m(g, leg, t_touchdown_s + 0.5 * half)
    )
    best, k_best = math.inf, 0
    for k in range(g.foothold_s.size):
        d = abs(g.foothold_s[k] - target)
        if d < best:  # the first of equal distances, as argmin
            best, k_best = d, k
    return g.footholds[leg, k_best].copy()


# --- swing ---
@kernel
def swing_point_xyz(
    g: GaitArrays,
    p0x: float, p0y: float, p0z: float,
    p1x: float, p1y: float, p1z: float,
    u: float,
) -> tuple[float, float, float]:
    """:func:`swing_point` on scalars (no allocation: the trot evaluates it thrice per swing
    leg and step)."""
    u = min(max(u, 0.0), 1.0)
    ax, az = normal_xz(g.gp, p0x, p0y)
    bx, bz = normal_xz(g.gp, p1x, p1y)
    nx, nz = ax + bx, az + bz
    norm = math.sqrt(nx * nx + nz * nz)
    nx, ny, nz = nx / norm, 0.0, nz / norm
    c = BEZIER_APEX_FACTOR * g.gp[GP_SWING_HEIGHT]
    v = 1.0 - u
    # Bernstein weights of the control points (p0, p0, p0 + lift, p1 + lift, p1, p1).
    b0, b1, b2 = v**5, 5.0 * u * v**4, 10.0 * u**2 * v**3
    b3, b4, b5 = 10.0 * u**3 * v**2, 5.0 * u**4 * v, u**5
    x = b0 * p0x + b1 * p0x + b2 * (p0x + c * nx) + b3 * (p1x + c * nx) + b4 * p1x + b5 * p1x
    y = b0 * p0y + b1 * p0y + b2 * (p0y + c * ny) + b3 * (p1y + c * ny) + b4 * p1y + b5 * p1y
    z = b0 * p0z + b1 * p0z + b2 * (p0z + c * nz) + b3 * (p1z + c * nz) + b4 * p1z + b5 * p1z
    return x, y, z


@kernel
def swing_point(g: GaitArrays, p0: np.ndarray, p1: np.ndarray, u: float) -> np.ndarray:
    """Point of the quintic Bezier swing from ``p0`` to ``p1`` at swing fraction ``u``: zero
    velocity at both ends, apex ``swing_height`` above the chord along the mean ground
    normal."""
    x, y, z = swing_point_xyz(g, p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], u)
    out = np.empty(3)
    out[0], out[1], out[2] = x, y, z
    return out
