"""Hermite-Simpson transcription: the small generic piece of the paper's collocation method.

On an interval [t_k, t_k + h] the input is linear between the knot values u_k and u_{k+1}, and the
state is the cubic Hermite polynomial that matches x and dx/dt = f(x, u) at both knots (the paper's
c_0..c_3; its printed c_3 lost a "- 2 x(t_{j+1})", the correct coefficient is
c_3 = 2 x_j + h f_j - 2 x_{j+1} + h f_{j+1}). Collocation at the interval midpoint, i.e. requiring
the cubic's slope there to equal f(x_mid, u_mid), is the same as the two conditions

    x_mid = (x_k + x_{k+1}) / 2 + h / 8 (f_k - f_{k+1}),        u_mid = (u_k + u_{k+1}) / 2,
    x_{k+1} - x_k - h / 6 (f_k + 4 f_mid + f_{k+1}) = 0,        f_mid = f(x_mid, u_mid),

because the cubic's midpoint slope is 3 (x_{k+1} - x_k) / (2 h) - (f_k + f_{k+1}) / 4. That is the
Simpson rule for the state update, so the scheme integrates the states to 4th order.

The functions work on NumPy arrays and on CasADi SX/MX alike (they use arithmetic only).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

Dynamics = Callable[[Any, Any], Any]
"""f(x, u) -> dx/dt."""


@dataclass(frozen=True)
class HermiteSimpsonInterval:
    """Everything the transcription evaluates on one interval."""

    defect: Any
    """x_{k+1} - x_k - h/6 (f_k + 4 f_mid + f_{k+1}); zero on a collocated trajectory."""
    x_mid: Any
    """Hermite cubic at the interval midpoint."""
    u_mid: Any
    """Linear input at the midpoint."""
    f_k: Any
    f_mid: Any
    f_k1: Any


def collocation_defects(
    dynamics: Dynamics,
    x_k: Any,
    x_k1: Any,
    u_k: Any,
    u_k1: Any,
    h: Any,
    dynamics_end: Dynamics | None = None,
) -> HermiteSimpsonInterval:
    """Hermite-Simpson defect of one interval of length ``h`` (seconds).

    :param dynamics: f(x, u) on this interval.
    :param dynamics_end: f used at the right knot; defaults to ``dynamics``. The collocation problem
        uses the interval's own contact set at both of its ends, so this stays the default there; it
        exists for callers whose right-knot dynamics differ.
    """
    f_end = dynamics if dynamics_end is None else dynamics_end
    f_k = dynamics(x_k, u_k)
    f_k1 = f_end(x_k1, u_k1)
    x_mid = 0.5 * (x_k + x_k1) + (h / 8.0) * (f_k - f_k1)
    u_mid = 0.5 * (u_k + u_k1)
    f_mid = dynamics(x_mid, u_mid)
    defect = x_k1 - x_k - (h / 6.0) * (f_k + 4.0 * f_mid + f_k1)
    return HermiteSimpsonInterval(defect, x_mid, u_mid, f_k, f_mid, f_k1)


def simpson_quadrature(g_k: Any, g_mid: Any, g_k1: Any, h: Any) -> Any:
    """Integral of a running cost over one interval from its knot and midpoint values (exact for
    cubics, so exact for |u|^2 with u linear)."""
    return (h / 6.0) * (g_k + 4.0 * g_mid + g_k1)


def hermite_coefficients(x_k: Any, x_k1: Any, f_k: Any, f_k1: Any, h: Any) -> tuple[Any, ...]:
    """The paper's c_0..c_3 of x(t_k + tau h) = sum_j c_j tau^j, with its c_3 corrected."""
    c0 = x_k
    c1 = h * f_k
    c2 = -3.0 * x_k - 2.0 * h * f_k + 3.0 * x_k1 - h * f_k1
    c3 = 2.0 * x_k + h * f_k - 2.0 * x_k1 + h * f_k1
    return c0, c1, c2, c3


def hermite_state(x_k: Any, x_k1: Any, f_k: Any, f_k1: Any, h: Any, tau: float) -> Any:
    """The Hermite cubic at fraction ``tau`` in [0, 1] of the interval."""
    c0, c1, c2, c3 = hermite_coefficients(x_k, x_k1, f_k, f_k1, h)
    return c0 + tau * (c1 + tau * (c2 + tau * c3))


def hermite_state_rate(x_k: Any, x_k1: Any, f_k: Any, f_k1: Any, h: Any, tau: float) -> Any:
    """Time derivative of the Hermite cubic at fraction ``tau`` of the interval."""
    _, c1, c2, c3 = hermite_coefficients(x_k, x_k1, f_k, f_k1, h)
    return (c1 + tau * (2.0 * c2 + 3.0 * tau * c3)) / h
