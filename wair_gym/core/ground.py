"""The ramp's ground, compiled: height, normal and distances of the flat run-up, the incline and
its plateau, as functions of the ground's parameter vector.

One rule for the geometry: :class:`~wair_gym.core.terrain.RampConfig` and
:class:`~wair_gym.core.terrain.YawedRamp` fill the vector (``ground_params``) and call these
functions; the gait and the compiled step call them on the gait's parameter vector, which starts
with the same entries (:mod:`wair_gym.gait.kernels`).
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym._compiled.jit import kernel

(
    GP_SLOPE_X0, GP_SLOPE_X1, GP_SLOPE_RAD, GP_TAN, GP_SLOPE_LENGTH, GP_SIN, GP_COS,
    GP_YAW_COS, GP_YAW_SIN, GP_FALL_TAN, GP_FALL_RUN, GP_NORMAL_X, GP_NORMAL_Y, GP_NORMAL_Z,
    GROUND_SIZE,
) = range(15)
"""The ramp's entries: GP_SLOPE_* to GP_COS describe its profile along the walking line y = 0
(the path the body follows and the distance along the slope is measured on); GP_YAW_* to
GP_NORMAL_* the surface itself, an incline whose fall line is turned by a yaw from +x
(:class:`~wair_gym.core.terrain.YawedRamp`): the cosine and sine of that yaw, the tangent of the fall
line's inclination, the incline's horizontal run along the fall line and its unit normal. On an
unturned ramp the two descriptions are the same ramp."""


@kernel
def fall_distance_m(gp: np.ndarray, x: float, y: float) -> float:
    """Horizontal distance of the world point (x, y) from the foot line of the incline, along
    its fall line (negative before it)."""
    return (x - gp[GP_SLOPE_X0]) * gp[GP_YAW_COS] + y * gp[GP_YAW_SIN]


@kernel
def height_m(gp: np.ndarray, x: float, y: float) -> float:
    """Ground height under the world point (x, y): flat, the incline, then a plateau."""
    return min(max(fall_distance_m(gp, x, y), 0.0), gp[GP_FALL_RUN]) * gp[GP_FALL_TAN]


@kernel
def cross_slope_lift_m(gp: np.ndarray, x: float, y_from: float, y_to: float) -> float:
    """How much higher the ground is at (x, y_to) than at (x, y_from): what a foothold moved
    across the walk gains to stay on a turned ramp's surface (exactly 0 on an unturned one)."""
    return height_m(gp, x, y_to) - height_m(gp, x, y_from)


@kernel
def distance_along_slope_m(gp: np.ndarray, x: float, z: float) -> float:
    """Signed distance of a world point (x, ., z) from the foot of the incline, along its
    tangent (cos a, 0, sin a); negative before the incline."""
    return (x - gp[GP_SLOPE_X0]) * gp[GP_COS] + z * gp[GP_SIN]


@kernel
def on_incline(gp: np.ndarray, x: float, y: float) -> bool:
    """Whether the world point (x, y) lies over the incline."""
    return 0.0 <= fall_distance_m(gp, x, y) <= gp[GP_FALL_RUN]


@kernel
def normal_xz(gp: np.ndarray, x: float, y: float) -> tuple[float, float]:
    """x and z of the unit ground normal under the world point (x, y) (its y is 0 unless the
    ramp is turned; the sagittal geometry of the trot uses these two)."""
    if on_incline(gp, x, y):
        return gp[GP_NORMAL_X], gp[GP_NORMAL_Z]
    return 0.0, 1.0


@kernel
def normal_at(gp: np.ndarray, x: float, y: float) -> np.ndarray:
    """Unit ground normal under the world point (x, y)."""
    n = np.empty(3)
    if on_incline(gp, x, y):
        n[0], n[1], n[2] = gp[GP_NORMAL_X], gp[GP_NORMAL_Y], gp[GP_NORMAL_Z]
    else:
        n[0], n[1], n[2] = 0.0, 0.0, 1.0
    return n


@kernel
def path_length_m(gp: np.ndarray, x: float) -> float:
    """Ground path length from the foot of the incline of the ground point under world x."""
    x0, x1 = gp[GP_SLOPE_X0], gp[GP_SLOPE_X1]
    if x < x0:
        return x - x0
    if x <= x1:
        return (x - x0) / gp[GP_COS]
    return gp[GP_SLOPE_LENGTH] + (x - x1)


@kernel
def ground_path_length_below_m(gp: np.ndarray, px: float, pz: float, pitch_rad: float) -> float:
    """Ground path length where the body's down axis (pitched by ``pitch_rad``) through the
    point (px, ., pz) meets the ground: the footprint of a hip.

    The ground is three lines z = slope x + offset over x-ranges; the footprint is the nearest
    crossing of the ray p + lam down (lam >= 0) inside its line's range."""
    # -R_y(pitch)[:, 2]
    dx, dz = -math.sin(pitch_rad), -math.cos(pitch_rad)
    x0, x1 = gp[GP_SLOPE_X0], gp[GP_SLOPE_X1]
    m = gp[GP_TAN]
    best = math.inf
    for line in range(3):
        if line == 0:
            slope, offset, lo, hi = 0.0, 0.0, -math.inf, x0
        elif line == 1:
            slope, offset, lo, hi = m, -m * x0, x0, x1
        else:
            slope, offset, lo, hi = 0.0, height_m(gp, x1, 0.0), x1, math.inf
        den = dz - slope * dx
        if abs(den) < 1e-12:
            continue
        lam = (slope * px + offset - pz) / den
        x = px + lam * dx
        if lam >= 0.0 and lo - 1e-12 <= x <= hi + 1e-12:
            best = min(best, lam)
    if not math.isfinite(best):  # the point is under the ground: use the point itself
        return path_length_m(gp, px)
    return path_length_m(gp, px + best * dx)
