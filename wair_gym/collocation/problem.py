"""The paper's collocation-based controller on the sagittal HROM, transcribed with Hermite-Simpson
and solved by IPOPT with exact derivatives (CasADi).

Decision vector ``[X; U; Lambda; t_f]``: the paper's states X (COM x, z, pitch and their rates at
every knot) and thrust wrenches U = [f_x, f_z, m_y] (world axes), plus the stance feet's GRFs
Lambda at the knots and, optionally, t_f as the horizon's time scale (horizon / nominal horizon:
knot times, interval lengths and reference speeds scale with it, the contact sequence and footholds
stay). With an integral cost a free t_f runs to the lower end of ``final_time_range`` (less time,
less thrust integral), so bound it to the speeds the gait can walk.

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

Constraints:

* Hermite-Simpson collocation defects (:func:`collocation_defects`) on every interval, with the
  interval's own stance pair at its left knot, midpoint and right knot;
* friction cone |t . lambda| <= mu n . lambda and n . lambda >= f_min with the ground normal n of
  the foothold (the slope normal on the incline);
* |f_t| <= params.max_total_thrust_N; |m_y| <= sum_i |r_i| F_i, the largest moment the four EDFs can
  make about the COM with each EDF at its maximum thrust F_i and lever r_i (a necessary bound, the
  exact per-EDF allocation is checked after the solve in the summary);
* with ``config.edf_limits``: the four EDFs' thrust vectors (body axes) are decision variables at
  every knot, the wrench equals what they make (in body axes, all six components, so the
  out-of-plane ones are zero) and each stays within its limit |f_i| <= F_i
  (:func:`_edf_limit_block`): the plan's wrench is one the EDFs can produce, not a clip
  afterwards. Linear between knots like the wrench, the EDF thrusts stay within their limits
  between knots too (the norm ball is convex); their wrench equals the planned one at the knots
  (between them the pitch turns the body axes slightly), and the tests check that the EDFs make
  the planned wrench between knots as well;
* leg reach: the distance from each hip *sagittal* joint (HF at zero, the point HuskyParams measures
  leg length from) to the foot centre (contact point + foot radius along the normal) stays in
  [params.min_leg_length_m, params.max_leg_length_m] at knots and midpoints, for stance feet and,
  by default, for the planned swing feet;
* the initial state equals the given one (the body reference by default) and, by default, the final
  state equals the body reference.

The cost is described in :class:`CollocationConfig`: the paper's thrust cost, soft tracking of the
gait's body reference, and small rate penalties on the internal force between the stance feet and
on the thrust wrench.

Implementation. The NLP is a few small SX functions ("blocks": one interval, one knot, one GRF
cone, the terminal condition) mapped over the horizon in an MX graph. The gradient, constraint
Jacobian and Lagrangian Hessian IPOPT uses are assembled from each block's local exact
derivatives (exactly equal to differentiating the whole graph, but small to build and evaluate).
The NLP is built once per *structure* (interval count and contact pattern); every number that
changes between solves (initial state, references, footholds, weights, mu, bounds) is a parameter,
so a receding-horizon controller calling :func:`solve_collocation` repeatedly reuses the built
solver, and a warm start passes on the multipliers of the rows two horizons share.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from wair_gym._validation import check_finite
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.hermite_simpson import (
    collocation_defects,
    hermite_state,
    simpson_quadrature,
)
from wair_gym.gait import GaitPlan, TrotConfig, TrotGait
from wair_gym.hrom.dynamics import N_LEGS, HromSagittal, wrench_world_to_body
from wair_gym.hrom.kinematics import sagittal_hip_from_com_m
from wair_gym.model.thrusters import ThrustAllocator
from wair_gym.params import EDF_NAMES, GRAVITY_MPS2, HuskyParams
from wair_gym.statics import friction_shortfall_N, minimum_static_thrust
from wair_gym.terrain import RampConfig

NX = 6
"""State [x, z, pitch, vx, vz, pitch_rate] of the COM (m, m, rad, m/s, m/s, rad/s)."""
NU = 3
"""Thrust wrench [f_x, f_z, m_y] at the COM in world axes (N, N, N m)."""
NG = 2
"""GRF [f_x, f_z] per foot, world axes, N."""

STATE_NAMES = ("x_m", "z_m", "pitch_rad", "vx_mps", "vz_mps", "pitch_rate_radps")
_SWITCH_EPS_S = 1e-9
N_WEIGHTS = 7
"""w_force, w_moment, w_track_pos, w_track_pitch, w_track_vel, w_grf_rate, w_thrust_rate."""
NF = 3 * len(EDF_NAMES)
"""The EDFs' thrust vectors at a knot (``config.edf_limits``), body axes, EDF_NAMES order, N."""
_EDF_REGULARISATION = 1e-6
"""Weight of 1/2 |f_edf|^2 per knot, 1/N^2: the wrench leaves the split among the EDFs free,
this picks the least-norm one (a ten-thousandth of the thrust cost's size, so it does not move
the plan)."""


class InfeasibleScenarioError(ValueError):
    """The scenario cannot be walked on statics alone; raised before any solving."""


# --------------------------------------------------------------------------------------------
# time grid


@dataclass(frozen=True)
class TimeGrid:
    """Knot times and the stance pattern of every interval."""

    times_s: np.ndarray
    """(N + 1,) knot times on the scenario clock."""
    interval_stance: np.ndarray
    """(N, 4) bool: feet in stance over each interval (constant inside an interval)."""

    @property
    def n_intervals(self) -> int:
        return int(self.interval_stance.shape[0])

    @property
    def h_s(self) -> np.ndarray:
        return np.diff(self.times_s)

    @property
    def mid_times_s(self) -> np.ndarray:
        return 0.5 * (self.times_s[1:] + self.times_s[:-1])


def contact_switch_times(gait: TrotGait, t0_s: float, t1_s: float) -> np.ndarray:
    """Times strictly inside (t0, t1) where any foot touches down or lifts off."""
    switches: set[float] = set()
    for leg in range(N_LEGS):
        t = t0_s
        while True:
            _, _, end = gait.stance_interval(leg, t)
            if end >= t1_s - _SWITCH_EPS_S:
                break
            if end > t0_s + _SWITCH_EPS_S:
                switches.add(round(end, 12))
            t = end + 1e-7
    return np.array(sorted(switches))


def build_time_grid(gait: TrotGait, t0_s: float, t1_s: float, n_intervals: int) -> TimeGrid:
    """Knots on every contact switch, and each contact phase split into equal intervals so that the
    whole horizon has about ``n_intervals`` of them."""
    breaks = np.concatenate([[t0_s], contact_switch_times(gait, t0_s, t1_s), [t1_s]])
    total = t1_s - t0_s
    times: list[float] = [t0_s]
    stance: list[np.ndarray] = []
    for a, b in itertools.pairwise(breaks):
        n = max(1, round(n_intervals * (b - a) / total))
        pattern = gait.stance(0.5 * (a + b))
        # The schedule must not change inside a phase: check a few interior points.
        for frac in (0.05, 0.95):
            if not np.array_equal(gait.stance(a + frac * (b - a)), pattern):
                raise RuntimeError("contact schedule changes inside a phase; switch search failed")
        for i in range(1, n + 1):
            times.append(a + (b - a) * i / n)
            stance.append(pattern.copy())
    return TimeGrid(np.array(times), np.array(stance, dtype=bool))


# --------------------------------------------------------------------------------------------
# scenario data the NLP takes as parameters


@dataclass(frozen=True)
class ScenarioData:
    """Numbers of one solve: grid, references and footholds (all from the gait plan)."""

    grid: TimeGrid
    plan_knots: GaitPlan
    """Gait plan at the knot times."""
    plan_mids: GaitPlan
    """Gait plan at the interval midpoints."""
    ref_knots: np.ndarray
    """(N + 1, 6) body reference as COM state."""
    ref_mids: np.ndarray
    """(N, 6)."""
    contact_m: np.ndarray
    """(N, 4, 3) contact point of each foot over each interval (stance: its foothold)."""
    normal: np.ndarray
    """(N, 4, 3) ground normal under each foot's foothold over each interval."""
    foot_centre_knots_m: np.ndarray
    """(N + 1, 4, 3) planned foot-centre positions at the knots (for reach)."""
    foot_centre_mids_m: np.ndarray
    """(N, 4, 3)."""


def _ref_state(plan: GaitPlan) -> np.ndarray:
    return np.column_stack(
        [
            plan.com_m[:, 0],
            plan.com_m[:, 2],
            plan.pitch_rad,
            plan.com_vel_mps[:, 0],
            plan.com_vel_mps[:, 2],
            plan.pitch_rate_radps,
        ]
    )


def scenario_data(gait: TrotGait, grid: TimeGrid) -> ScenarioData:
    """Sample the gait plan on the grid."""
    r = gait.params.foot_radius_m
    pk = gait.plan(grid.times_s)
    pm = gait.plan(grid.mid_times_s)
    # Stance feet stay on their foothold over the whole interval, so the midpoint sample holds it.
    return ScenarioData(
        grid=grid,
        plan_knots=pk,
        plan_mids=pm,
        ref_knots=_ref_state(pk),
        ref_mids=_ref_state(pm),
        contact_m=pm.foot_pos_m.copy(),
        normal=pm.foot_normal.copy(),
        foot_centre_knots_m=pk.foot_pos_m + r * pk.foot_normal,
        foot_centre_mids_m=pm.foot_pos_m + r * pm.foot_normal,
    )


def with_current_contacts(data: ScenarioData, contacts_m: np.ndarray) -> ScenarioData:
    """``data`` with the feet that stand at the horizon start pinned where they really are.

    A receding-horizon controller starts from a measured state whose stance feet stand where the
    closed-loop trot put them, not on the open-loop plan's footholds. ``contacts_m`` (4, 3) holds
    measured contact points (NaN rows: keep the plan); each finite row replaces that leg's foothold
    over its first stance block of the horizon.
    """
    c = np.asarray(contacts_m, dtype=float)
    if c.shape != (N_LEGS, 3):
        raise ValueError(f"current contacts must have shape ({N_LEGS}, 3), got {c.shape}")
    stance = data.grid.interval_stance
    contact = data.contact_m.copy()
    knots = data.foot_centre_knots_m.copy()
    mids = data.foot_centre_mids_m.copy()
    for leg in range(N_LEGS):
        if not np.all(np.isfinite(c[leg])) or not stance[0, leg]:
            continue
        end = int(np.argmin(stance[:, leg])) if not stance[:, leg].all() else stance.shape[0]
        offset = data.foot_centre_mids_m[0, leg] - data.contact_m[0, leg]  # foot radius x normal
        contact[:end, leg] = c[leg]
        mids[:end, leg] = c[leg] + offset
        knots[: end + 1, leg] = c[leg] + offset
    return dataclasses.replace(
        data, contact_m=contact, foot_centre_knots_m=knots, foot_centre_mids_m=mids
    )


# --------------------------------------------------------------------------------------------
# the symbolic NLP


class _Params:
    """Named blocks of the NLP parameter vector (C-order flattening of each block)."""

    def __init__(self, shapes: dict[str, tuple[int, ...]]):
        self.slices: dict[str, slice] = {}
        self.shapes = shapes
        n = 0
        for name, shape in shapes.items():
            size = int(np.prod(shape))
            self.slices[name] = slice(n, n + size)
            n += size
        self.size = n
        self.sym = ca.MX.sym("p", n)

    def index(self, name: str) -> np.ndarray:
        """Indices of the block's entries in the parameter vector, with the block's shape."""
        s = self.slices[name]
        return np.arange(s.start, s.stop).reshape(self.shapes[name])

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        out = np.zeros(self.size)
        for name, s in self.slices.items():
            v = np.asarray(values[name], float)
            if v.shape != self.shapes[name]:
                raise ValueError(f"parameter {name} has shape {v.shape}, need {self.shapes[name]}")
            out[s] = v.ravel()
        return out


def _gather(sym: ca.MX, idx: np.ndarray) -> ca.MX:
    """Columns of ``sym`` entries: ``idx`` (count, dim) -> MX (dim, count)."""
    idx = np.asarray(idx)
    count = idx.shape[0]
    dim = int(np.prod(idx.shape[1:])) if idx.ndim > 1 else 1
    return ca.reshape(sym[idx.reshape(count, dim).ravel().tolist()], dim, count)


@dataclass(frozen=True)
class _Block:
    """One kind of small NLP piece, repeated ``count`` times along the horizon.

    ``fun(v, p) -> (g_rows, cost)`` is an SX function of the piece's own decision variables ``v``
    (global indices ``v_idx``, shape (count, nv)) and parameters ``p`` (``p_idx``, (count, np)).
    Building the NLP from such pieces keeps every derivative small: the Lagrangian Hessian is
    assembled from each piece's local Hessian instead of being differentiated as one big graph.
    """

    fun: ca.Function
    v_idx: np.ndarray
    p_idx: np.ndarray
    kinds: tuple[str, ...]
    """Kind of each constraint row of all instances, instance-major (sets their bounds)."""
    labels: tuple[tuple[Any, ...], ...]
    """Time-stamped name of each row (kind, knot time, leg or component): lets a later solve on
    a shifted horizon reuse the multipliers of the rows it shares."""

    @property
    def count(self) -> int:
        return int(self.v_idx.shape[0])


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


_NLP_CACHE: dict[tuple[Any, ...], _Nlp] = {}
_NLP_CACHE_SIZE = 16


def _structure_key(
    grid: TimeGrid, config: CollocationConfig, params: HuskyParams
) -> tuple[Any, ...]:
    """What fixes the NLP's symbolic form; everything else is a parameter or a bound."""
    pattern = tuple(tuple(bool(b) for b in row) for row in grid.interval_stance)
    return (
        pattern,
        bool(config.free_final_time),
        bool(config.terminal_constraint),
        bool(config.reach_swing_legs),
        bool(config.edf_limits),
        tuple(np.round(params.edf_positions_from_com_m(), 12).ravel()) if config.edf_limits else (),
        params.hrom_mass_kg,
        tuple(params.body_inertia_kgm2),
        tuple(np.round(sagittal_hip_from_com_m(params), 12).ravel()),
    )


def _nonzeros(expr: ca.SX) -> tuple[ca.SX, np.ndarray, np.ndarray]:
    """Structural nonzeros of a sparse SX matrix with their (row, col), column-major."""
    r_list, c_list = expr.sparsity().get_triplet()
    values = ca.vertcat(*expr.nonzeros()) if r_list else ca.SX(0, 1)
    return values, np.array(r_list, dtype=int), np.array(c_list, dtype=int)


@dataclass(frozen=True)
class _BlockDerivatives:
    """A block's local derivative functions and where their nonzeros sit (local indices)."""

    jac: ca.Function
    """(v, p) -> nonzeros of dg/dv."""
    jac_rc: tuple[np.ndarray, np.ndarray]
    grad: ca.Function
    """(v, p) -> nonzeros of d cost / dv."""
    grad_r: np.ndarray
    hess: ca.Function
    """(v, p, sigma, mu) -> nonzeros of triu d^2/dv^2 (sigma cost + mu . g)."""
    hess_rc: tuple[np.ndarray, np.ndarray]


def _block_derivatives(fun: ca.Function) -> _BlockDerivatives:
    v = ca.SX.sym("v", fun.size1_in(0))
    p = ca.SX.sym("p", fun.size1_in(1))
    g, cost = fun(v, p)
    sigma = ca.SX.sym("sigma")
    mu = ca.SX.sym("mu", g.numel())
    jv, jr, jc = _nonzeros(ca.jacobian(g, v))
    gv, gr, _ = _nonzeros(ca.jacobian(cost, v).T)
    hv, hr, hc = _nonzeros(ca.triu(ca.hessian(sigma * cost + ca.dot(mu, g), v)[0]))
    name = fun.name()
    return _BlockDerivatives(
        jac=ca.Function("jac_" + name, [v, p], [jv]),
        jac_rc=(jr, jc),
        grad=ca.Function("grad_" + name, [v, p], [gv]),
        grad_r=gr,
        hess=ca.Function("hess_" + name, [v, p, sigma, mu], [hv]),
        hess_rc=(hr, hc),
    )


def _scatter(
    values: list[ca.MX], rows: list[np.ndarray], cols: list[np.ndarray], shape: tuple[int, int]
) -> ca.MX:
    """Sparse MX matrix summing ``values`` into (rows, cols); duplicates add up."""
    nrow, ncol = shape
    r = np.concatenate(rows).astype(np.int64)
    c = np.concatenate(cols).astype(np.int64)
    keys = c * nrow + r
    uniq, inverse = np.unique(keys, return_inverse=True)
    summation = ca.DM(
        ca.Sparsity.triplet(len(uniq), len(keys), inverse.tolist(), list(range(len(keys)))), 1.0
    )
    nz = ca.mtimes(summation, ca.vertcat(*values))
    # Sorted keys are column-major, the nonzero order of a CasADi sparsity.
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    return ca.MX(sp, nz)


def _interval_block_function(
    model: HromSagittal, hips: np.ndarray, nc: int, free_time: bool
) -> ca.Function:
    """Defects, midpoint reach and cost of one interval with ``nc`` stance feet.

    v = [x_k, x_k1, u_k, u_k1, grf_k, grf_k1, (time scale)],
    p = [h_nominal, ref_k, ref_mid, ref_k1, stance contacts (x, z), foot centres at the midpoint
    (4 x 3), weights (N_WEIGHTS)].
    """
    xk, xk1 = ca.SX.sym("xk", NX), ca.SX.sym("xk1", NX)
    uk, uk1 = ca.SX.sym("uk", NU), ca.SX.sym("uk1", NU)
    lk, lk1 = ca.SX.sym("lk", NG * nc), ca.SX.sym("lk1", NG * nc)
    scale = ca.SX.sym("scale") if free_time else ca.SX(1.0)
    h_nom = ca.SX.sym("h_nom")
    ref_k, ref_m, ref_k1 = ca.SX.sym("ref_k", NX), ca.SX.sym("ref_m", NX), ca.SX.sym("ref_k1", NX)
    cab = ca.SX.sym("contacts", NG * nc)
    foot_mid = ca.SX.sym("foot_mid", 3 * N_LEGS)
    weights = ca.SX.sym("weights", N_WEIGHTS)
    w_force, w_moment, w_pos, w_pitch, w_vel, w_rate, w_urate = (
        weights[i] for i in range(N_WEIGHTS)
    )
    h = h_nom * scale

    # The HROM's contact columns are just points: the first nc carry this interval's feet.
    cmat = ca.SX.zeros(NG, N_LEGS)
    for a in range(nc):
        cmat[:, a] = cab[NG * a : NG * a + NG]

    def dyn(x: ca.SX, w: ca.SX) -> ca.SX:
        grf = ca.SX.zeros(NG, N_LEGS)
        for a in range(nc):
            grf[:, a] = w[NU + NG * a : NU + NG * a + NG]
        return model.functions.ode(x, w[:NU], cmat, grf)

    def running_cost(x: ca.SX, u: ca.SX, ref: ca.SX) -> ca.SX:
        e_pos = x[0:2] - ref[0:2]
        # A re-timed (free final time) reference moves 1/scale times as fast.
        e_vel = x[3:6] - ref[3:6] / scale
        return (
            0.5 * w_force * (u[0] ** 2 + u[1] ** 2)
            + 0.5 * w_moment * u[2] ** 2
            + 0.5 * w_pos * ca.dot(e_pos, e_pos)
            + 0.5 * w_pitch * (x[2] - ref[2]) ** 2
            + 0.5 * w_vel * ca.dot(e_vel, e_vel)
        )

    iv = collocation_defects(dyn, xk, xk1, ca.vertcat(uk, lk), ca.vertcat(uk1, lk1), h)
    cost = simpson_quadrature(
        running_cost(xk, uk, ref_k),
        running_cost(iv.x_mid, iv.u_mid[:NU], ref_m),
        running_cost(xk1, uk1, ref_k1),
        h,
    )
    du = uk1 - uk
    cost += 0.5 * w_urate * ca.dot(du, du) / h
    if nc == 2:
        # Only the internal force between the two feet is left free by the dynamics; penalising
        # its rate picks a smooth one without pulling on the motion.
        e = cab[0:2] - cab[2:4]
        e = e / ca.norm_2(e)
        s_k = 0.5 * ca.dot(lk[0:2] - lk[2:4], e)
        s_k1 = 0.5 * ca.dot(lk1[0:2] - lk1[2:4], e)
        cost += 0.5 * w_rate * (s_k1 - s_k) ** 2 / h
    elif nc > 2:
        d = lk1 - lk
        cost += 0.5 * w_rate * ca.dot(d, d) / h
    reach = _reach_sq(iv.x_mid, hips, foot_mid)
    v = [xk, xk1, uk, uk1, lk, lk1] + ([scale] if free_time else [])
    p = [h_nom, ref_k, ref_m, ref_k1, cab, foot_mid, weights]
    return ca.Function(
        f"interval_{nc}", [ca.vertcat(*v), ca.vertcat(*p)], [ca.vertcat(iv.defect, reach), cost]
    )


def _reach_sq(x: ca.SX, hips: np.ndarray, feet: ca.SX) -> ca.SX:
    """Squared distances from the four hip sagittal joints to the foot centres ``feet`` (12,)."""
    c, s = ca.cos(x[2]), ca.sin(x[2])
    out = []
    for leg in range(N_LEGS):
        hx = x[0] + c * hips[leg, 0] + s * hips[leg, 2]
        hz = x[1] - s * hips[leg, 0] + c * hips[leg, 2]
        f = feet[3 * leg : 3 * leg + 3]
        out.append((hx - f[0]) ** 2 + (float(hips[leg, 1]) - f[1]) ** 2 + (hz - f[2]) ** 2)
    return ca.vertcat(*out)


def _knot_block_function(hips: np.ndarray) -> ca.Function:
    """Reach of the four legs and the squared thrust norm at a knot: v = [x, u], p = feet (12)."""
    x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
    feet = ca.SX.sym("feet", 3 * N_LEGS)
    g = ca.vertcat(_reach_sq(x, hips, feet), u[0] ** 2 + u[1] ** 2)
    return ca.Function("knot", [ca.vertcat(x, u), feet], [g, ca.SX(0.0)])


def _cone_block_function() -> ca.Function:
    """Friction cone rows mu n.f - t.f >= 0, mu n.f + t.f >= 0 and the normal force n.f of one
    GRF: v = f (2), p = [n (2), mu]. The tangent t = (n_z, -n_x) points forward / up the slope."""
    f, p = ca.SX.sym("f", NG), ca.SX.sym("p", 3)
    nx_, nz_, mu = p[0], p[1], p[2]
    f_n = nx_ * f[0] + nz_ * f[1]
    f_t = nz_ * f[0] - nx_ * f[1]
    return ca.Function("cone", [f, p], [ca.vertcat(mu * f_n - f_t, mu * f_n + f_t, f_n),
                                        ca.SX(0.0)])


def _edf_limit_block(
    x_idx: np.ndarray, u_idx: np.ndarray, edf_idx: np.ndarray, params: HuskyParams,
    knot_times_s: list[float],
) -> _Block:
    """The EDF limits at every knot: rows ``R(pitch)^T u - A f`` (6, kind "edf_wrench", zero) and
    ``|f_i|^2`` (4, kind "edf_limit", at most F_i^2), with A the EDFs' allocation matrix
    (:class:`~wair_gym.model.thrusters.ThrustAllocator`) and f their body-frame thrusts.
    v = [pitch, u (3), f (NF)], no parameters (the EDF levers are part of the structure)."""
    pitch, u, f = ca.SX.sym("pitch"), ca.SX.sym("u", NU), ca.SX.sym("f", NF)
    c, s = ca.cos(pitch), ca.sin(pitch)
    # World to body axes: R_y(pitch)^T, as hrom.dynamics.wrench_world_to_body.
    body = ca.vertcat(c * u[0] - s * u[1], 0.0, s * u[0] + c * u[1], 0.0, u[2], 0.0)
    made = ca.mtimes(ca.DM(ThrustAllocator(params).allocation_matrix), f)
    norms_sq = [ca.sumsqr(f[3 * e : 3 * e + 3]) for e in range(len(EDF_NAMES))]
    fun = ca.Function(
        "edf_limits", [ca.vertcat(pitch, u, f), ca.SX.sym("p", 0)],
        [ca.vertcat(body - made, *norms_sq), 0.5 * _EDF_REGULARISATION * ca.sumsqr(f)],
    )
    n = x_idx.shape[0]
    kinds = (("edf_wrench",) * 6 + ("edf_limit",) * len(EDF_NAMES)) * n
    labels = tuple(
        lab for t in knot_times_s
        for lab in [("edf_wrench", t, c) for c in range(6)]
        + [("edf_limit", t, e) for e in range(len(EDF_NAMES))]
    )
    return _Block(
        fun, np.hstack([x_idx[:, 2:3], u_idx, edf_idx]), np.zeros((n, 0), dtype=int), kinds,
        labels,
    )


def _terminal_block_function() -> ca.Function:
    """Final velocities of a re-timed horizon: v = [vel_N (3), scale], p = nominal ref vel (3)."""
    v, p = ca.SX.sym("v", 4), ca.SX.sym("p", 3)
    return ca.Function("terminal", [v, p], [v[0:3] * v[3] - p, ca.SX(0.0)])


def _build_nlp(
    grid: TimeGrid, config: CollocationConfig, params: HuskyParams, model: HromSagittal
) -> _Nlp:
    t_start = time.perf_counter()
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

    x_idx = np.stack([take(NX) for _ in range(n + 1)])
    u_idx = np.stack([take(NU) for _ in range(n + 1)])
    lam_idx: dict[tuple[int, int], np.ndarray] = {}
    lam_interval: dict[tuple[int, int], int] = {}
    for k in range(n):
        for leg in np.flatnonzero(stance[k]):
            for j in (k, k + 1):
                if (j, int(leg)) not in lam_idx:
                    lam_idx[(j, int(leg))] = take(NG)
                    lam_interval[(j, int(leg))] = k
    # The time scale (horizon / nominal horizon) of the paper's optional free t_f.
    t_idx = int(take(1)[0]) if free_time else None
    edf_idx = np.stack([take(NF) for _ in range(n + 1)]) if config.edf_limits else None
    lam_order = sorted(lam_idx)
    n_z = counter

    def tk(j: int) -> float:
        return round(float(grid.times_s[j]), 9)

    z_labels: list[tuple[Any, ...]] = [()] * n_z
    for j in range(n + 1):
        for c in range(NX):
            z_labels[x_idx[j, c]] = ("x", tk(j), c)
        for c in range(NU):
            z_labels[u_idx[j, c]] = ("u", tk(j), c)
    for (j, leg), idx in lam_idx.items():
        # A GRF at a switch knot belongs to the stance before or after it: say which.
        side = "start" if lam_interval[(j, leg)] == j else "end"
        for c in range(NG):
            z_labels[idx[c]] = ("grf", tk(j), leg, side, c)
    if t_idx is not None:
        z_labels[t_idx] = ("time_scale",)
    if edf_idx is not None:
        for j in range(n + 1):
            for c in range(NF):
                z_labels[edf_idx[j, c]] = ("edf", tk(j), c)

    pp = _Params(
        {
            "h_nom": (n,),
            "mu": (1,),
            "weights": (N_WEIGHTS,),
            "ref_knots": (n + 1, NX),
            "ref_mids": (n, NX),
            "contact": (n, N_LEGS, NG),
            "lam_normal": (len(lam_order), NG),
            "foot_knots": (n + 1, N_LEGS, 3),
            "foot_mids": (n, N_LEGS, 3),
        }
    )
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
            lk.reshape(len(ks), NG * nc),
            lk1.reshape(len(ks), NG * nc),
        ]
        if t_idx is not None:
            v_parts.append(np.full((len(ks), 1), t_idx))
        p_parts = [
            pp.index("h_nom")[ks][:, None],
            ref_k_idx[ks],
            ref_m_idx[ks],
            ref_k_idx[ks + 1],
            pp.index("contact")[ks][:, :nc, :].reshape(len(ks), NG * nc),
            pp.index("foot_mids")[ks].reshape(len(ks), 3 * N_LEGS),
            np.tile(weights_idx, (len(ks), 1)),
        ]
        interval_kinds: list[str] = []
        interval_labels: list[tuple[Any, ...]] = []
        for k in ks:
            interval_kinds += ["defect"] * NX
            interval_kinds += [
                "reach" if (config.reach_swing_legs or stance[k, leg]) else "free"
                for leg in range(N_LEGS)
            ]
            interval_labels += [("defect", tk(k), c) for c in range(NX)]
            interval_labels += [("reach_mid", tk(k), leg) for leg in range(N_LEGS)]
        blocks.append(
            _Block(
                _interval_block_function(model, hips, nc, free_time),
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
    blocks.append(
        _Block(
            _knot_block_function(hips),
            np.hstack([x_idx, u_idx]),
            pp.index("foot_knots").reshape(n + 1, 3 * N_LEGS),
            tuple(knot_kinds),
            tuple(knot_labels),
        )
    )
    if lam_order:
        blocks.append(
            _Block(
                _cone_block_function(),
                np.array([lam_idx[key] for key in lam_order]),
                np.hstack(
                    [pp.index("lam_normal"), np.tile(mu_idx, (len(lam_order), 1))]
                ),
                ("cone", "cone", "normal") * len(lam_order),
                tuple(
                    ("cone", tk(j), leg, r) for (j, leg) in lam_order for r in range(3)
                ),
            )
        )
    if edf_idx is not None:
        blocks.append(
            _edf_limit_block(x_idx, u_idx, edf_idx, params, [tk(j) for j in range(n + 1)])
        )
    if config.terminal_constraint and t_idx is not None:
        # Position and pitch are pinned through bounds; velocities re-time with the horizon.
        blocks.append(
            _Block(
                _terminal_block_function(),
                np.concatenate([x_idx[n, 3:], [t_idx]])[None, :],
                ref_k_idx[n, 3:][None, :],
                ("terminal",) * 3,
                tuple(("terminal", c) for c in range(3)),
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


_WARM_DUAL_MIN_OVERLAP = 0.5
"""Fraction of a new problem's rows that must have multipliers from the warm start before they
are used (otherwise only its primal trajectory is)."""


def _get_solver(nlp: _Nlp, config: CollocationConfig, warm: str) -> ca.Function:
    """IPOPT on ``nlp``; ``warm`` is "cold", "primal" (a good trajectory, no multipliers: start
    with a small barrier so IPOPT does not push it back into the interior) or "dual"."""
    key = (config.ipopt_max_iter, config.ipopt_tol, config.print_level, warm)
    if key not in nlp.solvers:
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": int(config.print_level),
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(config.ipopt_max_iter),
            "ipopt.tol": float(config.ipopt_tol),
            "ipopt.constr_viol_tol": float(config.ipopt_tol),
            **nlp.derivatives,
        }
        if warm == "primal":
            opts.update({"ipopt.mu_init": 1e-4, "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6})
        elif warm == "dual":
            opts.update(
                {
                    "ipopt.warm_start_init_point": "yes",
                    "ipopt.warm_start_bound_push": 1e-6,
                    "ipopt.warm_start_mult_bound_push": 1e-6,
                    "ipopt.mu_init": 1e-5,
                }
            )
        nlp.solvers[key] = ca.nlpsol("wair_collocation", "ipopt", nlp.nlp, opts)
    return nlp.solvers[key]


# --------------------------------------------------------------------------------------------
# results


@dataclass
class CollocationResult:
    """A solved (or failed) collocation problem with everything needed to analyse or reuse it."""

    config: CollocationConfig
    params: HuskyParams
    ramp: RampConfig
    data: ScenarioData
    times_s: np.ndarray
    """(N + 1,) knot times (re-timed if the final time was free)."""
    states: np.ndarray
    """(N + 1, 6) [x, z, pitch, vx, vz, pitch_rate] of the COM at the knots."""
    thrust_wrench: np.ndarray
    """(N + 1, 3) [f_x, f_z, m_y] at the COM, world axes (N, N, N m)."""
    grf_N: np.ndarray
    """(N + 1, 4, 2) knot GRF [f_x, f_z] of each foot (world axes); zero where not in stance."""
    grf_defined: np.ndarray
    """(N + 1, 4) bool: the foot has a GRF at that knot (it is in stance next to it)."""
    x_mid: np.ndarray
    """(N, 6) Hermite midpoint states."""
    converged: bool
    return_status: str
    iterations: int
    solve_time_s: float
    build_time_s: float
    objective: float
    max_defect: float
    z: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    structure_key: tuple[Any, ...]
    final_time_s: float
    z_labels: list[tuple[Any, ...]]
    g_labels: list[tuple[Any, ...]]
    message: str = ""
    edf_thrust_N: np.ndarray | None = None
    """(N + 1, 4, 3) the EDFs' thrust vectors at the knots, body axes, EDF_NAMES order (linear
    between knots), when the plan was solved with ``config.edf_limits``; else None."""
    _model: HromSagittal | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def model(self) -> HromSagittal:
        """The sagittal HROM of these parameters (built once)."""
        if self._model is None:
            self._model = _hrom(self.params)
        return self._model

    @property
    def interval_stance(self) -> np.ndarray:
        return self.data.grid.interval_stance

    @property
    def n_intervals(self) -> int:
        return self.data.grid.n_intervals

    @property
    def mass_kg(self) -> float:
        return self.params.hrom_mass_kg

    def interval_grf(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(4, 2) GRFs at the left and right ends of interval ``k`` (zero for swing feet)."""
        left = np.zeros((N_LEGS, NG))
        right = np.zeros((N_LEGS, NG))
        for leg in np.flatnonzero(self.interval_stance[k]):
            left[leg] = self.grf_N[k, leg]
            right[leg] = self.grf_N[k + 1, leg]
        return left, right

    def interval_of(self, t_s: float, side: str = "right") -> int:
        """Index of the interval holding ``t_s``; at a knot ``side`` picks the later or earlier."""
        t = self.times_s
        k = int(np.searchsorted(t, t_s, side="right" if side == "right" else "left")) - 1
        return min(max(k, 0), self.n_intervals - 1)

    def thrust_at(self, t_s: float) -> np.ndarray:
        """Thrust wrench (linear between knots), (3,)."""
        return np.array([np.interp(t_s, self.times_s, self.thrust_wrench[:, i]) for i in range(3)])

    def grf_at(self, t_s: float, side: str = "right") -> np.ndarray:
        """(4, 2) GRFs acting at ``t_s`` (linear inside the interval, zero for swing feet)."""
        k = self.interval_of(t_s, side)
        left, right = self.interval_grf(k)
        tau = (t_s - self.times_s[k]) / (self.times_s[k + 1] - self.times_s[k])
        tau = min(max(tau, 0.0), 1.0)
        return (1.0 - tau) * left + tau * right

    def state_rates(self, k: int, model: HromSagittal | None = None) -> tuple[np.ndarray, ...]:
        """dx/dt at the left knot, midpoint and right knot of interval ``k`` (its own contacts)."""
        m = model if model is not None else self.model
        contacts = self.data.contact_m[k][:, [0, 2]]
        left, right = self.interval_grf(k)
        u0, u1 = self.thrust_wrench[k], self.thrust_wrench[k + 1]

        def f(x: np.ndarray, u: np.ndarray, grf: np.ndarray) -> np.ndarray:
            return np.concatenate([x[3:], m.accelerations(x[:3], x[3:], u, contacts, grf)])

        return (
            f(self.states[k], u0, left),
            f(self.x_mid[k], 0.5 * (u0 + u1), 0.5 * (left + right)),
            f(self.states[k + 1], u1, right),
        )

    def state_at(self, t_s: float, model: HromSagittal | None = None) -> np.ndarray:
        """The collocated (Hermite cubic) state at ``t_s``, (6,)."""
        k = self.interval_of(t_s)
        f0, _, f1 = self.state_rates(k, model)
        h = self.times_s[k + 1] - self.times_s[k]
        tau = min(max((t_s - self.times_s[k]) / h, 0.0), 1.0)
        return np.asarray(hermite_state(self.states[k], self.states[k + 1], f0, f1, h, tau))


# --------------------------------------------------------------------------------------------
# statics pre-check


def check_statics(config: CollocationConfig, params: HuskyParams) -> None:
    """Refuse scenarios that no thrust the EDFs can make would let the robot stand on.

    In slope axes the GRFs can stay in their cones only if a + mu b >= m g (sin a - mu cos a) (the
    friction shortfall); the most a thrust of norm F_max can contribute to a + mu b is
    F_max sqrt(1 + mu^2). Also the stance feet need 2 f_min of normal force, at most
    m g cos(a) + F_max.
    """
    m = params.hrom_mass_kg
    f_max = params.max_total_thrust_N
    shortfall = friction_shortfall_N(m, config.slope_deg, config.mu)
    best = f_max * math.sqrt(1.0 + config.mu**2)
    if shortfall > best:
        raise InfeasibleScenarioError(
            f"slope {config.slope_deg:g} deg with mu {config.mu:g}: friction shortfall "
            f"m g (sin a - mu cos a) = {shortfall:.2f} N exceeds the {best:.2f} N the EDFs can "
            f"supply (max thrust {f_max:.2f} N at thrust_to_weight {params.thrust_to_weight:g}); "
            f"short by {shortfall - best:.2f} N"
        )
    normal_avail = m * GRAVITY_MPS2 * math.cos(math.radians(config.slope_deg)) + f_max
    if 2.0 * config.f_min_N > normal_avail:
        raise InfeasibleScenarioError(
            f"f_min_N = {config.f_min_N:g} N on each of two stance feet needs "
            f"{2 * config.f_min_N:.2f} N of normal force, more than the {normal_avail:.2f} N "
            f"weight and thrust can press into the slope; short by "
            f"{2 * config.f_min_N - normal_avail:.2f} N"
        )


# --------------------------------------------------------------------------------------------
# initial guess and solve


def _reference_guess(
    nlp: _Nlp, data: ScenarioData, params: HuskyParams, config: CollocationConfig
) -> np.ndarray:
    """States on the body reference, the local static minimum thrust, GRFs split evenly."""
    m = params.hrom_mass_kg
    z0 = np.zeros(nlp.n_z)
    n = data.grid.n_intervals
    for j in range(n + 1):
        z0[nlp.x_idx[j]] = data.ref_knots[j]
        local_slope_deg = math.degrees(max(0.0, -float(data.ref_knots[j, 2])))
        thrust = minimum_static_thrust(m, min(local_slope_deg, 89.0), config.mu).world_N
        z0[nlp.u_idx[j]] = [thrust[0], thrust[2], 0.0]
    for (j, _leg), idx in nlp.lam_idx.items():
        u = z0[nlp.u_idx[j]]
        z0[idx] = 0.5 * (np.array([0.0, m * GRAVITY_MPS2]) - u[:2])
    if nlp.t_idx is not None:
        z0[nlp.t_idx] = 1.0
    return _with_edf_guess(nlp, z0, params)


def _with_edf_guess(nlp: _Nlp, z0: np.ndarray, params: HuskyParams) -> np.ndarray:
    """``z0`` with the EDF thrusts (if the NLP has them) set to the least-norm split of its
    wrench at its pitch, so the guess meets the wrench rows."""
    if nlp.edf_idx is None:
        return z0
    alloc = ThrustAllocator(params)
    body = wrench_world_to_body(z0[nlp.u_idx], z0[nlp.x_idx[:, 2]])
    six = np.zeros((body.shape[0], 6))
    six[:, [0, 2, 4]] = body
    z0[nlp.edf_idx] = six @ alloc.pseudo_inverse.T
    return z0


def _warm_guess(
    nlp: _Nlp, data: ScenarioData, previous: CollocationResult, z_ref: np.ndarray
) -> np.ndarray:
    """Interpolate a previous solution onto the new grid (reference guess where it has nothing)."""
    z0 = z_ref.copy()
    model = previous.model
    t_prev = previous.times_s
    times = data.grid.times_s
    for j, t in enumerate(times):
        if t_prev[0] - 1e-9 <= t <= t_prev[-1] + 1e-9:
            z0[nlp.x_idx[j]] = previous.state_at(float(t), model)
            z0[nlp.u_idx[j]] = previous.thrust_at(float(t))
    for (j, leg), idx in nlp.lam_idx.items():
        t = float(times[j])
        side = "right" if nlp.lam_interval[(j, leg)] == j else "left"
        if not t_prev[0] - 1e-9 <= t <= t_prev[-1] + 1e-9:
            continue
        k_prev = previous.interval_of(t, side)
        if previous.interval_stance[k_prev, leg]:
            z0[idx] = previous.grf_at(t, side)[leg]
    if nlp.t_idx is not None:
        prev_nominal = previous.data.grid.times_s[-1] - previous.data.grid.times_s[0]
        z0[nlp.t_idx] = (previous.final_time_s - previous.times_s[0]) / prev_nominal
    return _with_edf_guess(nlp, z0, previous.params)


def _mapped_multipliers(
    nlp: _Nlp, previous: CollocationResult
) -> tuple[np.ndarray, np.ndarray] | None:
    """The previous solve's multipliers on the rows and variables this problem shares with it
    (same kind, knot time and leg), zero elsewhere; None if too few are shared or the previous
    solve failed."""
    if (
        not previous.converged
        or len(previous.g_labels) != previous.lam_g.size
        or len(previous.z_labels) != previous.lam_x.size
    ):
        return None
    g_prev = dict(zip(previous.g_labels, previous.lam_g, strict=True))
    z_prev = dict(zip(previous.z_labels, previous.lam_x, strict=True))
    lam_g = np.array([g_prev.get(lab, 0.0) for lab in nlp.g_labels])
    lam_x = np.array([z_prev.get(lab, 0.0) for lab in nlp.z_labels])
    shared = sum(lab in g_prev for lab in nlp.g_labels)
    if shared < _WARM_DUAL_MIN_OVERLAP * len(nlp.g_labels):
        return None
    return lam_x, lam_g


def moment_bound_Nm(params: HuskyParams) -> float:
    """sum_i |r_i| F_i: no set of EDF thrusts within their limits makes a larger moment about the
    COM (r_i the EDF positions from the COM, F_i the per-EDF maximum). A necessary bound."""
    return float(
        params.max_thrust_per_edf_N
        * np.linalg.norm(params.edf_positions_from_com_m(), axis=1).sum()
    )


def _bounds(
    nlp: _Nlp,
    data: ScenarioData,
    params: HuskyParams,
    config: CollocationConfig,
    x_init: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    lbx = np.full(nlp.n_z, -np.inf)
    ubx = np.full(nlp.n_z, np.inf)
    f_max = params.max_total_thrust_N
    m_max = moment_bound_Nm(params)
    for j in range(data.grid.n_intervals + 1):
        lbx[nlp.u_idx[j]] = [-f_max, -f_max, -m_max]
        ubx[nlp.u_idx[j]] = [f_max, f_max, m_max]
    lbx[nlp.x_idx[0]] = ubx[nlp.x_idx[0]] = x_init
    if config.terminal_constraint:
        end = data.ref_knots[-1]
        fixed = nlp.x_idx[-1] if nlp.t_idx is None else nlp.x_idx[-1][:3]
        lbx[fixed] = ubx[fixed] = end[: len(fixed)]
    if nlp.t_idx is not None:
        lbx[nlp.t_idx] = config.final_time_range[0]
        ubx[nlp.t_idx] = config.final_time_range[1]

    lo = {
        "defect": 0.0,
        "cone": 0.0,
        "normal": config.f_min_N,
        "thrust": -np.inf,
        "reach": params.min_leg_length_m**2,
        "free": -np.inf,
        "terminal": 0.0,
        "edf_wrench": 0.0,
        "edf_limit": -np.inf,
    }
    hi = {
        "defect": 0.0,
        "cone": np.inf,
        "normal": np.inf,
        "thrust": f_max**2,
        "reach": params.max_leg_length_m**2,
        "free": np.inf,
        "terminal": 0.0,
        "edf_wrench": 0.0,
        "edf_limit": params.max_thrust_per_edf_N**2,
    }
    lbg = np.array([lo[k] for k in nlp.g_kind])
    ubg = np.array([hi[k] for k in nlp.g_kind])
    return lbx, ubx, lbg, ubg


def _param_values(nlp: _Nlp, data: ScenarioData, config: CollocationConfig) -> np.ndarray:
    grid = data.grid
    n = grid.n_intervals
    # Contacts in the order of each interval's stance feet (the interval function's layout).
    contact = np.zeros((n, N_LEGS, NG))
    for k in range(n):
        for a, leg in enumerate(np.flatnonzero(grid.interval_stance[k])):
            contact[k, a] = data.contact_m[k, leg, [0, 2]]
    lam_normal = np.array(
        [data.normal[nlp.lam_interval[key], key[1], [0, 2]] for key in nlp.lam_order]
    ).reshape(len(nlp.lam_order), NG)
    return nlp.params.pack(
        {
            "h_nom": grid.h_s,
            "mu": np.array([config.mu]),
            "weights": np.array(
                [
                    config.w_force,
                    config.w_moment,
                    config.w_track_pos,
                    config.w_track_pitch,
                    config.w_track_vel,
                    config.w_grf_rate,
                    config.w_thrust_rate,
                ]
            ),
            "ref_knots": data.ref_knots,
            "ref_mids": data.ref_mids,
            "contact": contact,
            "lam_normal": lam_normal,
            "foot_knots": data.foot_centre_knots_m,
            "foot_mids": data.foot_centre_mids_m,
        }
    )


@dataclass
class CollocationProblem:
    """One transcribed NLP with all its numbers: min f(z) s.t. lbg <= g(z) <= ubg, lbx <= z <= ubx.

    ``objective`` and ``constraints`` evaluate it numerically (no derivatives), e.g. for another
    optimiser on the very same problem.
    """

    config: CollocationConfig
    params: HuskyParams
    ramp: RampConfig
    data: ScenarioData
    nlp: _Nlp
    model: HromSagittal
    initial_state: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    p: np.ndarray
    z_guess: np.ndarray
    """The reference-based initial guess (clipped to the bounds)."""
    build_time_s: float

    @property
    def n_variables(self) -> int:
        return self.nlp.n_z

    @property
    def constraint_kinds(self) -> list[str]:
        return self.nlp.g_kind

    def objective(self, z: np.ndarray) -> float:
        return float(self.nlp.f_fun(z, self.p))

    def constraints(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(self.nlp.g_fun(z, self.p)).ravel()


@functools.lru_cache(maxsize=8)
def _hrom(params: HuskyParams) -> HromSagittal:
    """One compiled HROM per parameter set: a receding-horizon controller solves many times."""
    return HromSagittal(params)


@functools.lru_cache(maxsize=8)
def _gait(params: HuskyParams, ramp: RampConfig, trot: TrotConfig) -> TrotGait:
    """One gait per scenario (building its body path costs milliseconds per solve)."""
    return TrotGait(params, ramp, trot)


def build_problem(
    config: CollocationConfig | None = None,
    initial_state: np.ndarray | None = None,
    params: HuskyParams | None = None,
    current_contacts_m: np.ndarray | None = None,
) -> CollocationProblem:
    """Check the scenario, sample the gait on the knots and transcribe the NLP (reusing a cached
    symbolic NLP of the same structure).

    :raises InfeasibleScenarioError: if the statics of the slope rule the scenario out.
    :raises ValueError: for a malformed ``initial_state``.
    """
    cfg = config if config is not None else CollocationConfig()
    p = cfg.husky_params(params)
    check_statics(cfg, p)
    x_init: np.ndarray | None = None
    if initial_state is not None:
        x_init = np.asarray(initial_state, dtype=float).ravel()
        if x_init.shape != (NX,):
            raise ValueError(f"initial_state must have shape ({NX},), got {x_init.shape}")
        for name, v in zip(STATE_NAMES, x_init, strict=True):
            check_finite(f"initial_state[{name}]", v)
    t_build = time.perf_counter()
    ramp = cfg.ramp_config()
    gait = _gait(p, ramp, cfg.trot_config())
    model = _hrom(p)
    grid = build_time_grid(gait, cfg.start_time_s, cfg.end_time_s, int(cfg.n_intervals))
    data = scenario_data(gait, grid)
    if current_contacts_m is not None:
        data = with_current_contacts(data, current_contacts_m)
    key = _structure_key(grid, cfg, p)
    nlp = _NLP_CACHE.get(key)
    if nlp is None:
        nlp = _build_nlp(grid, cfg, p, model)
        if len(_NLP_CACHE) >= _NLP_CACHE_SIZE:
            _NLP_CACHE.pop(next(iter(_NLP_CACHE)))
        _NLP_CACHE[key] = nlp
    x0_state = data.ref_knots[0].copy() if x_init is None else x_init
    lbx, ubx, lbg, ubg = _bounds(nlp, data, p, cfg, x0_state)
    pvals = _param_values(nlp, data, cfg)
    z_guess = _reference_guess(nlp, data, p, cfg)
    z_guess[nlp.x_idx[0]] = x0_state
    return CollocationProblem(
        config=cfg,
        params=p,
        ramp=ramp,
        data=data,
        nlp=nlp,
        model=model,
        initial_state=x0_state,
        lbx=lbx,
        ubx=ubx,
        lbg=lbg,
        ubg=ubg,
        p=pvals,
        z_guess=np.clip(z_guess, lbx, ubx),
        build_time_s=time.perf_counter() - t_build,
    )


def solve_collocation(
    config: CollocationConfig | None = None,
    warm_start: CollocationResult | None = None,
    initial_state: np.ndarray | None = None,
    params: HuskyParams | None = None,
    current_contacts_m: np.ndarray | None = None,
) -> CollocationResult:
    """Solve the collocation problem of ``config`` over its horizon with IPOPT.

    :param config: scenario and solver settings (default: the paper's headline run).
    :param warm_start: a previous result (e.g. the last receding-horizon solve). Its trajectory,
        interpolated onto the new knots, is the initial guess; its multipliers are reused on the
        rows both problems share (same kind, knot time and leg) when most rows are shared.
    :param initial_state: (6,) COM state [x, z, pitch, vx, vz, pitch_rate] at the horizon start
        (``config.start_time_s``); default: the body reference there.
    :param params: robot parameters (``config.thrust_to_weight`` overrides theirs).
    :param current_contacts_m: (4, 3) measured contact points of the feet standing at the horizon
        start (NaN rows keep the plan's footholds); see :func:`with_current_contacts`.
    :raises InfeasibleScenarioError: before any solving, if the statics of the slope rule it out.
    :returns: the result, also when IPOPT fails (``converged`` False, ``message`` says why).
    """
    t_build = time.perf_counter()
    prob = build_problem(config, initial_state, params, current_contacts_m)
    nlp, data = prob.nlp, prob.data
    args: dict[str, Any] = {
        "p": prob.p, "lbx": prob.lbx, "ubx": prob.ubx, "lbg": prob.lbg, "ubg": prob.ubg
    }
    z_guess = prob.z_guess.copy()
    warm = "cold"
    if warm_start is not None:
        z_guess = _warm_guess(nlp, data, warm_start, z_guess)
        z_guess[nlp.x_idx[0]] = prob.initial_state
        warm = "primal"
        duals = _mapped_multipliers(nlp, warm_start)
        if duals is not None:
            args["lam_x0"], args["lam_g0"] = duals
            warm = "dual"
    args["x0"] = np.clip(z_guess, prob.lbx, prob.ubx)
    solver = _get_solver(nlp, prob.config, warm)
    build_time = time.perf_counter() - t_build

    t_solve = time.perf_counter()
    message = ""
    try:
        sol = solver(**args)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        converged = bool(stats.get("success", False))
        iterations = int(stats.get("iter_count", -1))
        zs = np.asarray(sol["x"]).ravel()
        lam_x = np.asarray(sol["lam_x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        objective = float(sol["f"])
    except RuntimeError as exc:  # IPOPT errors surface as RuntimeError from CasADi
        status, converged, iterations = "solver_error", False, -1
        zs, lam_x = args["x0"], np.zeros(nlp.n_z)
        lam_g, objective = np.zeros(len(prob.lbg)), math.nan
        message = str(exc)
    solve_time = time.perf_counter() - t_solve
    if not converged and not message:
        message = f"IPOPT did not converge: {status} after {iterations} iterations"

    return _assemble(
        prob.config, prob.params, prob.ramp, data, nlp, zs, lam_x, lam_g, prob.p, converged,
        status, iterations, solve_time, build_time, objective, message, prob.model,
    )


def _assemble(
    cfg: CollocationConfig,
    p: HuskyParams,
    ramp: RampConfig,
    data: ScenarioData,
    nlp: _Nlp,
    zs: np.ndarray,
    lam_x: np.ndarray,
    lam_g: np.ndarray,
    pvals: np.ndarray,
    converged: bool,
    status: str,
    iterations: int,
    solve_time: float,
    build_time: float,
    objective: float,
    message: str,
    model: HromSagittal,
) -> CollocationResult:
    n = data.grid.n_intervals
    states = zs[nlp.x_idx]
    thrust = zs[nlp.u_idx]
    grf = np.zeros((n + 1, N_LEGS, NG))
    defined = np.zeros((n + 1, N_LEGS), dtype=bool)
    for (j, leg), idx in nlp.lam_idx.items():
        grf[j, leg] = zs[idx]
        defined[j, leg] = True
    scale = float(zs[nlp.t_idx]) if nlp.t_idx is not None else 1.0
    times = data.grid.times_s[0] + (data.grid.times_s - data.grid.times_s[0]) * scale
    g_val = np.asarray(nlp.g_fun(zs, pvals)).ravel()
    kinds = np.array(nlp.g_kind)
    defects = g_val[kinds == "defect"]
    max_defect = float(np.max(np.abs(defects))) if defects.size else 0.0

    x_mid = np.zeros((n, NX))
    for k in range(n):
        contacts = data.contact_m[k][:, [0, 2]]
        left = np.where(data.grid.interval_stance[k][:, None], grf[k], 0.0)
        right = np.where(data.grid.interval_stance[k][:, None], grf[k + 1], 0.0)
        h = times[k + 1] - times[k]

        def f(x: np.ndarray, u: np.ndarray, g: np.ndarray, contacts=contacts) -> np.ndarray:
            return np.concatenate([x[3:], model.accelerations(x[:3], x[3:], u, contacts, g)])

        f0 = f(states[k], thrust[k], left)
        f1 = f(states[k + 1], thrust[k + 1], right)
        x_mid[k] = hermite_state(states[k], states[k + 1], f0, f1, h, 0.5)

    return CollocationResult(
        config=cfg,
        params=p,
        ramp=ramp,
        data=data,
        times_s=times,
        states=states,
        thrust_wrench=thrust,
        grf_N=grf,
        grf_defined=defined,
        x_mid=x_mid,
        converged=converged,
        return_status=status,
        iterations=iterations,
        solve_time_s=solve_time,
        build_time_s=build_time,
        objective=objective,
        max_defect=max_defect,
        z=zs,
        lam_x=lam_x,
        lam_g=lam_g,
        structure_key=nlp.key,
        final_time_s=float(times[-1]),
        z_labels=nlp.z_labels,
        g_labels=nlp.g_labels,
        message=message,
        edf_thrust_N=(
            None if nlp.edf_idx is None else zs[nlp.edf_idx].reshape(n + 1, len(EDF_NAMES), 3)
        ),
    )
