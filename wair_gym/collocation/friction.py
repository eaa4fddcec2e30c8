"""Friction use of a result's GRFs: the normal and tangential force and the effective friction
coefficient of every stance sample.

GRFs and thrust are linear between knots, so along an interval a foot's normal force is linear and
its friction use stays inside the (convex) cone when both ends do. In the sagittal plane the
effective friction coefficient |t . f| / (n . f) (a ratio of two linear functions) is monotonic, so
its extremes are at the knots, which is where :func:`stance_samples` takes them; in 3-D
|f_tan| / (n . f) can peak inside an interval, and :func:`max_mu_eff_between_knots` samples it
there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wair_gym.collocation.result import CollocationResult


def _tangent(normal_xz: np.ndarray) -> np.ndarray:
    """Unit tangent (n_z, -n_x): forward on the flat, up the incline."""
    n = np.asarray(normal_xz, float)
    return np.stack([n[..., 1], -n[..., 0]], axis=-1)


@dataclass(frozen=True)
class FrictionUsage:
    """Normal and tangential force and effective friction coefficient of GRF samples."""

    normal_N: np.ndarray
    tangential_N: np.ndarray
    """Sagittal: signed, along the tangent (n_z, -n_x); 3-D: the magnitude |f - (n . f) n|."""
    mu_eff: np.ndarray
    """|tangential| / normal; inf where the normal force is not positive."""


def friction_usage(grf: np.ndarray, normal: np.ndarray) -> FrictionUsage:
    """Split GRFs along unit ground normals: sagittal [f_x, f_z] and [n_x, n_z] (..., 2), or 3-D
    world vectors (..., 3)."""
    f = np.asarray(grf, float)
    n = np.asarray(normal, float)
    f_n = np.sum(f * n, axis=-1)
    if f.shape[-1] == 3:
        f_t = np.linalg.norm(f - f_n[..., None] * n, axis=-1)
    else:
        f_t = np.sum(f * _tangent(n), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu_eff = np.where(f_n > 0.0, np.abs(f_t) / np.where(f_n > 0.0, f_n, 1.0), np.inf)
    return FrictionUsage(f_n, f_t, mu_eff)


@dataclass(frozen=True)
class StanceSamples:
    """Every (interval end, stance foot) GRF sample of a result."""

    times_s: np.ndarray
    interval: np.ndarray
    leg: np.ndarray
    grf_N: np.ndarray
    """(S, ng) world GRF (sagittal [f_x, f_z])."""
    normal: np.ndarray
    """(S, ng) ground normal under the foot (sagittal [n_x, n_z])."""
    on_incline: np.ndarray
    """(S,) the foot stands on the incline."""


def stance_samples(result: CollocationResult) -> StanceSamples:
    """GRFs of each stance foot at both ends of each interval."""
    times, interval, legs, grfs, normals, incline = [], [], [], [], [], []
    data = result.data
    axes, ground = list(result.body.axes), result.ground
    for k in range(result.n_intervals):
        left, right = result.interval_grf(k)
        for leg in np.flatnonzero(result.interval_stance[k]):
            for t, f in ((result.times_s[k], left[leg]), (result.times_s[k + 1], right[leg])):
                times.append(t)
                interval.append(k)
                legs.append(leg)
                grfs.append(f)
                normals.append(data.normal[k, leg, axes])
                c = data.contact_m[k, leg]
                incline.append(ground.on_incline(float(c[0]), float(c[1])))
    ng = result.body.ng
    return StanceSamples(
        np.array(times),
        np.array(interval, dtype=int),
        np.array(legs, dtype=int),
        np.array(grfs).reshape(-1, ng),
        np.array(normals).reshape(-1, ng),
        np.array(incline, dtype=bool),
    )


def max_mu_eff_between_knots(result: CollocationResult, samples_per_interval: int = 9) -> float:
    """Largest effective friction coefficient of the acting (piecewise-linear) GRFs at
    ``samples_per_interval`` points of every stance interval, ends included."""
    axes = list(result.body.axes)
    worst = 0.0
    for k in range(result.n_intervals):
        left, right = result.interval_grf(k)
        for leg in np.flatnonzero(result.interval_stance[k]):
            tau = np.linspace(0.0, 1.0, samples_per_interval)[:, None]
            f = (1.0 - tau) * left[leg] + tau * right[leg]
            n = np.broadcast_to(result.data.normal[k, leg, axes], f.shape)
            worst = max(worst, float(np.max(friction_usage(f, n).mu_eff)))
    return worst
