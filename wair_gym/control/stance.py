"""Ground reaction forces of the stance feet that realise a body wrench inside the friction cones.

The trot's stance legs are torque sources (through their servos, see
:mod:`wair_gym.control.trot`): each stance foot pushes on the ground with a force ``f_i`` chosen
here, and the legs' joint torques follow from ``tau = -J_i^T f_i``. The forces must

* add up to the wrench the body needs (its weight less the thrust, plus the body-level feedback
  that tracks the gait's reference), about the whole-robot COM;
* each stay inside its foot's friction cone (the paper's friction_cone), with a safety margin,
  since a foot outside slides;
* each press on the ground with at least ``f_min_N`` (the paper's minimum normal force).

Written on the edge rays of each cone (a linearised cone: two rays in the sagittal plane, four in
3-D, all on the Coulomb cone so every combination lies inside it), the force of foot i is
``f_i = f_min n_i + R_i beta_i`` with ``beta_i >= 0``: inside the cone |f_t| <= mu' (f_n - f_min)
with mu' = (1 - margin) mu, a little inside the Coulomb cone itself. The constraints become
bounds and the best fit is a non-negative least-squares problem. When no admissible forces produce the whole
wrench (a slope steeper than the cones allow without thrust, or two feet asked for a moment about
the line through them), the fit gives the admissible forces closest to it: the feet hold and the
body lags its reference instead of the feet sliding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from wair_gym._validation import check_range

SAGITTAL_ROWS: tuple[int, int, int] = (0, 2, 4)
"""Rows [F_x, F_z, M_y] of a 6-D wrench [F; M] that act in the sagittal plane."""


@dataclass(frozen=True)
class StanceForceConfig:
    """Weights and limits of the stance-force fit."""

    cone_margin: float = 0.05
    """Fraction of the Coulomb cone kept in reserve: the forces stay in |f_t| <= (1 - margin) mu
    f_n, since the servos realise them only approximately."""
    f_min_N: float = 3.0
    """Smallest normal force of every stance foot (the paper's f_min): a foot that stops pressing
    loses its grip on the next disturbance."""
    moment_weight_per_m: float = 5.0
    """Weight of the moment rows against the force rows, 1/m: a moment error of 1 N m counts as a
    force error of this many N (about one over the half span of the hips)."""
    regularization: float = 1e-4
    """Weight of the squared foot forces (beyond their minimum normal force): among forces that
    fit equally well, the smallest, which for two feet are as parallel as the wrench allows, so
    that they use similar fractions of their cones."""

    def __post_init__(self) -> None:
        check_range("cone_margin", self.cone_margin, 0.0, 1.0, high_inclusive=False)
        check_range("f_min_N", self.f_min_N, 0.0, 1000.0)
        check_range("moment_weight_per_m", self.moment_weight_per_m, 0.0, 1e3)
        check_range("regularization", self.regularization, 0.0, 1.0)


def _skew(v: np.ndarray) -> np.ndarray:
    """Matrix of the cross product v x (.)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def friction_cone_rays(normal: np.ndarray, mu: float, sagittal: bool) -> np.ndarray:
    """Edge rays (k, 3) of the linearised friction cone about the unit ``normal``: n +- mu t for
    the tangent t in the sagittal (x-z) plane, and in 3-D also for the tangent across it. Every
    ray lies on the Coulomb cone |f_t| = mu f_n, so their non-negative combinations lie inside.
    """
    n = np.asarray(normal, dtype=float)
    t1 = np.array([n[2], 0.0, -n[0]])
    t1 = t1 / np.linalg.norm(t1)
    t2 = np.array([n[1] * t1[2] - n[2] * t1[1], n[2] * t1[0] - n[0] * t1[2],
                   n[0] * t1[1] - n[1] * t1[0]])  # n x t1
    tangents = [t1] if sagittal else [t1, t2]
    return np.array([n + s * mu * t for t in tangents for s in (1.0, -1.0)])


@dataclass(frozen=True)
class StanceForces:
    """The fitted stance forces."""

    forces_N: np.ndarray
    """(k, 3) force of the ground on each stance foot, world frame."""
    wrench: np.ndarray
    """(6,) the wrench [F (N); M about the COM (N m)] those forces produce."""
    residual: np.ndarray
    """(6,) requested minus produced wrench (zero rows outside the sagittal plane in that mode)."""


def stance_forces(
    contact_points_m: np.ndarray,
    normals: np.ndarray,
    com_m: np.ndarray,
    wrench: np.ndarray,
    mu: float,
    config: StanceForceConfig,
    sagittal: bool,
) -> StanceForces:
    """Stance-foot forces inside their friction cones whose wrench about ``com_m`` best fits
    ``wrench`` (see the module docstring).

    :param contact_points_m: (k, 3) contact points of the stance feet, world frame, k >= 1.
    :param normals: (k, 3) unit ground normals at those points.
    :param com_m: (3,) point the moments are taken about (the robot's COM).
    :param wrench: (6,) requested [F (N); M (N m)] of the ground on the robot, world frame.
    :param mu: Coulomb friction coefficient of the ground.
    :param config: margin, minimum normal force and weights.
    :param sagittal: fit only [F_x, F_z, M_y] with forces in the x-z plane.
    """
    points = np.asarray(contact_points_m, dtype=float).reshape(-1, 3)
    norms = np.asarray(normals, dtype=float).reshape(-1, 3)
    k = points.shape[0]
    if k == 0:
        raise ValueError("stance_forces needs at least one stance foot, got 0")
    mu_ctrl = (1.0 - config.cone_margin) * float(mu)
    # wrench = G @ stacked forces: forces add, moments are r x f about the COM.
    g = np.hstack([np.vstack([np.eye(3), _skew(p - com_m)]) for p in points])
    rows = list(SAGITTAL_ROWS) if sagittal else list(range(6))
    weight = np.array([1.0, 1.0, 1.0] + [config.moment_weight_per_m] * 3)[rows]
    rays = [friction_cone_rays(n, mu_ctrl, sagittal) for n in norms]
    n_rays = rays[0].shape[0]
    basis = np.zeros((3 * k, k * n_rays))
    for i, r in enumerate(rays):
        basis[3 * i : 3 * i + 3, i * n_rays : (i + 1) * n_rays] = r.T
    base_force = (config.f_min_N * norms).reshape(-1)
    target = np.asarray(wrench, dtype=float)
    a = (g[rows] @ basis) * weight[:, None]
    b = (target[rows] - g[rows] @ base_force) * weight
    if config.regularization > 0.0:
        a = np.vstack([a, math.sqrt(config.regularization) * basis])
        b = np.concatenate([b, np.zeros(3 * k)])
    beta, _ = nnls(a, b)
    forces = (base_force + basis @ beta).reshape(k, 3)
    produced = g @ forces.reshape(-1)
    residual = target - produced
    if sagittal:
        mask = np.zeros(6, dtype=bool)
        mask[list(SAGITTAL_ROWS)] = True
        residual = np.where(mask, residual, 0.0)
    return StanceForces(forces, produced, residual)
