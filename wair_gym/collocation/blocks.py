"""The collocation problem's blocks: the SX functions of one interval (Hermite-Simpson defects,
midpoint reach and the interval's cost), one knot (reach, thrust norm, 3-D hip frontal angles), one
GRF's friction cone, the EDF limits at every knot and the re-timed terminal velocities.

Each is written once against :class:`~wair_gym.collocation.body.BodyForm`, so it serves both body
forms; with movable footholds (:mod:`.footholds`) the interval and knot blocks also take the
foothold shift slots. :mod:`.transcription` maps them over the horizon (:mod:`.block_assembly`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from wair_gym.collocation.block_assembly import _Block
from wair_gym.collocation.body import BodyForm, Hrom
from wair_gym.collocation.hermite_simpson import collocation_defects, simpson_quadrature
from wair_gym.core.params import EDF_NAMES, HuskyParams
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.model.thrusters import ThrustAllocator

N_WEIGHTS = 7
"""w_force, w_moment, w_track_pos, w_track_pitch, w_track_vel, w_grf_rate, w_thrust_rate."""
NF = 3 * len(EDF_NAMES)
"""The EDFs' thrust vectors at a knot (``config.edf_limits``), body axes, EDF_NAMES order, N."""
_EDF_REGULARISATION = 1e-6
"""Weight of 1/2 |f_edf|^2 per knot, 1/N^2: the wrench leaves the split among the EDFs free,
this picks the least-norm one (a ten-thousandth of the thrust cost's size, so it does not move
the plan)."""


def _foot_offsets(dy: ca.SX, w: ca.SX, shift: ca.SX) -> list[ca.SX]:
    """Displacement (3,) of each of the four feet from its two shift slots ``dy`` (8), their
    weights ``w`` (8) and the legs' shift directions ``shift`` (12)."""
    return [
        (w[2 * leg] * dy[2 * leg] + w[2 * leg + 1] * dy[2 * leg + 1]) * shift[3 * leg : 3 * leg + 3]
        for leg in range(N_LEGS)
    ]


def _interval_block_function(
    body: BodyForm, model: Hrom, hips: np.ndarray, nc: int, free_time: bool, lateral: bool = False
) -> ca.Function:
    """Defects, midpoint reach and cost of one interval with ``nc`` stance feet.

    v = [x_k, x_k1, u_k, u_k1, grf_k, grf_k1, (time scale), (shift slots (8))],
    p = [h_nominal, ref_k, ref_mid, ref_k1, stance contacts (ng each), foot centres at the
    midpoint (4 x 3), weights (N_WEIGHTS), (slot weights (8), shift directions (12), stance-to-leg
    selection (nc x 4))]; the bracketed parts with ``lateral`` footholds only.
    """
    nx, nu, ng, nq = body.nx, body.nu, body.ng, body.nq
    xk, xk1 = ca.SX.sym("xk", nx), ca.SX.sym("xk1", nx)
    uk, uk1 = ca.SX.sym("uk", nu), ca.SX.sym("uk1", nu)
    lk, lk1 = ca.SX.sym("lk", ng * nc), ca.SX.sym("lk1", ng * nc)
    scale = ca.SX.sym("scale") if free_time else ca.SX(1.0)
    h_nom = ca.SX.sym("h_nom")
    ref_k, ref_m, ref_k1 = ca.SX.sym("ref_k", nx), ca.SX.sym("ref_m", nx), ca.SX.sym("ref_k1", nx)
    cab = ca.SX.sym("contacts", ng * nc)
    foot_mid = ca.SX.sym("foot_mid", 3 * N_LEGS)
    weights = ca.SX.sym("weights", N_WEIGHTS)
    w_force, w_moment, w_pos, w_pitch, w_vel, w_rate, w_urate = (
        weights[i] for i in range(N_WEIGHTS)
    )
    h = h_nom * scale
    pos, ang = list(body.position_idx), list(body.angle_idx)
    extra_v: list[ca.SX] = []
    extra_p: list[ca.SX] = []
    contacts = [cab[ng * a : ng * a + ng] for a in range(nc)]
    feet = foot_mid
    if lateral:
        dy, w_dy = ca.SX.sym("dy", 2 * N_LEGS), ca.SX.sym("w_dy", 2 * N_LEGS)
        shift, sel = ca.SX.sym("shift", 3 * N_LEGS), ca.SX.sym("sel", N_LEGS * nc)
        w_shift = ca.SX.sym("w_shift")
        moved = _foot_offsets(dy, w_dy, shift)
        feet = foot_mid + ca.vertcat(*moved)
        # Stance foot a is leg l where sel[4 a + l] = 1 (the stance feet vary by interval).
        contacts = [
            contacts[a] + sum(sel[N_LEGS * a + leg] * moved[leg] for leg in range(N_LEGS))
            for a in range(nc)
        ]
        extra_v, extra_p = [dy], [w_dy, shift, sel, w_shift]

    # The HROM's contact columns are just points: the first nc carry this interval's feet.
    cmat = ca.SX.zeros(ng, N_LEGS)
    for a in range(nc):
        cmat[:, a] = contacts[a]

    def dyn(x: ca.SX, w: ca.SX) -> ca.SX:
        grf = ca.SX.zeros(ng, N_LEGS)
        for a in range(nc):
            grf[:, a] = w[nu + ng * a : nu + ng * a + ng]
        return model.functions.ode(x, w[:nu], cmat, grf)

    def running_cost(x: ca.SX, u: ca.SX, ref: ca.SX) -> ca.SX:
        e_pos = x[pos] - ref[pos]
        e_ang = x[ang] - ref[ang]
        # A re-timed (free final time) reference moves 1/scale times as fast.
        e_vel = x[nq:] - ref[nq:] / scale
        return (
            0.5 * w_force * body.thrust_force_sq(u)
            + 0.5 * w_moment * body.thrust_moment_sq(u)
            + 0.5 * w_pos * ca.dot(e_pos, e_pos)
            + 0.5 * w_pitch * ca.dot(e_ang, e_ang)
            + 0.5 * w_vel * ca.dot(e_vel, e_vel)
        )

    iv = collocation_defects(dyn, xk, xk1, ca.vertcat(uk, lk), ca.vertcat(uk1, lk1), h)
    cost = simpson_quadrature(
        running_cost(xk, uk, ref_k),
        running_cost(iv.x_mid, iv.u_mid[:nu], ref_m),
        running_cost(xk1, uk1, ref_k1),
        h,
    )
    du = uk1 - uk
    cost += 0.5 * w_urate * ca.dot(du, du) / h
    if nc == 2:
        # Only the internal force between the two feet (along the line joining them) is left
        # free by the dynamics; penalising its rate picks a smooth one without pulling on the
        # motion.
        e = contacts[0] - contacts[1]
        e = e / ca.norm_2(e)
        s_k = 0.5 * ca.dot(lk[0:ng] - lk[ng : 2 * ng], e)
        s_k1 = 0.5 * ca.dot(lk1[0:ng] - lk1[ng : 2 * ng], e)
        cost += 0.5 * w_rate * (s_k1 - s_k) ** 2 / h
    elif nc > 2:
        d = lk1 - lk
        cost += 0.5 * w_rate * ca.dot(d, d) / h
    if lateral:
        # 1/2 w int |dy|^2 dt over the four feet (midpoint rule): a unique choice where
        # moving a foot buys nothing (flat ground).
        across = [w_dy[2 * leg] * dy[2 * leg] + w_dy[2 * leg + 1] * dy[2 * leg + 1]
                  for leg in range(N_LEGS)]
        cost += 0.5 * w_shift * h * ca.sumsqr(ca.vertcat(*across))
    reach = body.reach_sq(iv.x_mid, hips, feet)
    v = [xk, xk1, uk, uk1, lk, lk1] + ([scale] if free_time else []) + extra_v
    p = [h_nom, ref_k, ref_m, ref_k1, cab, foot_mid, weights, *extra_p]
    return ca.Function(
        f"interval_{body.name}_{nc}", [ca.vertcat(*v), ca.vertcat(*p)],
        [ca.vertcat(iv.defect, reach), cost],
    )


def _knot_block_function(
    body: BodyForm, hips: np.ndarray, params: HuskyParams | None = None, lateral: bool = False
) -> ca.Function:
    """Reach of the four legs and the squared thrust norm at a knot, and (``params`` given, 3-D)
    the four hip frontal joint angles: v = [x, u, (shift slots (8) with ``lateral``
    footholds)], p = [feet (12), (slot weights (8), shift directions (12))]."""
    x, u = ca.SX.sym("x", body.nx), ca.SX.sym("u", body.nu)
    feet = ca.SX.sym("feet", 3 * N_LEGS)
    v, p, moved = [x, u], [feet], feet
    if lateral:
        dy, w_dy = ca.SX.sym("dy", 2 * N_LEGS), ca.SX.sym("w_dy", 2 * N_LEGS)
        shift = ca.SX.sym("shift", 3 * N_LEGS)
        moved = feet + ca.vertcat(*_foot_offsets(dy, w_dy, shift))
        v, p = [x, u, dy], [feet, w_dy, shift]
    g = ca.vertcat(body.reach_sq(x, hips, moved), body.thrust_force_sq(u))
    if params is not None:
        g = ca.vertcat(g, body.hip_frontal_angles(x, params, moved))
    return ca.Function("knot", [ca.vertcat(*v), ca.vertcat(*p)], [g, ca.SX(0.0)])


def _cone_block_function(body: BodyForm) -> ca.Function:
    """Friction-cone rows and the normal force n.f of one GRF (see
    :meth:`BodyForm.cone`): v = f (ng), p = [n (ng), mu]."""
    f, p = ca.SX.sym("f", body.ng), ca.SX.sym("p", body.ng + 1)
    return ca.Function("cone", [f, p], [body.cone(f, p[: body.ng], p[body.ng]), ca.SX(0.0)])


def _edf_limit_block(
    body: BodyForm, x_idx: np.ndarray, u_idx: np.ndarray, edf_idx: np.ndarray,
    params: HuskyParams, knot_times_s: list[float],
) -> _Block:
    """The EDF limits at every knot: rows ``w_body - A f`` (6, kind "edf_wrench", zero) and
    ``|f_i|^2`` (4, kind "edf_limit", at most F_i^2), with ``w_body`` the wrench in body axes
    (:meth:`BodyForm.wrench_body_sx`), A the EDFs' allocation matrix
    (:class:`~wair_gym.model.thrusters.ThrustAllocator`) and f their body-frame thrusts.
    v = [orientation (pitch; or roll, pitch, yaw), u (nu), f (NF)], no parameters (the EDF
    levers are part of the structure)."""
    na = len(body.angle_idx)
    angles, u, f = ca.SX.sym("angles", na), ca.SX.sym("u", body.nu), ca.SX.sym("f", NF)
    made = ca.mtimes(ca.DM(ThrustAllocator(params).allocation_matrix), f)
    norms_sq = [ca.sumsqr(f[3 * e : 3 * e + 3]) for e in range(len(EDF_NAMES))]
    fun = ca.Function(
        "edf_limits", [ca.vertcat(angles, u, f), ca.SX.sym("p", 0)],
        [ca.vertcat(body.wrench_body_sx(angles, u) - made, *norms_sq),
         0.5 * _EDF_REGULARISATION * ca.sumsqr(f)],
    )
    n = x_idx.shape[0]
    kinds = (("edf_wrench",) * 6 + ("edf_limit",) * len(EDF_NAMES)) * n
    labels = tuple(
        lab for t in knot_times_s
        for lab in [("edf_wrench", t, c) for c in range(6)]
        + [("edf_limit", t, e) for e in range(len(EDF_NAMES))]
    )
    return _Block(
        fun, np.hstack([x_idx[:, list(body.angle_idx)], u_idx, edf_idx]),
        np.zeros((n, 0), dtype=int), kinds, labels,
    )


def _terminal_block_function(body: BodyForm) -> ca.Function:
    """Final velocities of a re-timed horizon: v = [vel_N (nq), scale], p = nominal ref vel."""
    nq = body.nq
    v, p = ca.SX.sym("v", nq + 1), ca.SX.sym("p", nq)
    return ca.Function("terminal", [v, p], [v[0:nq] * v[nq] - p, ca.SX(0.0)])
