"""Ground reaction forces of the stance feet that realise a body wrench inside the friction cones.

The trot's stance legs are torque sources (through their servos, see
:mod:`wair_gym.gait.trot`): each stance foot pushes on the ground with a force ``f_i`` chosen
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

from wair_gym._compiled.jit import kernel
from wair_gym.gait.stance_config import StanceForceConfig

SAGITTAL_ROWS: tuple[int, int, int] = (0, 2, 4)
"""Rows [F_x, F_z, M_y] of a 6-D wrench [F; M] that act in the sagittal plane."""

_INDEPENDENCE_FACTOR = 1e-5
"""A column enters the NNLS passive set only if its part orthogonal to the passive columns, times
this factor, still changes the norm of its part along them in floating point, i.e. exceeds about
1e-11 of it (Lawson and Hanson's test against near-linear dependence). Their 0.01 (about 1e-14) admits
columns of rank-deficient problems whose independent part is round-off, and then coefficients of
1e14 that cancel each other; scipy's nnls shows the same."""


# --- non-negative least squares (Lawson and Hanson, "Solving Least Squares Problems", ch. 23) ---
#
# The matrix is held transposed, ``at[j]`` being column j of A, so that the Householder and Givens
# updates, which act on whole columns, run over contiguous memory.


@kernel
def _householder(u: np.ndarray, p: int, m: int) -> float:
    """Turn ``u[p:m]`` into a Householder reflection that maps it onto ``u[p] e_p``: ``u[p]``
    becomes that image, ``u[p + 1:m]`` stays as the vector's tail, the returned value is the
    vector's pivot entry (0: no reflection)."""
    if p + 1 >= m:
        return 0.0
    cl = abs(u[p])
    for i in range(p + 1, m):
        cl = max(abs(u[i]), cl)
    if cl <= 0.0:
        return 0.0
    # Scaled by the largest entry so that squaring neither overflows nor underflows.
    inv = 1.0 / cl
    sm = (u[p] * inv) ** 2
    for i in range(p + 1, m):
        sm += (u[i] * inv) ** 2
    cl *= math.sqrt(sm)
    if u[p] > 0.0:
        cl = -cl
    up = u[p] - cl
    u[p] = cl
    return up


@kernel
def _apply_householder(u: np.ndarray, p: int, m: int, up: float, c: np.ndarray) -> None:
    """Apply the reflection made by :func:`_householder` (``u``, pivot entry ``up``) to ``c``."""
    if p + 1 >= m:
        return
    d = up * u[p]
    if d >= 0.0:
        return
    sm = c[p] * up
    for i in range(p + 1, m):
        sm += c[i] * u[i]
    if sm != 0.0:
        sm /= d
        c[p] += sm * up
        for i in range(p + 1, m):
            c[i] += sm * u[i]


@kernel
def _back_substitute(at: np.ndarray, index: np.ndarray, nsetp: int, z: np.ndarray) -> None:
    """Solve the passive set's triangular system in place: ``z[:nsetp]`` holds the transformed
    right-hand side on entry and the passive coefficients (in ``index`` order) on exit."""
    for ip in range(nsetp - 1, -1, -1):
        j = index[ip]
        z[ip] /= at[j, ip]
        for i in range(ip):
            z[i] -= at[j, i] * z[ip]


@kernel
def _nnls_transposed(at: np.ndarray, b: np.ndarray) -> np.ndarray:
    """NNLS for A = ``at.T``; ``at`` and ``b`` are overwritten with the transformed system."""
    n, m = at.shape
    x = np.zeros(n)
    w = np.zeros(n)
    z = np.empty(m)
    # index[:nsetp] is the passive set P in the order of the triangular factor, the rest the set
    # Z of coefficients held at zero.
    index = np.arange(n)
    nsetp = 0
    iterations = 0
    max_iterations = 3 * n
    while nsetp < n and nsetp < m:
        # The dual vector: the negative gradient of the residual for the coefficients in Z.
        for iz in range(nsetp, n):
            j = index[iz]
            sm = 0.0
            for i in range(nsetp, m):
                sm += at[j, i] * b[i]
            w[j] = sm
        # The Z coefficient of largest gradient enters P, unless its column is nearly dependent
        # on the passive ones or its new value would not be positive: then the next one.
        entering = -1
        up = 0.0
        while True:
            wmax = 0.0
            izmax = -1
            for iz in range(nsetp, n):
                j = index[iz]
                if w[j] > wmax:
                    wmax = w[j]
                    izmax = iz
            if izmax < 0:
                break
            j = index[izmax]
            saved = at[j, nsetp]
            up = _householder(at[j], nsetp, m)
            unorm = 0.0
            for i in range(nsetp):
                unorm += at[j, i] * at[j, i]
            unorm = math.sqrt(unorm)
            if (unorm + abs(at[j, nsetp]) * _INDEPENDENCE_FACTOR) - unorm > 0.0:
                for i in range(m):
                    z[i] = b[i]
                _apply_householder(at[j], nsetp, m, up, z)
                if z[nsetp] / at[j, nsetp] > 0.0:
                    entering = izmax
                    break
            at[j, nsetp] = saved
            w[j] = 0.0
        if entering < 0:
            break  # Kuhn-Tucker conditions hold
        j = index[entering]
        for i in range(m):
            b[i] = z[i]
        index[entering] = index[nsetp]
        index[nsetp] = j
        pivot = nsetp
        nsetp += 1
        for iz in range(nsetp, n):
            _apply_householder(at[j], pivot, m, up, at[index[iz]])
        for i in range(nsetp, m):
            at[j, i] = 0.0
        w[j] = 0.0
        _back_substitute(at, index, nsetp, z)

        # Step towards the least-squares solution on P; a coefficient that would turn negative
        # stops the step at zero and leaves P.
        while True:
            iterations += 1
            if iterations > max_iterations:
                raise RuntimeError("NNLS: maximum number of iterations reached")
            alpha = 2.0
            jj = -1
            for ip in range(nsetp):
                if z[ip] <= 0.0:
                    jl = index[ip]
                    den = z[ip] - x[jl]
                    # A zero denominator is 0/0 (a coefficient that just entered at zero):
                    # never the limiting one.
                    if den != 0.0:
                        t = -x[jl] / den
                        if alpha > t:
                            alpha = t
                            jj = ip
            if jj < 0:
                break
            for ip in range(nsetp):
                jl = index[ip]
                x[jl] += alpha * (z[ip] - x[jl])
            leaving = index[jj]
            while True:
                x[leaving] = 0.0
                # Drop column jj from the triangular factor and restore its shape with Givens
                # rotations of the rows below.
                for jp in range(jj + 1, nsetp):
                    ii = index[jp]
                    index[jp - 1] = ii
                    f, g = at[ii, jp - 1], at[ii, jp]
                    if abs(f) > abs(g):
                        ratio = g / f
                        root = math.sqrt(1.0 + ratio * ratio)
                        cc = math.copysign(1.0 / root, f)
                        ss = cc * ratio
                        sig = abs(f) * root
                    elif g != 0.0:
                        ratio = f / g
                        root = math.sqrt(1.0 + ratio * ratio)
                        ss = math.copysign(1.0 / root, g)
                        cc = ss * ratio
                        sig = abs(g) * root
                    else:
                        cc, ss, sig = 0.0, 1.0, 0.0
                    at[ii, jp - 1] = sig
                    at[ii, jp] = 0.0
                    for col in range(n):
                        if col != ii:
                            temp = at[col, jp - 1]
                            at[col, jp - 1] = cc * temp + ss * at[col, jp]
                            at[col, jp] = -ss * temp + cc * at[col, jp]
                    temp = b[jp - 1]
                    b[jp - 1] = cc * temp + ss * b[jp]
                    b[jp] = -ss * temp + cc * b[jp]
                nsetp -= 1
                index[nsetp] = leaving
                # Round-off can leave other passive coefficients at or below zero: they go too.
                jj = -1
                for ip in range(nsetp):
                    if x[index[ip]] <= 0.0:
                        jj = ip
                        break
                if jj < 0:
                    break
                leaving = index[jj]
            for i in range(m):
                z[i] = b[i]
            _back_substitute(at, index, nsetp, z)
        for ip in range(nsetp):
            x[index[ip]] = z[ip]
    return x


@kernel
def nnls_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x (n,) >= 0 minimising ||a x - b|| for ``a`` (m, n) and ``b`` (m,): the active-set method
    of Lawson and Hanson, as ``scipy.optimize.nnls`` (at most 3 n iterations, RuntimeError
    beyond), with a stricter test against dependent columns (see ``_INDEPENDENCE_FACTOR``).
    The inputs are not modified."""
    m, n = a.shape
    at = np.empty((n, m))
    for i in range(m):
        for j in range(n):
            at[j, i] = a[i, j]
    return _nnls_transposed(at, b.copy())


# --- the stance-force fit ------------------------------------------------------------------------


@kernel
def _cone_rays(normal: np.ndarray, mu: float, sagittal: bool) -> np.ndarray:
    """Edge rays (2 or 4, 3) of the linearised cone: see :func:`friction_cone_rays`."""
    n0, n1, n2 = normal[0], normal[1], normal[2]
    # t1: the sagittal tangent (y x n, normalised); t2 = n x t1, the tangent across the plane.
    norm = math.sqrt(n2 * n2 + n0 * n0)
    t10, t11, t12 = n2 / norm, 0.0, -n0 / norm
    rays = np.empty((2 if sagittal else 4, 3))
    rays[0, 0] = n0 + mu * t10
    rays[0, 1] = n1 + mu * t11
    rays[0, 2] = n2 + mu * t12
    rays[1, 0] = n0 - mu * t10
    rays[1, 1] = n1 - mu * t11
    rays[1, 2] = n2 - mu * t12
    if not sagittal:
        t20 = n1 * t12 - n2 * t11
        t21 = n2 * t10 - n0 * t12
        t22 = n0 * t11 - n1 * t10
        rays[2, 0] = n0 + mu * t20
        rays[2, 1] = n1 + mu * t21
        rays[2, 2] = n2 + mu * t22
        rays[3, 0] = n0 - mu * t20
        rays[3, 1] = n1 - mu * t21
        rays[3, 2] = n2 - mu * t22
    return rays


def friction_cone_rays(normal: np.ndarray, mu: float, sagittal: bool) -> np.ndarray:
    """Edge rays (k, 3) of the linearised friction cone about the unit ``normal``: n +- mu t for
    the tangent t in the sagittal (x-z) plane, and in 3-D also for the tangent across it. Every
    ray lies on the Coulomb cone |f_t| = mu f_n, so their non-negative combinations lie inside.
    """
    n = np.asarray(normal, dtype=float)
    if n.shape != (3,) or not np.isfinite(n).all() or (n[0] == 0.0 and n[2] == 0.0):
        raise ValueError(
            f"normal must be a finite 3-vector with a component in the x-z plane, got {normal!r}"
        )
    return _cone_rays(n, float(mu), bool(sagittal))


@kernel
def stance_force_fit(
    points_m: np.ndarray,
    normals: np.ndarray,
    com_m: np.ndarray,
    wrench: np.ndarray,
    mu_ctrl: float,
    f_min_N: float,
    moment_weight_per_m: float,
    regularization: float,
    sagittal: bool,
) -> np.ndarray:
    """Forces (k, 3) of the stance fit (see the module docstring and :func:`stance_forces`) for
    feet at ``points_m`` with ``normals``, moments about ``com_m``, the cones narrowed to
    ``mu_ctrl``; ``sagittal`` fits [F_x, F_z, M_y] only."""
    k = points_m.shape[0]
    n_rays = 2 if sagittal else 4
    n_fit = 3 if sagittal else 6
    n_cols = k * n_rays
    n_rows = n_fit + (3 * k if regularization > 0.0 else 0)
    # Rows: the fitted wrench components (scaled by their weights), then the regularisation of
    # each ray coefficient through its force. Columns: the cone rays, foot by foot.
    at = np.zeros((n_cols, n_rows))
    rhs = np.zeros(n_rows)
    weight = np.empty(6)
    for r in range(6):
        weight[r] = 1.0 if r < 3 else moment_weight_per_m
    base_wrench = np.zeros(6)
    col_wrench = np.empty(6)
    root_reg = math.sqrt(regularization)
    rays_all = np.empty((k, n_rays, 3))
    for i in range(k):
        d0 = points_m[i, 0] - com_m[0]
        d1 = points_m[i, 1] - com_m[1]
        d2 = points_m[i, 2] - com_m[2]
        rays = _cone_rays(normals[i], mu_ctrl, sagittal)
        rays_all[i] = rays
        # The wrench [f; d x f] of each ray, and of the minimum normal force.
        for q in range(n_rays + 1):
            if q < n_rays:
                e0, e1, e2 = rays[q, 0], rays[q, 1], rays[q, 2]
            else:
                e0 = f_min_N * normals[i, 0]
                e1 = f_min_N * normals[i, 1]
                e2 = f_min_N * normals[i, 2]
            col_wrench[0] = e0
            col_wrench[1] = e1
            col_wrench[2] = e2
            col_wrench[3] = d1 * e2 - d2 * e1
            col_wrench[4] = d2 * e0 - d0 * e2
            col_wrench[5] = d0 * e1 - d1 * e0
            if q < n_rays:
                c = i * n_rays + q
                for r in range(n_fit):
                    row = 2 * r if sagittal else r
                    at[c, r] = col_wrench[row] * weight[row]
                if regularization > 0.0:
                    at[c, n_fit + 3 * i] = root_reg * e0
                    at[c, n_fit + 3 * i + 1] = root_reg * e1
                    at[c, n_fit + 3 * i + 2] = root_reg * e2
            else:
                for r in range(6):
                    base_wrench[r] += col_wrench[r]
    for r in range(n_fit):
        row = 2 * r if sagittal else r
        rhs[r] = (wrench[row] - base_wrench[row]) * weight[row]
    beta = _nnls_transposed(at, rhs)
    forces = np.empty((k, 3))
    for i in range(k):
        for j in range(3):
            f = f_min_N * normals[i, j]
            for q in range(n_rays):
                f += rays_all[i, q, j] * beta[i * n_rays + q]
            forces[i, j] = f
    return forces


@kernel
def _stance_forces_and_wrench(
    points_m: np.ndarray,
    normals: np.ndarray,
    com_m: np.ndarray,
    wrench: np.ndarray,
    mu_ctrl: float,
    f_min_N: float,
    moment_weight_per_m: float,
    regularization: float,
    sagittal: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`stance_force_fit` with the wrench of its forces about ``com_m`` and the residual
    (requested minus produced, zero outside the sagittal rows in that mode), in one call."""
    forces = stance_force_fit(
        points_m, normals, com_m, wrench, mu_ctrl, f_min_N, moment_weight_per_m,
        regularization, sagittal,
    )
    produced = np.zeros(6)
    for i in range(forces.shape[0]):
        d0 = points_m[i, 0] - com_m[0]
        d1 = points_m[i, 1] - com_m[1]
        d2 = points_m[i, 2] - com_m[2]
        f0, f1, f2 = forces[i, 0], forces[i, 1], forces[i, 2]
        produced[0] += f0
        produced[1] += f1
        produced[2] += f2
        produced[3] += d1 * f2 - d2 * f1
        produced[4] += d2 * f0 - d0 * f2
        produced[5] += d0 * f1 - d1 * f0
    residual = np.empty(6)
    for r in range(6):
        residual[r] = wrench[r] - produced[r]
        if sagittal and r % 2 == 1:
            residual[r] = 0.0
    return forces, produced, residual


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
    com = np.asarray(com_m, dtype=float).reshape(3)
    target = np.asarray(wrench, dtype=float).reshape(6)
    k = points.shape[0]
    if k == 0:
        raise ValueError("stance_forces needs at least one stance foot, got 0")
    if norms.shape != points.shape:
        raise ValueError(f"normals must be ({k}, 3) like the contact points, got {norms.shape}")
    # One array and plain floats: per-array NumPy checks would cost several times the fit.
    if not np.isfinite(np.concatenate((points.ravel(), norms.ravel(), com, target))).all():
        raise ValueError("stance_forces needs finite contact points, normals, COM and wrench")
    normal_rows = norms.tolist()
    if not all(nx != 0.0 or nz != 0.0 for nx, _, nz in normal_rows):
        # The sagittal tangent of the cone is the normal turned in the x-z plane.
        raise ValueError(f"normals must have a component in the x-z plane, got {normal_rows}")
    forces, produced, residual = _stance_forces_and_wrench(
        points, norms, com, target, (1.0 - config.cone_margin) * float(mu),
        float(config.f_min_N), float(config.moment_weight_per_m), float(config.regularization),
        bool(sagittal),
    )
    return StanceForces(forces, produced, residual)
