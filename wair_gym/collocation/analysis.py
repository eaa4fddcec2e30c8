"""Post-processing of a collocation result: friction usage, statics check, the GRFs the same motion
would need without thrust, and the numbers of ``summary.json``.

GRFs and thrust are linear between knots, so along an interval a foot's normal force is linear and
its friction use stays inside the (convex) cone when both ends do. In the sagittal plane the
effective friction coefficient |t . f| / (n . f) (a ratio of two linear functions) is monotonic, so
its extremes are at the knots, which is where they are evaluated here; in 3-D |f_tan| / (n . f) can
peak inside an interval, and :func:`max_mu_eff_between_knots` samples it there.

Everything works for both body forms (``result.body``); the no-thrust GRFs of the paper's Fig. 5
are solved per foot in the sagittal plane only (in 3-D the summary gives the net contact force the
motion would need without thrust).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.optimize import linprog

from wair_gym.collocation.hermite_simpson import collocation_defects
from wair_gym.collocation.problem import NG, CollocationResult, moment_bound_Nm
from wair_gym.core.params import EDF_NAMES, GRAVITY_MPS2, LEG_NAMES
from wair_gym.core.statics import friction_shortfall_N, minimum_static_thrust
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.hrom.kinematics import leg_state_from_foot, sagittal_hip_from_com_m
from wair_gym.model.thrusters import ThrustAllocator

NO_THRUST_CHOICE = (
    "cone-friendliest: for the planned motion with u_e = 0, the stance GRFs that produce the same "
    "net force and pitch moment, with the internal force between the two feet chosen to "
    "minimise the largest cone violation max_i(|f_t,i| - mu f_n,i) (exact minimax)"
)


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


def recomputed_max_defect(result: CollocationResult) -> float:
    """Largest Hermite-Simpson defect, evaluated again in NumPy from the returned trajectory."""
    model, body = result.model, result.body
    nq, nu = body.nq, body.nu
    worst = 0.0
    for k in range(result.n_intervals):
        contacts = result.data.contact_m[k][:, list(body.axes)]
        left, right = result.interval_grf(k)

        def f(x: np.ndarray, w: np.ndarray, contacts: np.ndarray = contacts) -> np.ndarray:
            grf = w[nu:].reshape(N_LEGS, body.ng)
            acc = model.accelerations(x[:nq], x[nq:], w[:nu], contacts, grf)
            return np.concatenate([x[nq:], acc])

        w0 = np.concatenate([result.thrust_wrench[k], left.ravel()])
        w1 = np.concatenate([result.thrust_wrench[k + 1], right.ravel()])
        h = result.times_s[k + 1] - result.times_s[k]
        iv = collocation_defects(f, result.states[k], result.states[k + 1], w0, w1, h)
        worst = max(worst, float(np.max(np.abs(iv.defect))))
    return worst


def _window_intervals(result: CollocationResult, incline: bool) -> np.ndarray:
    """Intervals where every stance foot stands on the incline (``incline``) or on the flat."""
    out = []
    ground = result.ground
    for k in range(result.n_intervals):
        legs = np.flatnonzero(result.interval_stance[k])
        on = [ground.on_incline(float(c[0]), float(c[1])) for c in result.data.contact_m[k, legs]]
        if len(on) and (all(on) if incline else not any(on)):
            out.append(k)
    return np.array(out, dtype=int)


def _window_means(
    result: CollocationResult, ks: np.ndarray
) -> tuple[np.ndarray, float, float]:
    """(time-mean thrust wrench, time-mean thrust-force norm, duration) over intervals ``ks``."""
    if ks.size == 0:
        return np.zeros(result.body.nu), 0.0, 0.0
    h = np.diff(result.times_s)[ks]
    u0, u1 = result.thrust_wrench[ks], result.thrust_wrench[ks + 1]
    mean = np.sum(h[:, None] * 0.5 * (u0 + u1), axis=0) / h.sum()
    # |f| along a linear segment is convex: sample it finely rather than trust three points.
    tau = np.linspace(0.0, 1.0, 11)
    fi = list(result.body.force_idx)
    f0, f1 = u0[:, fi], u1[:, fi]
    norms = np.linalg.norm(
        ((1 - tau)[None, :, None] * f0[:, None, :] + tau[None, :, None] * f1[:, None, :]), axis=2
    )
    mean_norm = float(np.sum(h * np.trapezoid(norms, tau, axis=1)) / h.sum())
    return mean, mean_norm, float(h.sum())


def _momentum_change(result: CollocationResult, ks: np.ndarray) -> np.ndarray:
    """Sum of COM velocity changes over the contiguous runs of intervals ``ks``, world (3,)."""
    body = result.body
    vel = [body.nq + i for i in body.position_idx]
    dv = np.zeros(3)
    if ks.size == 0:
        return dv
    runs = np.split(ks, np.flatnonzero(np.diff(ks) > 1) + 1)
    for run in runs:
        dv += body.vector_3d(result.states[run[-1] + 1, vel] - result.states[run[0], vel])
    return dv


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


def body_frame_wrench(result: CollocationResult, u: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A world wrench ``u`` as (force (3,), moment (3,)) in the body axes of state ``x``, (6,)
    (:meth:`~wair_gym.collocation.body.BodyForm.wrench_body`)."""
    return result.body.wrench_body(x, u)


def _plan_body_wrenches(result: CollocationResult, times_s: np.ndarray) -> np.ndarray:
    """(T, 6) the plan's thrust wrench at ``times_s`` in body axes at the plan's own attitude."""
    model = result.model
    return np.array(
        [body_frame_wrench(result, result.thrust_at(float(t)), result.state_at(float(t), model))
         for t in times_s]
    )


def edf_min_norm_load(result: CollocationResult) -> float:
    """Largest per-EDF thrust over its maximum when every knot's wrench is split among the four
    EDFs by the minimum-norm allocation (<= 1 means that split is realisable)."""
    alloc = ThrustAllocator(result.params)
    body = np.array(
        [body_frame_wrench(result, u, x)
         for u, x in zip(result.thrust_wrench, result.states, strict=True)]
    )
    f = (body @ alloc.pseudo_inverse.T).reshape(-1, len(EDF_NAMES), 3)
    return float(np.linalg.norm(f, axis=2).max() / result.params.max_thrust_per_edf_N)


@dataclass(frozen=True)
class EdfCommands:
    """What the four EDFs are asked for along a plan (see :func:`edf_commands`)."""

    times_s: np.ndarray
    """(T,) the knots and every interval's midpoint."""
    fraction_of_limit: np.ndarray
    """(T, 4) each EDF's thrust norm over its limit, EDF_NAMES order."""
    wrench_error: np.ndarray
    """(T,) largest component of |achieved - planned wrench| (N, N m)."""


def edf_commands(result: CollocationResult) -> EdfCommands:
    """The EDF thrusts the controllers would command along the plan, at its knots and interval
    midpoints: :meth:`~wair_gym.model.thrusters.ThrustAllocator.allocate_within_limits` of the
    planned wrench in body axes at the planned attitude. Its wrench error is where the plan asks
    more than the EDFs make."""
    t = result.times_s
    times = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])]))
    alloc = ThrustAllocator(result.params)
    allocations = [alloc.allocate_within_limits(w) for w in _plan_body_wrenches(result, times)]
    return EdfCommands(
        times,
        np.stack([a.command_fraction(alloc.max_thrust_N) for a in allocations]),
        np.array([np.max(np.abs(a.wrench_error)) for a in allocations]),
    )


def alternation_run(values: np.ndarray, threshold: float) -> int:
    """Longest run of consecutive sign alternations of the second differences of ``values`` (1-D)
    where both exceed ``threshold``.

    A knot-to-knot zigzag of amplitude A adds +-4A to the second differences, so they alternate
    even on a steep trend: a zigzag over n knots scores n - 3, a smooth signal 0, a single kink or
    step at most 2."""
    d = np.diff(np.asarray(values, float), n=2)
    alt = (d[1:] * d[:-1] < 0.0) & (np.minimum(np.abs(d[1:]), np.abs(d[:-1])) > threshold)
    best = run = 0
    for a in alt:
        run = run + 1 if a else 0
        best = max(best, run)
    return best


def _stance_runs(result: CollocationResult, leg: int) -> list[np.ndarray]:
    """Knot indices of each stance of ``leg`` (a run of intervals with the leg in stance)."""
    st = result.interval_stance[:, leg]
    runs, k = [], 0
    while k < result.n_intervals:
        if not st[k]:
            k += 1
            continue
        start = k
        while k < result.n_intervals and st[k]:
            k += 1
        runs.append(np.arange(start, k + 1))
    return runs


def grf_max_alternation_run(result: CollocationResult, threshold_N: float) -> int:
    """Longest zigzag (see :func:`alternation_run`) of any GRF component inside one stance."""
    worst = 0
    for leg in range(N_LEGS):
        for knots in _stance_runs(result, leg):
            for c in range(result.body.ng):
                worst = max(worst, alternation_run(result.grf_N[knots, leg, c], threshold_N))
    return worst


def thrust_max_alternation_run(
    result: CollocationResult, threshold_N: float, threshold_Nm: float
) -> int:
    """Longest zigzag of any thrust-wrench component over the horizon."""
    u, body = result.thrust_wrench, result.body
    return max(
        [alternation_run(u[:, i], threshold_N) for i in body.force_idx]
        + [alternation_run(u[:, i], threshold_Nm) for i in body.moment_idx]
    )


def grf_second_difference_N(result: CollocationResult) -> float:
    """Largest |f_{j+1} - 2 f_j + f_{j-1}| of a foot's knot GRFs inside one stance, N."""
    worst = 0.0
    for leg in range(N_LEGS):
        for knots in _stance_runs(result, leg):
            f = result.grf_N[knots, leg]
            if len(f) >= 3:
                worst = max(worst, float(np.max(np.abs(f[2:] - 2 * f[1:-1] + f[:-2]))))
    return worst


ZIGZAG_THRESHOLD_N = 0.5
"""Step size below which a sign change of a force's knot-to-knot step is not counted, N."""
ZIGZAG_THRESHOLD_NM = 0.05
"""The same for the thrust moment, N m."""


def leg_lengths_m(result: CollocationResult) -> np.ndarray:
    """(N + 1, 4) hip-sagittal-joint to foot-centre distances at the knots (planned feet)."""
    hips = sagittal_hip_from_com_m(result.params)
    body = result.body
    out = np.zeros((result.n_intervals + 1, N_LEGS))
    feet = result.data.foot_centre_knots_m
    for j, x in enumerate(result.states):
        hip_world = body.com(x) + hips @ body.rotation(x).T
        out[j] = np.linalg.norm(hip_world - feet[j], axis=1)
    return out


def leg_states(result: CollocationResult) -> np.ndarray:
    """(N + 1, 4, 3) the paper's leg states (phi, gamma, l) at the knots: the massless legs follow
    from the body pose and the planned foot centres (hip frontal joint to foot centre)."""
    hips = result.params.hip_positions_from_com_m()
    body = result.body
    out = np.zeros((result.n_intervals + 1, N_LEGS, 3))
    for j, x in enumerate(result.states):
        com, euler = body.com(x), body.euler(x)
        for leg in range(N_LEGS):
            s = leg_state_from_foot(com, euler, hips[leg], result.data.foot_centre_knots_m[j, leg])
            out[j, leg] = (s.phi_rad, s.gamma_rad, s.length_m)
    return out


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _no_thrust_summary(result: CollocationResult, slope_ks: np.ndarray) -> dict[str, Any]:
    """The paper's Fig. 5 numbers: what the same motion would need without thrust."""
    cfg = result.config
    net = no_thrust_net_mu_eff(result, slope_ks) if slope_ks.size else np.zeros(0)
    out: dict[str, Any] = {
        "no_thrust_net_slope_mean_mu_eff": float(np.mean(net)) if net.size else None,
        "no_thrust_net_slope_max_mu_eff": _finite(float(np.max(net))) if net.size else None,
    }
    if result.body.name != "sagittal":
        out["no_thrust_grf_choice"] = (
            "not solved per foot in 3-D: the net contact force the motion needs without thrust "
            "(no_thrust_net_*) bounds what the feet would need together"
        )
        return out
    nt = no_thrust_grfs(result)
    nt_pos = nt.usage.normal_N > 0.0
    out.update(
        {
            "no_thrust_grf_choice": NO_THRUST_CHOICE,
            "no_thrust_max_mu_eff": _finite(float(np.max(nt.usage.mu_eff[nt_pos])))
            if nt_pos.any()
            else None,
            "no_thrust_min_normal_force_N": float(np.min(nt.usage.normal_N)),
            "no_thrust_max_cone_violation_N": float(np.max(nt.cone_violation_N)),
            "no_thrust_fraction_outside_cone": float(np.mean(nt.cone_violation_N > 1e-9)),
            "no_thrust_fraction_below_f_min": float(np.mean(nt.usage.normal_N < cfg.f_min_N)),
            "no_thrust_slope_median_mu_eff": float(
                np.median(nt.usage.mu_eff[nt.on_incline & nt_pos])
            )
            if np.any(nt.on_incline & nt_pos)
            else None,
        }
    )
    return out


def hip_frontal_angles_deg(result: CollocationResult) -> np.ndarray:
    """(N + 1, 4) hip frontal joint angles of the real legs at the knots (abduction positive),
    3-D results only (:func:`wair_gym.hrom.kinematics.hip_frontal_angle_sx`)."""
    body = result.body
    if body.name == "sagittal":
        raise ValueError("hip frontal angles need a 3-D result")
    x, feet = ca.SX.sym("x", body.nx), ca.SX.sym("feet", 3 * N_LEGS)
    fun = ca.Function("hf", [x, feet], [body.hip_frontal_angles(x, result.params, feet)])
    out = np.zeros((result.n_intervals + 1, N_LEGS))
    for j, xj in enumerate(result.states):
        out[j] = np.asarray(fun(xj, result.data.foot_centre_knots_m[j].ravel())).ravel()
    return np.degrees(out)


def _frontal_summary(
    result: CollocationResult, samples: StanceSamples, lateral: np.ndarray
) -> dict[str, Any]:
    """3-D only: the lateral ground forces, the roll and yaw moments, the hip frontal angles."""
    if result.body.name == "sagittal":
        return {}
    u, x = result.thrust_wrench, result.states
    body_w = np.array([body_frame_wrench(result, ui, xi) for ui, xi in zip(u, x, strict=True)])
    grf_lateral = samples.grf_N @ lateral
    hf = hip_frontal_angles_deg(result)
    # Only the legs that stand at a knot need to reach their foothold there.
    standing = np.zeros_like(hf, dtype=bool)
    standing[:-1] |= result.interval_stance
    standing[1:] |= result.interval_stance
    ref = result.data.ref_knots
    ground = result.ground
    shifts = result.foothold_shifts_m
    return {
        "lateral_foothold_range_m": result.config.lateral_foothold_range_m,
        "lateral_foothold_shift_range_m": None
        if shifts is None or shifts.size == 0
        else [float(shifts.min()), float(shifts.max())],
        "ramp_yaw_deg": result.config.ramp_yaw_deg,
        "path_slope_deg": ground.path_slope_deg,
        "cross_slope_deg": ground.cross_slope_deg,
        "grf_lateral_range_N": [float(grf_lateral.min()), float(grf_lateral.max())],
        "grf_lateral_axis": "cross-slope, n x t (t the fall line up the incline)",
        "thrust_lateral_range_N": [float(u[:, 1].min()), float(u[:, 1].max())],
        "thrust_roll_moment_range_Nm": [float(body_w[:, 3].min()), float(body_w[:, 3].max())],
        "thrust_yaw_moment_range_Nm": [float(body_w[:, 5].min()), float(body_w[:, 5].max())],
        "thrust_max_abs_roll_moment_Nm": float(np.max(np.abs(body_w[:, 3]))),
        "thrust_max_abs_yaw_moment_Nm": float(np.max(np.abs(body_w[:, 5]))),
        "max_lateral_com_error_m": float(np.max(np.abs(x[:, 1] - ref[:, 1]))),
        "max_roll_tracking_error_deg": float(np.degrees(np.max(np.abs(x[:, 3] - ref[:, 3])))),
        "max_yaw_tracking_error_deg": float(np.degrees(np.max(np.abs(x[:, 5] - ref[:, 5])))),
        "hip_frontal_stance_range_deg": [float(hf[standing].min()), float(hf[standing].max())],
        "hip_frontal_range_deg": [float(hf.min()), float(hf.max())],
        "hip_frontal_limits_deg": list(result.params.hip_frontal_range_deg),
        "hip_frontal_note": "the real legs' hip frontal joint angle (abduction positive) that "
        "puts each foot centre where the plan has it; stance: legs on the ground at the knot",
    }


def summarize(result: CollocationResult) -> dict[str, Any]:
    """The numbers of ``summary.json`` (plain JSON types)."""
    cfg, p, body = result.config, result.params, result.body
    m = p.hrom_mass_kg
    weight = m * GRAVITY_MPS2
    mu = cfg.mu
    ground = result.ground
    # Slope axes of the incline: up its fall line, its outward normal, and across it.
    tangent, normal = ground.fall_tangent, ground.slope_normal
    lateral = np.cross(normal, tangent)

    samples = stance_samples(result)
    usage = friction_usage(samples.grf_N, samples.normal)
    edf = edf_commands(result)
    flat_ks = _window_intervals(result, incline=False)
    slope_ks = _window_intervals(result, incline=True)
    _, flat_mean_norm, _ = _window_means(result, flat_ks)
    slope_mean, slope_mean_norm, slope_dur = _window_means(result, slope_ks)
    mean_force, _ = body.wrench_world_3d(slope_mean)
    par = float(mean_force @ tangent)
    into = float(-(mean_force @ normal))
    dv = _momentum_change(result, slope_ks)
    shortfall = friction_shortfall_N(m, cfg.slope_deg, mu)
    momentum_term = (
        m * (float(dv @ tangent) - mu * float(dv @ normal)) / slope_dur if slope_dur > 0 else 0.0
    )
    lhs = par + mu * into
    rhs = shortfall + momentum_term
    analytic = minimum_static_thrust(m, cfg.slope_deg, mu)
    slope_state = (
        np.mean(result.states[slope_ks], axis=0) if slope_ks.size else result.states[0] * 0.0
    )
    body_mean = body_frame_wrench(result, slope_mean, slope_state)

    lengths = leg_lengths_m(result)
    ref = result.data.ref_knots
    pos, pitch = list(body.position_idx), body.pitch_idx
    tol = 10.0 * cfg.ipopt_tol * max(1.0, weight)

    def window(ks: np.ndarray) -> list[float] | None:
        if ks.size == 0:
            return None
        return [float(result.times_s[ks[0]]), float(result.times_s[ks[-1] + 1])]

    body_frame: dict[str, float] = {
        "forward": float(body_mean[0]),
        "up": float(body_mean[2]),
        "moment_Nm": float(body_mean[4]),
    }
    if body.name != "sagittal":
        body_frame.update(
            {
                "lateral": float(body_mean[1]),
                "roll_moment_Nm": float(body_mean[3]),
                "yaw_moment_Nm": float(body_mean[5]),
            }
        )
    slope_frame = {"parallel": par, "into_slope": into}
    if body.name != "sagittal":
        slope_frame["lateral"] = float(mean_force @ lateral)

    return {
        "body": body.name,
        "converged": bool(result.converged),
        "return_status": result.return_status,
        "message": result.message,
        "reason": None if result.converged else result.message,
        "solve_time_s": float(result.solve_time_s),
        "build_time_s": float(result.build_time_s),
        "iterations": int(result.iterations),
        "objective": _finite(result.objective),
        "n_intervals": int(result.n_intervals),
        "final_time_s": float(result.final_time_s),
        "max_defect": float(result.max_defect),
        "max_defect_recomputed": recomputed_max_defect(result),
        "mass_kg": m,
        "mass_note": "HROM body mass = whole robot (torso + four legs lumped); legs massless",
        "weight_N": weight,
        "slope_deg": cfg.slope_deg,
        "mu": mu,
        "f_min_N": cfg.f_min_N,
        "max_total_thrust_N": p.max_total_thrust_N,
        "max_mu_eff": float(np.max(usage.mu_eff)),
        "max_mu_eff_between_knots": max_mu_eff_between_knots(result),
        "min_normal_force_N": float(np.min(usage.normal_N)),
        "min_cone_margin_N": float(np.min(mu * usage.normal_N - np.abs(usage.tangential_N))),
        "grf_within_cone": bool(
            np.all(np.abs(usage.tangential_N) <= mu * usage.normal_N + tol)
            and np.all(usage.normal_N >= cfg.f_min_N - tol)
        ),
        "flat_window_s": window(flat_ks),
        "slope_window_s": window(slope_ks),
        "thrust_mean_flat_N": flat_mean_norm,
        "thrust_mean_flat_fraction_of_weight": flat_mean_norm / weight,
        "thrust_mean_slope_frame_N": slope_frame,
        "thrust_mean_slope_norm_N": float(np.linalg.norm(mean_force)),
        "thrust_slope_mean_of_norm_N": slope_mean_norm,
        "thrust_mean_slope_body_frame_N": body_frame,
        "analytic_min_thrust_N": {
            "norm": analytic.norm_N,
            "parallel": analytic.parallel_N,
            "into_slope": analytic.into_slope_N,
        },
        "thrust_slope_ratio_to_analytic_min": (
            float(np.linalg.norm(mean_force)) / analytic.norm_N if analytic.norm_N > 0 else None
        ),
        "statics_check": {
            "lhs_parallel_plus_mu_into_N": lhs,
            "friction_shortfall_N": shortfall,
            "momentum_term_N": momentum_term,
            "rhs_N": rhs,
            "satisfied": bool(lhs >= rhs - 1e-6 * weight),
        },
        **_no_thrust_summary(result, slope_ks),
        "max_abs_moment_Nm": float(np.max(np.abs(result.thrust_wrench[:, list(body.moment_idx)]))),
        "moment_bound_Nm": moment_bound_Nm(p),
        "moment_bound_note": "each moment component |m_i| <= sum_i |r_i| F_i (necessary); "
        "realisability checked by the minimum-norm allocation to the four EDFs "
        "(edf_min_norm_max_load_fraction <= 1)",
        "edf_min_norm_max_load_fraction": edf_min_norm_load(result),
        "edf_limits": bool(cfg.edf_limits),
        "edf_peak_command_fraction": dict(
            zip(EDF_NAMES, edf.fraction_of_limit.max(axis=0).tolist(), strict=True)
        ),
        "edf_max_wrench_error": float(edf.wrench_error.max()),
        "edf_note": "each EDF's largest thrust over its limit at the knots and interval "
        "midpoints, allocated within the limits as the controllers do; edf_max_wrench_error is "
        "what the EDFs then miss (N, N m); edf_plan_peak_fraction: the plan's own EDF thrusts "
        "(with edf_limits; linear between knots)",
        "edf_plan_peak_fraction": None if result.edf_thrust_N is None else dict(
            zip(EDF_NAMES, (np.linalg.norm(result.edf_thrust_N, axis=2).max(axis=0)
                            / p.max_thrust_per_edf_N).tolist(), strict=True)
        ),
        "grf_max_second_difference_N": grf_second_difference_N(result),
        "grf_max_alternation_run": grf_max_alternation_run(result, ZIGZAG_THRESHOLD_N),
        "thrust_max_alternation_run": thrust_max_alternation_run(
            result, ZIGZAG_THRESHOLD_N, ZIGZAG_THRESHOLD_NM
        ),
        "leg_length_range_m": [float(lengths.min()), float(lengths.max())],
        "leg_length_limits_m": [p.min_leg_length_m, p.max_leg_length_m],
        "max_com_tracking_error_m": float(
            np.max(np.linalg.norm(result.states[:, pos] - ref[:, pos], axis=1))
        ),
        "max_pitch_tracking_error_deg": float(
            np.degrees(np.max(np.abs(result.states[:, pitch] - ref[:, pitch])))
        ),
        **_frontal_summary(result, samples, lateral),
        "legs": list(LEG_NAMES),
    }
