"""Hermite-Simpson transcription: its algebra and its measured order of accuracy."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import fsolve

from wair_gym.collocation.hermite_simpson import (
    collocation_defects,
    hermite_state,
    hermite_state_rate,
    simpson_quadrature,
)


def _forced_oscillator(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x'' + x = u with u(t) = t: x(t) = t + x0 cos t + (v0 - 1) sin t."""
    return np.array([x[1], -x[0] + u[0]])


def _logistic(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x' = x (1 - x) (nonlinear, input unused): x(t) = 1 / (1 + (1/x0 - 1) e^-t)."""
    del u
    return x * (1.0 - x)


def _march(f, x0: np.ndarray, t_end: float, n: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Integrate by solving each interval's defect for its end state; returns the end state and
    the Hermite midpoints."""
    h = t_end / n
    x = np.asarray(x0, float)
    mids = []
    for k in range(n):
        u0, u1 = np.array([k * h]), np.array([(k + 1) * h])

        def res(x1: np.ndarray, x=x, u0=u0, u1=u1) -> np.ndarray:
            return collocation_defects(f, x, x1, u0, u1, h).defect

        x1 = fsolve(res, x + h * f(x, u0), xtol=1e-12)
        mids.append(collocation_defects(f, x, x1, u0, u1, h).x_mid)
        x = x1
    return x, mids


def _slope(hs: list[float], errs: list[float]) -> float:
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0])


@pytest.mark.parametrize("case", ["oscillator", "logistic"])
def test_state_error_is_fourth_order(case: str) -> None:
    t_end = 2.0
    if case == "oscillator":
        f, x0 = _forced_oscillator, np.array([0.5, 2.0])

        def exact(t: float) -> np.ndarray:
            return np.array(
                [t + 0.5 * math.cos(t) + math.sin(t), 1 - 0.5 * math.sin(t) + math.cos(t)]
            )
    else:
        f, x0 = _logistic, np.array([0.1])

        def exact(t: float) -> np.ndarray:
            return np.array([1.0 / (1.0 + 9.0 * math.exp(-t))])

    ns = [5, 10, 20, 40]
    end_errs, mid_errs = [], []
    for n in ns:
        xe, mids = _march(f, x0, t_end, n)
        h = t_end / n
        end_errs.append(float(np.max(np.abs(xe - exact(t_end)))))
        mid_errs.append(max(float(np.max(np.abs(m - exact((k + 0.5) * h)))) for k, m in
                            enumerate(mids)))
    hs = [t_end / n for n in ns]
    assert _slope(hs, end_errs) == pytest.approx(4.0, abs=0.3)
    # The Hermite interpolant between the knots is as accurate (local error h^4).
    assert _slope(hs, mid_errs) > 3.6
    assert end_errs[-1] < 1e-6


def test_midpoint_collocation_equals_cubic_slope_condition() -> None:
    """The compressed form is the paper's: the cubic's slope at the midpoint equals f there."""
    rng = np.random.default_rng(0)
    f = _forced_oscillator
    x0, x1 = rng.normal(size=2), rng.normal(size=2)
    u0, u1 = rng.normal(size=1), rng.normal(size=1)
    h = 0.13
    iv = collocation_defects(f, x0, x1, u0, u1, h)
    f0, f1 = f(x0, u0), f(x1, u1)
    assert np.allclose(hermite_state(x0, x1, f0, f1, h, 0.5), iv.x_mid)
    slope_mid = hermite_state_rate(x0, x1, f0, f1, h, 0.5)
    # defect = x1 - x0 - h/6 (f0 + 4 f_mid + f1) = (2h/3) (cubic slope - f_mid)
    assert np.allclose(iv.defect, (2.0 * h / 3.0) * (slope_mid - iv.f_mid))
    # The cubic matches value and slope at both knots.
    assert np.allclose(hermite_state(x0, x1, f0, f1, h, 0.0), x0)
    assert np.allclose(hermite_state(x0, x1, f0, f1, h, 1.0), x1)
    assert np.allclose(hermite_state_rate(x0, x1, f0, f1, h, 0.0), f0)
    assert np.allclose(hermite_state_rate(x0, x1, f0, f1, h, 1.0), f1)


def test_works_on_casadi_symbols() -> None:
    x0, x1 = ca.SX.sym("x0", 2), ca.SX.sym("x1", 2)
    u0, u1 = ca.SX.sym("u0"), ca.SX.sym("u1")

    def f(x, u):
        return ca.vertcat(x[1], -x[0] + u)

    iv = collocation_defects(f, x0, x1, u0, u1, 0.1)
    fun = ca.Function("d", [x0, x1, u0, u1], [iv.defect])
    num = collocation_defects(
        _forced_oscillator, np.array([1.0, 2.0]), np.array([1.2, 1.9]), np.array([0.3]),
        np.array([0.4]), 0.1,
    )
    assert np.allclose(np.asarray(fun([1, 2], [1.2, 1.9], 0.3, 0.4)).ravel(), num.defect)


def test_simpson_quadrature_exact_for_squared_linear_input() -> None:
    a, b, h = 3.0, -7.0, 0.4
    # integral over [0, h] of (a + (b - a) t / h)^2 = h (a^2 + a b + b^2) / 3
    assert simpson_quadrature(a * a, (0.5 * (a + b)) ** 2, b * b, h) == pytest.approx(
        h * (a * a + a * b + b * b) / 3.0
    )
