"""The GRFs the planned motion would need with the thrust switched off (the paper's Fig. 5).

The motion fixes the net contact force and its moment; with two stance feet one internal force is
left free, and :func:`no_thrust_grfs` picks it to minimise the largest cone violation (sagittal
results only). For both body forms :func:`no_thrust_net_mu_eff` gives the friction the net contact
force would need, which some foot then uses at least.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from wair_gym.collocation.friction import FrictionUsage, _tangent, friction_usage
from wair_gym.collocation.problem import NG
from wair_gym.collocation.result import CollocationResult

NO_THRUST_CHOICE = (
    "cone-friendliest: for the planned motion with u_e = 0, the stance GRFs that produce the same "
    "net force and pitch moment, with the internal force between the two feet chosen to "
    "minimise the largest cone violation max_i(|f_t,i| - mu f_n,i) (exact minimax)"
)


@dataclass(frozen=True)
class NoThrustGrfs:
    """The GRFs the planned motion needs with the thrust switched off."""

    times_s: np.ndarray
    interval: np.ndarray
    leg: np.ndarray
    grf_N: np.ndarray
    normal: np.ndarray
    on_incline: np.ndarray
    usage: FrictionUsage
    cone_violation_N: np.ndarray
    """|f_t| - mu f_n (> 0: outside the cone)."""


def no_thrust_grfs(result: CollocationResult, samples_per_interval: int = 3) -> NoThrustGrfs:
    """Solve each stance pair's GRFs for the same motion with u_e = 0 (see NO_THRUST_CHOICE).

    The motion fixes the net contact force F = f_t + sum_i lambda_i and its pitch moment about the
    COM; with two feet that leaves one internal force free. Samples are the interval ends and
    midpoints (``samples_per_interval`` = 3) using the interval's own contacts. Sagittal results
    only (:func:`no_thrust_net_mu_eff` holds for both forms).
    """
    if result.body.name != "sagittal":
        raise ValueError(
            f"no_thrust_grfs solves sagittal GRFs; this result's body is {result.body.name!r}"
        )
    mu = result.config.mu
    times, intervals, legs_out, grfs, normals, incline, viol = [], [], [], [], [], [], []
    for k in range(result.n_intervals):
        legs = np.flatnonzero(result.interval_stance[k])
        if legs.size == 0:
            continue
        left, right = result.interval_grf(k)
        c = result.data.contact_m[k, legs][:, [0, 2]]
        nrm = result.data.normal[k, legs][:, [0, 2]]
        tan = _tangent(nrm)
        on = [bool(result.ramp.on_incline(float(x))) for x in result.data.contact_m[k, legs, 0]]
        for tau in np.linspace(0.0, 1.0, samples_per_interval):
            t = (1 - tau) * result.times_s[k] + tau * result.times_s[k + 1]
            u = (1 - tau) * result.thrust_wrench[k] + tau * result.thrust_wrench[k + 1]
            lam = ((1 - tau) * left + tau * right)[legs]
            if tau == 0.0:
                x = result.states[k]
            elif tau == 1.0:
                x = result.states[k + 1]
            else:
                x = result.state_at(float(t), result.model)
            d = c - x[:2]
            force = u[:2] + lam.sum(axis=0)
            moment = u[2] + np.sum(d[:, 1] * lam[:, 0] - d[:, 0] * lam[:, 1])
            new = _cone_friendliest(force, moment, d, nrm, tan, mu)
            for a, leg in enumerate(legs):
                times.append(t)
                intervals.append(k)
                legs_out.append(leg)
                grfs.append(new[a])
                normals.append(nrm[a])
                incline.append(on[a])
                viol.append(abs(tan[a] @ new[a]) - mu * (nrm[a] @ new[a]))
    grf_arr = np.array(grfs).reshape(-1, NG)
    nrm_arr = np.array(normals).reshape(-1, NG)
    return NoThrustGrfs(
        np.array(times),
        np.array(intervals, dtype=int),
        np.array(legs_out, dtype=int),
        grf_arr,
        nrm_arr,
        np.array(incline, dtype=bool),
        friction_usage(grf_arr, nrm_arr),
        np.array(viol),
    )


def _cone_friendliest(
    force: np.ndarray,
    moment: float,
    d: np.ndarray,
    nrm: np.ndarray,
    tan: np.ndarray,
    mu: float,
) -> np.ndarray:
    """GRFs (nc, 2) with sum = force and pitch moment = moment minimising max cone violation."""
    nc = d.shape[0]
    a_mat = np.zeros((3, NG * nc))
    for a in range(nc):
        a_mat[0, 2 * a] = 1.0
        a_mat[1, 2 * a + 1] = 1.0
        a_mat[2, 2 * a] = d[a, 1]
        a_mat[2, 2 * a + 1] = -d[a, 0]
    b = np.array([force[0], force[1], moment])
    particular, *_ = np.linalg.lstsq(a_mat, b, rcond=None)
    _, sv, vt = np.linalg.svd(a_mat)
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    null = vt[rank:].T
    if null.shape[1] == 0:
        return particular.reshape(nc, NG)
    # Each +-t.f_i - mu n.f_i is affine in the null-space coordinates s: minimise their maximum.
    n_s = null.shape[1]
    rows, rhs = [], []
    for a in range(nc):
        sl = slice(2 * a, 2 * a + 2)
        for sign in (1.0, -1.0):
            coef = sign * tan[a] - mu * nrm[a]
            rows.append(np.concatenate([coef @ null[sl], [-1.0]]))
            rhs.append(-(coef @ particular[sl]))
    if n_s == 1:
        return (particular + null[:, 0] * _minimax_1d(np.array(rows), np.array(rhs))).reshape(
            nc, NG
        )
    cost = np.zeros(n_s + 1)
    cost[-1] = 1.0
    res = linprog(
        cost, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=[(None, None)] * (n_s + 1),
        method="highs",
    )
    s = res.x[:n_s] if res.success else np.zeros(n_s)
    return (particular + null @ s).reshape(nc, NG)


def _minimax_1d(rows: np.ndarray, rhs: np.ndarray) -> float:
    """argmin_s max_j (slope_j s + offset_j) for rows [slope_j, -1] and rhs -offset_j.

    The optimum of a maximum of lines sits where two lines of opposite slope cross (or at the
    flattest line if none rises or none falls), so checking those crossings is exact."""
    slope, offset = rows[:, 0], -rhs
    candidates = [0.0]
    for i in range(len(slope)):
        for j in range(i + 1, len(slope)):
            if slope[i] * slope[j] < 0.0:
                candidates.append((offset[j] - offset[i]) / (slope[i] - slope[j]))
    values = [float(np.max(slope * s + offset)) for s in candidates]
    return float(candidates[int(np.argmin(values))])


def no_thrust_net_mu_eff(result: CollocationResult, ks: np.ndarray) -> np.ndarray:
    """Effective friction coefficient of the net contact force the planned motion needs with the
    thrust switched off, at the left knot of each interval ``ks`` (all stance feet on one plane
    with normal ``data.normal``): sum of the GRFs plus the thrust force, split along the normal.
    Whatever the split among the feet, some foot then uses at least this much friction (the
    feet's cones are one cone)."""
    body = result.body
    out = np.zeros(len(ks))
    for a, k in enumerate(ks):
        left, _ = result.interval_grf(int(k))
        legs = np.flatnonzero(result.interval_stance[k])
        force, _ = body.wrench_world_3d(result.thrust_wrench[k])
        net = force + body.vector_3d(left.sum(axis=0))
        n = result.data.normal[k, legs[0]]
        f_n = float(net @ n)
        out[a] = float(np.linalg.norm(net - f_n * n)) / f_n if f_n > 0.0 else math.inf
    return out
