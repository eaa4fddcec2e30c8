"""The paper's collocation problem on the HROM transcribed into one NLP with Hermite-Simpson, for
IPOPT with exact derivatives (CasADi). One builder (:func:`_build_nlp`) serves both body forms
(``CollocationConfig.body``, :mod:`wair_gym.collocation.body`): the paper's sagittal HROM and the
3-D one, whose problem is the same with y, roll, yaw, the lateral thrust and GRF components and the
roll and yaw moments added (the sagittal problem is the 3-D one with the frontal plane held).

Decision vector ``[X; U; Lambda; t_f]``: the paper's states X (sagittal: COM x, z, pitch and their
rates; 3-D: x, y, z, roll, pitch, yaw and their rates, at every knot) and thrust wrenches U
(sagittal [f_x, f_z, m_y], 3-D [f_x, f_y, f_z, m_x, m_y, m_z], world axes), plus the stance feet's
GRFs Lambda at the knots and, optionally, t_f as the horizon's time scale (horizon / nominal
horizon: knot times, interval lengths and reference speeds scale with it, the contact sequence and
footholds stay). With an integral cost a free t_f runs to the lower end of ``final_time_range``
(less time, less thrust integral), so bound it to the speeds the gait can walk.

The GRFs are decision variables because two pinned feet put 4 constraints on 3 body coordinates,
so the multipliers the paper solves from the no-slip conditions are not unique; no-slip itself
holds by construction, each stance foot being pinned at the foothold the gait planned (see
:mod:`wair_gym.hrom.dynamics`).

Like the thrust, each GRF is linear in time between knots, so the force that acts inside an interval
is the straight line between two knot values. A knot's GRF of a foot belongs to the stance that
contains that knot; at a contact switch the lifting pair keeps its knot value as the end of its
stance and the landing pair starts from its own, so the acting force is piecewise linear and every
piece lies in the foot's friction cone whenever its two ends do (the cone is convex). Friction and
minimum-normal-force constraints are therefore imposed at the knots and hold everywhere between.

Constraints (the blocks of :mod:`.blocks`, their bounds in :mod:`.bounds`):

* Hermite-Simpson collocation defects (:func:`collocation_defects`) on every interval, with the
  interval's own stance pair at its left knot, midpoint and right knot;
* friction cone |t . lambda| <= mu n . lambda (3-D: |lambda - (n . lambda) n| <= mu n . lambda, the
  second-order cone) and n . lambda >= f_min with the ground normal n of the foothold (the slope
  normal on the incline);
* |f_t| <= params.max_total_thrust_N; each |m_i| <= sum_i |r_i| F_i, the largest moment the four
  EDFs can make about the COM with each EDF at its maximum thrust F_i and lever r_i (a necessary
  bound, the exact per-EDF allocation is checked after the solve in the summary);
* with ``config.edf_limits``: the four EDFs' thrust vectors (body axes) are decision variables at
  every knot, the wrench equals what they make (in body axes, all six components: in the
  sagittal form the out-of-plane ones are zero, in 3-D the 6-D wrench is rotated by the body's
  roll, pitch and yaw, :meth:`BodyForm.wrench_body_sx`) and each stays within its limit
  |f_i| <= F_i (:func:`_edf_limit_block`): the plan's wrench is one the EDFs can produce, not a
  clip afterwards. Linear between knots like the wrench, the EDF thrusts stay within their limits
  between knots too (the norm ball is convex); their wrench equals the planned one at the knots
  (between them the body's rotation turns the body axes slightly), and the tests check that the
  EDFs make the planned wrench between knots as well;
* leg reach: the distance from each hip *sagittal* joint (HF at zero, the point HuskyParams measures
  leg length from) to the foot centre (contact point + foot radius along the normal) stays in
  [params.min_leg_length_m, params.max_leg_length_m] at knots and midpoints, for stance feet and,
  by default, for the planned swing feet;
* the initial state equals the given one (the body reference by default) and, by default, the final
  state equals the body reference;
* 3-D only: the hip frontal joint angles of the real legs (:meth:`BodyForm.hip_frontal_angles`)
  within ``params.hip_frontal_range_deg`` at the knots, and with ``lateral_foothold_range_m`` > 0
  one lateral shift per stance as a decision variable (:mod:`wair_gym.collocation.footholds`).

On a ramp yawed from the walk (``ramp_yaw_deg``, 3-D only) the gait plans on the ramp's profile
along the walking line and the plan is carried over to the yawed ground (:mod:`.scenario`).

The cost is described in :class:`CollocationConfig`: the paper's thrust cost, soft tracking of the
gait's body reference, and small rate penalties on the internal force between the stance feet and
on the thrust wrench.

Implementation. The NLP is a few small SX functions ("blocks": one interval, one knot, one GRF
cone, the terminal condition; :mod:`.blocks`) mapped over the horizon in an MX graph. The gradient,
constraint Jacobian and Lagrangian Hessian IPOPT uses are assembled from each block's local exact
derivatives (:mod:`.block_assembly`; exactly equal to differentiating the whole graph, but small to
build and evaluate). The NLP is built once per *structure* (:func:`_structure_key`: interval count
and contact pattern); every number that changes between solves (initial state, references,
footholds, weights, mu, bounds) is a parameter, so a receding-horizon controller calling
:func:`~wair_gym.collocation.problem.solve_collocation` repeatedly reuses the built solver, and a
warm start passes on the multipliers of the rows two horizons share.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wair_gym.collocation.block_assembly import (
    _Block,
    _block_derivatives,
    _gather,
    _Params,
    _scatter,
)
from wair_gym.collocation.blocks import (
    N_WEIGHTS,
    NF,
    _cone_block_function,
    _edf_limit_block,
    _interval_block_function,
    _knot_block_function,
    _terminal_block_function,
)
from wair_gym.collocation.body import Hrom, body_form
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.footholds import LateralFootholds, lateral_footholds
from wair_gym.collocation.scenario import TimeGrid
from wair_gym.core.params import HuskyParams
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.hrom.kinematics import sagittal_hip_from_com_m


@dataclass
class _Nlp:
    """A built NLP: index maps, parameter layout, constraint kinds and the IPOPT solvers."""

    key: tuple[Any, ...]
    n_z: int
    x_idx: np.ndarray
    u_idx: np.ndarray
    lam_idx: dict[tuple[int, int], np.ndarray]
    """(knot, leg) -> the two indices of that GRF in z."""
    lam_interval: dict[tuple[int, int], int]
    """(knot, leg) -> an interval whose stance holds that GRF (for its normal)."""
    lam_order: list[tuple[int, int]]
    """(knot, leg) of every GRF, in the order of the ``lam_normal`` parameter block."""
    t_idx: int | None
    """Index of the time scale (horizon over nominal horizon) when the final time is free."""
    dy_idx: np.ndarray | None
    """Indices of the lateral foothold shift slots (:mod:`.footholds`), or None."""
    footholds: LateralFootholds | None
    params: _Params
    g_kind: list[str]
    z_labels: list[tuple[Any, ...]]
    g_labels: list[tuple[Any, ...]]
    g_fun: ca.Function
    """(z, p) -> g."""
    f_fun: ca.Function
    """(z, p) -> cost."""
    nlp: dict[str, ca.MX]
    derivatives: dict[str, ca.Function]
    """Exact grad_f, jac_g and hess_lag assembled from the blocks (nlpsol options)."""
    solvers: dict[tuple[Any, ...], ca.Function] = field(default_factory=dict)
    build_time_s: float = 0.0
    edf_idx: np.ndarray | None = None
    """(N + 1, NF) indices of the EDF thrust vectors in z (``config.edf_limits``), else None."""


def _structure_key(
    grid: TimeGrid, config: CollocationConfig, params: HuskyParams
) -> tuple[Any, ...]:
    """What fixes the NLP's symbolic form; everything else is a parameter or a bound."""
    pattern = tuple(tuple(bool(b) for b in row) for row in grid.interval_stance)
    return (
        config.body,
        pattern,
        bool(config.free_final_time),
        bool(config.terminal_constraint),
        bool(config.reach_swing_legs),
        bool(config.edf_limits),
        tuple(np.round(params.edf_positions_from_com_m(), 12).ravel()) if config.edf_limits else (),
        params.hrom_mass_kg,
        tuple(params.body_inertia_kgm2),
        tuple(np.round(sagittal_hip_from_com_m(params), 12).ravel()),
        _lateral(config),
    )


def _lateral(config: CollocationConfig) -> bool:
    """Whether the footholds move across the walk (decision variables, :mod:`.footholds`)."""
    return config.body == "3d" and config.lateral_foothold_range_m > 0.0


def _build_nlp(
    grid: TimeGrid, config: CollocationConfig, params: HuskyParams, model: Hrom
) -> _Nlp:
    t_start = time.perf_counter()
    body = body_form(config.body)
    nx, nu, ng = body.nx, body.nu, body.ng
    n = grid.n_intervals
    stance = grid.interval_stance
    hips = sagittal_hip_from_com_m(params)
    free_time = bool(config.free_final_time)

    # --- decision variables ---
    counter = 0

    def take(k: int) -> np.ndarray:
        nonlocal counter
        idx = np.arange(counter, counter + k)
        counter += k
        return idx

    x_idx = np.stack([take(nx) for _ in range(n + 1)])
    u_idx = np.stack([take(nu) for _ in range(n + 1)])
    lam_idx: dict[tuple[int, int], np.ndarray] = {}
    lam_interval: dict[tuple[int, int], int] = {}
    for k in range(n):
        for leg in np.flatnonzero(stance[k]):
            for j in (k, k + 1):
                if (j, int(leg)) not in lam_idx:
                    lam_idx[(j, int(leg))] = take(ng)
                    lam_interval[(j, int(leg))] = k
    # The time scale (horizon / nominal horizon) of the paper's optional free t_f.
    t_idx = int(take(1)[0]) if free_time else None
    edf_idx = np.stack([take(NF) for _ in range(n + 1)]) if config.edf_limits else None
    # The lateral shift slots come last: a 3-D solve with movable footholds starts from the
    # planned footholds' solution, whose variables are then this problem's first ones.
    lateral = _lateral(config)
    lf = lateral_footholds(grid.times_s, stance) if lateral else None
    dy_idx = take(lf.n_slots) if lf is not None else None
    lam_order = sorted(lam_idx)
    n_z = counter

    def tk(j: int) -> float:
        return round(float(grid.times_s[j]), 9)

    z_labels: list[tuple[Any, ...]] = [()] * n_z
    for j in range(n + 1):
        for c in range(nx):
            z_labels[x_idx[j, c]] = ("x", tk(j), c)
        for c in range(nu):
            z_labels[u_idx[j, c]] = ("u", tk(j), c)
    for (j, leg), idx in lam_idx.items():
        # A GRF at a switch knot belongs to the stance before or after it: say which.
        side = "start" if lam_interval[(j, leg)] == j else "end"
        for c in range(ng):
            z_labels[idx[c]] = ("grf", tk(j), leg, side, c)
    if t_idx is not None:
        z_labels[t_idx] = ("time_scale",)
    if edf_idx is not None:
        for j in range(n + 1):
            for c in range(NF):
                z_labels[edf_idx[j, c]] = ("edf", tk(j), c)
    if lf is not None and dy_idx is not None:
        for r, (leg, first, _) in enumerate(lf.runs):
            z_labels[dy_idx[r]] = ("foothold_dy", leg, tk(first))
        for leg in range(N_LEGS):
            z_labels[dy_idx[lf.zero_slot(leg)]] = ("foothold_zero", leg)

    shapes: dict[str, tuple[int, ...]] = {
        "h_nom": (n,),
        "mu": (1,),
        "weights": (N_WEIGHTS,),
        "ref_knots": (n + 1, nx),
        "ref_mids": (n, nx),
        "contact": (n, N_LEGS, ng),
        "lam_normal": (len(lam_order), ng),
        "foot_knots": (n + 1, N_LEGS, 3),
        "foot_mids": (n, N_LEGS, 3),
    }
    if lateral:
        shapes.update(
            {
                "dy_w_mids": (n, N_LEGS, 2),
                "dy_shift_mids": (n, N_LEGS, 3),
                "dy_sel": (n, N_LEGS, N_LEGS),
                "dy_w_knots": (n + 1, N_LEGS, 2),
                "dy_shift_knots": (n + 1, N_LEGS, 3),
                "w_shift": (1,),
            }
        )

    pp = _Params(shapes)
    ref_k_idx, ref_m_idx = pp.index("ref_knots"), pp.index("ref_mids")
    weights_idx = pp.index("weights")
    mu_idx = pp.index("mu")

    blocks: list[_Block] = []
    n_stance = stance.sum(axis=1)
    for nc in sorted({int(c) for c in n_stance}):
        ks = np.flatnonzero(n_stance == nc)
        legs = [np.flatnonzero(stance[k]) for k in ks]
        pairs = list(zip(ks, legs, strict=True))
        lk = np.array([[lam_idx[(k, int(leg))] for leg in lg] for k, lg in pairs])
        lk1 = np.array([[lam_idx[(k + 1, int(leg))] for leg in lg] for k, lg in pairs])
        v_parts = [
            x_idx[ks],
            x_idx[ks + 1],
            u_idx[ks],
            u_idx[ks + 1],
            lk.reshape(len(ks), ng * nc),
            lk1.reshape(len(ks), ng * nc),
        ]
        if t_idx is not None:
            v_parts.append(np.full((len(ks), 1), t_idx))
        if lf is not None and dy_idx is not None:
            v_parts.append(dy_idx[lf.mid_pairs[ks]].reshape(len(ks), 2 * N_LEGS))
        p_parts = [
            pp.index("h_nom")[ks][:, None],
            ref_k_idx[ks],
            ref_m_idx[ks],
            ref_k_idx[ks + 1],
            pp.index("contact")[ks][:, :nc, :].reshape(len(ks), ng * nc),
            pp.index("foot_mids")[ks].reshape(len(ks), 3 * N_LEGS),
            np.tile(weights_idx, (len(ks), 1)),
        ]
        if lateral:
            p_parts += [
                pp.index("dy_w_mids")[ks].reshape(len(ks), 2 * N_LEGS),
                pp.index("dy_shift_mids")[ks].reshape(len(ks), 3 * N_LEGS),
                pp.index("dy_sel")[ks][:, :nc, :].reshape(len(ks), N_LEGS * nc),
                np.tile(pp.index("w_shift"), (len(ks), 1)),
            ]
        interval_kinds: list[str] = []
        interval_labels: list[tuple[Any, ...]] = []
        for k in ks:
            interval_kinds += ["defect"] * nx
            interval_kinds += [
                "reach" if (config.reach_swing_legs or stance[k, leg]) else "free"
                for leg in range(N_LEGS)
            ]
            interval_labels += [("defect", tk(k), c) for c in range(nx)]
            interval_labels += [("reach_mid", tk(k), leg) for leg in range(N_LEGS)]
        blocks.append(
            _Block(
                _interval_block_function(body, model, hips, nc, free_time, lateral),
                np.hstack(v_parts),
                np.hstack(p_parts),
                tuple(interval_kinds),
                tuple(interval_labels),
            )
        )

    in_stance_at_knot = np.zeros((n + 1, N_LEGS), dtype=bool)
    in_stance_at_knot[:-1] |= stance
    in_stance_at_knot[1:] |= stance
    knot_kinds: list[str] = []
    knot_labels: list[tuple[Any, ...]] = []
    for j in range(n + 1):
        knot_kinds += [
            "reach" if (config.reach_swing_legs or in_stance_at_knot[j, leg]) else "free"
            for leg in range(N_LEGS)
        ]
        knot_kinds.append("thrust")
        knot_labels += [("reach", tk(j), leg) for leg in range(N_LEGS)] + [("thrust", tk(j))]
        if body.name == "3d":
            knot_kinds += [
                "hip_frontal" if (config.reach_swing_legs or in_stance_at_knot[j, leg])
                else "free"
                for leg in range(N_LEGS)
            ]
            knot_labels += [("hip_frontal", tk(j), leg) for leg in range(N_LEGS)]
    knot_v, knot_p = [x_idx, u_idx], [pp.index("foot_knots").reshape(n + 1, 3 * N_LEGS)]
    if lf is not None and dy_idx is not None:
        knot_v.append(dy_idx[lf.knot_pairs].reshape(n + 1, 2 * N_LEGS))
        knot_p += [
            pp.index("dy_w_knots").reshape(n + 1, 2 * N_LEGS),
            pp.index("dy_shift_knots").reshape(n + 1, 3 * N_LEGS),
        ]
    blocks.append(
        _Block(
            _knot_block_function(body, hips, params if body.name == "3d" else None, lateral),
            np.hstack(knot_v),
            np.hstack(knot_p),
            tuple(knot_kinds),
            tuple(knot_labels),
        )
    )
    if lam_order:
        blocks.append(
            _Block(
                _cone_block_function(body),
                np.array([lam_idx[key] for key in lam_order]),
                np.hstack(
                    [pp.index("lam_normal"), np.tile(mu_idx, (len(lam_order), 1))]
                ),
                body.cone_rows * len(lam_order),
                tuple(
                    ("cone", tk(j), leg, r)
                    for (j, leg) in lam_order
                    for r in range(len(body.cone_rows))
                ),
            )
        )
    if edf_idx is not None:
        blocks.append(
            _edf_limit_block(body, x_idx, u_idx, edf_idx, params, [tk(j) for j in range(n + 1)])
        )
    if config.terminal_constraint and t_idx is not None:
        # Position and pitch are pinned through bounds; velocities re-time with the horizon.
        blocks.append(
            _Block(
                _terminal_block_function(body),
                np.concatenate([x_idx[n, body.nq :], [t_idx]])[None, :],
                ref_k_idx[n, body.nq :][None, :],
                ("terminal",) * body.nq,
                tuple(("terminal", c) for c in range(body.nq)),
            )
        )

    z = ca.MX.sym("z", n_z)
    psym = pp.sym
    sigma = ca.MX.sym("lam_f")
    g_parts: list[ca.MX] = []
    kinds: list[str] = []
    g_labels: list[tuple[Any, ...]] = []
    cost = ca.MX(0.0)
    g_offsets: list[int] = []
    n_g = 0
    for b in blocks:
        gb, cb = b.fun.map(b.count)(_gather(z, b.v_idx), _gather(psym, b.p_idx))
        # vec() of the (rows, count) output is instance-major, as the kinds are listed.
        g_parts.append(ca.vec(gb))
        cost += ca.sum2(cb)
        g_offsets.append(n_g)
        n_g += b.fun.size1_out(0) * b.count
        kinds.extend(b.kinds)
        g_labels.extend(b.labels)
    g_all = ca.vertcat(*g_parts)
    lam_g = ca.MX.sym("lam_g", n_g)

    # Derivatives from each block's small local ones, scattered into the global matrices.
    j_vals, j_rows, j_cols = [], [], []
    f_vals, f_rows = [], []
    h_vals, h_rows, h_cols = [], [], []
    for b, off in zip(blocks, g_offsets, strict=True):
        der = _block_derivatives(b.fun)
        vz, vp = _gather(z, b.v_idx), _gather(psym, b.p_idx)
        ng = b.fun.size1_out(0)
        inst = np.arange(b.count)[:, None]
        jr, jc = der.jac_rc
        if jr.size:
            j_vals.append(ca.vec(der.jac.map(b.count)(vz, vp)))
            j_rows.append((off + inst * ng + jr[None, :]).ravel())
            j_cols.append(b.v_idx[:, jc].ravel())
        if der.grad_r.size:
            f_vals.append(ca.vec(der.grad.map(b.count)(vz, vp)))
            f_rows.append(b.v_idx[:, der.grad_r].ravel())
        hr, hc = der.hess_rc
        if hr.size:
            mu_b = _gather(lam_g, off + np.arange(ng * b.count).reshape(b.count, ng))
            h_vals.append(ca.vec(der.hess.map(b.count)(vz, vp, sigma, mu_b)))
            gr, gc = b.v_idx[:, hr], b.v_idx[:, hc]
            h_rows.append(np.minimum(gr, gc).ravel())
            h_cols.append(np.maximum(gr, gc).ravel())
    jac_g = _scatter(j_vals, j_rows, j_cols, (n_g, n_z))
    grad_f = _scatter(f_vals, f_rows, [np.zeros_like(r) for r in f_rows], (n_z, 1))
    hess = _scatter(h_vals, h_rows, h_cols, (n_z, n_z))
    derivatives = {
        "jac_g": ca.Function("jac_g", [z, psym], [g_all, jac_g], ["x", "p"], ["g", "jac_g_x"]),
        "grad_f": ca.Function("grad_f", [z, psym], [cost, grad_f], ["x", "p"], ["f", "grad_f_x"]),
        "hess_lag": ca.Function(
            "hess_lag", [z, psym, sigma, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
    }

    nlp = {"x": z, "p": psym, "f": cost, "g": g_all}
    built = _Nlp(
        key=_structure_key(grid, config, params),
        n_z=n_z,
        x_idx=x_idx,
        u_idx=u_idx,
        lam_idx=lam_idx,
        lam_interval=lam_interval,
        lam_order=lam_order,
        t_idx=t_idx,
        dy_idx=dy_idx,
        footholds=lf,
        params=pp,
        g_kind=kinds,
        z_labels=z_labels,
        g_labels=g_labels,
        g_fun=ca.Function("g", [z, psym], [g_all]),
        f_fun=ca.Function("f", [z, psym], [cost]),
        nlp=nlp,
        derivatives=derivatives,
        edf_idx=edf_idx,
    )
    built.build_time_s = time.perf_counter() - t_start
    return built
