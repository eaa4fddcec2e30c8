"""Quasi-static physics of a body standing on a slope with thrust.

For a body of mass m on a slope alpha with Coulomb friction mu, write the thrust in slope axes:
``a`` up the slope (parallel) and ``b`` into the slope (along minus the surface normal). The ground
force must stay in the friction cone, which needs

    a + mu * b >= m g (sin(alpha) - mu cos(alpha)).

The smallest thrust that satisfies it has norm m g (sin(alpha) - mu cos(alpha)) / sqrt(1 + mu^2)
and points along (1, mu) / sqrt(1 + mu^2) in (a, b): mostly up the slope, a little into it.
Without thrust, standing needs tan(alpha) <= mu.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wair_gym.core.params import GRAVITY_MPS2
from wair_gym.core.validation import check_finite, check_positive, check_range


@dataclass(frozen=True)
class MinimumThrust:
    """The analytic minimum static thrust on a slope."""

    norm_N: float
    """Norm of the smallest admissible thrust (0 when friction alone holds the body)."""
    parallel_N: float
    """Its component up the slope."""
    into_slope_N: float
    """Its component into the slope (along minus the surface normal)."""
    world_N: np.ndarray
    """The same vector in world axes (x forward, z up), shape (3,)."""


def friction_shortfall_N(mass_kg: float, slope_deg: float, mu: float) -> float:
    """m g (sin(alpha) - mu cos(alpha)): the up-slope force friction cannot supply (<= 0 if none)."""
    check_positive("mass_kg", mass_kg)
    check_range("slope_deg", slope_deg, 0.0, 90.0, high_inclusive=False)
    check_positive("mu", mu)
    a = math.radians(slope_deg)
    return mass_kg * GRAVITY_MPS2 * (math.sin(a) - mu * math.cos(a))


def minimum_static_thrust(mass_kg: float, slope_deg: float, mu: float) -> MinimumThrust:
    """The smallest thrust that lets a body of ``mass_kg`` stand on the slope."""
    short = friction_shortfall_N(mass_kg, slope_deg, mu)
    a = math.radians(slope_deg)
    if short <= 0.0:
        return MinimumThrust(0.0, 0.0, 0.0, np.zeros(3))
    norm = short / math.sqrt(1.0 + mu * mu)
    par = norm / math.sqrt(1.0 + mu * mu)
    into = mu * par
    tangent = np.array([math.cos(a), 0.0, math.sin(a)])
    normal = np.array([-math.sin(a), 0.0, math.cos(a)])
    return MinimumThrust(norm, par, into, par * tangent - into * normal)


def holds_without_thrust(slope_deg: float, mu: float) -> bool:
    """True if friction alone can hold a body at rest: tan(alpha) <= mu."""
    return math.tan(math.radians(slope_deg)) <= mu


def thrust_energy_lower_bound_N2s(
    mass_kg: float,
    slope_deg: float,
    mu: float,
    duration_s: float,
    velocity_change_mps: tuple[float, float] = (0.0, 0.0),
) -> float:
    """The least integral of |f_t|^2 dt (N^2 s) any controller can spend over a window of
    ``duration_s`` in which every ground contact lies on the incline.

    Newton's second law for the whole robot (body and legs: ``mass_kg`` is their total) over the
    window gives the time-mean ground force G = m dv / T - mean(f_t) - m g_vec. Every contact
    force lies in the same friction cone about the incline's normal and the cone is convex, so
    their sum and its time mean lie in it too, whatever the legs do. In slope axes (``a`` the
    mean thrust up the slope, ``b`` into it) that is

        a + mu b >= m g (sin(alpha) - mu cos(alpha)) + m (dv_t - mu dv_n) / T =: S,

    with ``velocity_change_mps`` = (dv_t, dv_n) the window's change of the COM velocity up the
    slope and along the outward normal. Since a + mu b <= sqrt(1 + mu^2) |mean f_t|
    (Cauchy-Schwarz) and the integral of |f_t|^2 is at least T |mean f_t|^2 (Jensen), the bound
    is T max(S, 0)^2 / (1 + mu^2). A robot that enters the window faster than it leaves it
    (dv_t < 0) borrows from its momentum and needs less. The window's limits are the caller's:
    while some feet stand on the flat their cone holds the weight and the bound is 0.
    """
    check_positive("duration_s", duration_s)
    dv_t = check_finite("velocity_change_mps[0]", velocity_change_mps[0])
    dv_n = check_finite("velocity_change_mps[1]", velocity_change_mps[1])
    need = friction_shortfall_N(mass_kg, slope_deg, mu) + mass_kg * (dv_t - mu * dv_n) / duration_s
    return duration_s * max(need, 0.0) ** 2 / (1.0 + mu * mu)
