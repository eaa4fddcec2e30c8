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

from wair_gym._validation import check_positive, check_range
from wair_gym.params import GRAVITY_MPS2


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
