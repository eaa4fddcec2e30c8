"""The paper's collocation-based controller on the HROM, transcribed with Hermite-Simpson and solved
by IPOPT with exact derivatives (CasADi). One builder serves both body forms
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

Constraints:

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
along the walking line and the plan is carried over to the yawed ground (:func:`_on_ground`).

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

from wair_gym.collocation.body import SAGITTAL, BodyForm, Hrom, body_form
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.footholds import (
    LateralFootholds,
    lateral_footholds,
    shift_directions,
    shifted_contacts,
)
from wair_gym.collocation.hermite_simpson import (
    collocation_defects,
    hermite_state,
    simpson_quadrature,
)
from wair_gym.core import ground as gd
from wair_gym.core.params import EDF_NAMES, GRAVITY_MPS2, HuskyParams
from wair_gym.core.statics import friction_shortfall_N, minimum_static_thrust
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.core.validation import check_finite
from wair_gym.gait.schedule import GaitPlan, TrotConfig, TrotGait
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.hrom.kinematics import rotation_matrix, sagittal_hip_from_com_m
from wair_gym.model.thrusters import ThrustAllocator

NX = SAGITTAL.nx
"""Sagittal state [x, z, pitch, vx, vz, pitch_rate] of the COM (m, m, rad, m/s, m/s, rad/s); the
3-D form's sizes are in :data:`wair_gym.collocation.body.BODY_3D`."""
NU = SAGITTAL.nu
"""Sagittal thrust wrench [f_x, f_z, m_y] at the COM in world axes (N, N, N m)."""
NG = SAGITTAL.ng
"""Sagittal GRF [f_x, f_z] per foot, world axes, N."""

STATE_NAMES = SAGITTAL.state_names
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
    """(N + 1, nx) body reference as COM state of the body form."""
    ref_mids: np.ndarray
    """(N, nx)."""
    contact_m: np.ndarray
    """(N, 4, 3) contact point of each foot over each interval (stance: its foothold)."""
    normal: np.ndarray
    """(N, 4, 3) ground normal under each foot's foothold over each interval."""
    foot_centre_knots_m: np.ndarray
    """(N + 1, 4, 3) planned foot-centre positions at the knots (for reach)."""
    foot_centre_mids_m: np.ndarray
    """(N, 4, 3)."""


def _on_ground(
    plan: GaitPlan, ground: YawedRamp, gait: TrotGait
) -> tuple[GaitPlan, np.ndarray, np.ndarray]:
    """A plan made on ``ground.path_ramp()`` carried over to the yawed ground, with the roll
    reference (and its rate) that keeps the body parallel to it.

    The feet keep their planned x and y and are lifted by the cross-slope height there (stance
    feet then stand on the yawed surface); normals are the yawed ground's. Each foothold also moves
    across the walk, by the body height times tan(roll) of the roll reference in the middle of its
    stance, to about where the rolled body's down axis through the hip meets the ground: hanging
    plumb from a rolled body the uphill legs would need some 10 deg of hip adduction, beyond the
    hip frontal joint's 3.2 deg.

    The body centre path on y = 0 has the same profile on both grounds; roll follows the pitch
    reference's blend between flat and incline, and the COM reference is the centre plus the
    rolled COM offset.
    """
    n = plan.times_s.size
    if ground.yaw_deg == 0.0:
        return plan, np.zeros(n), np.zeros(n)
    gp = ground.ground_params
    feet = plan.foot_pos_m.copy()
    normals = np.zeros_like(feet)
    pitch_full = -math.radians(ground.path_slope_deg)
    half = gait.config.stance_duration_s
    for i, t in enumerate(plan.times_s):
        for leg in range(N_LEGS):
            # The stance this foot stands in, or (swinging) the one it lands in.
            in_stance, start, end = gait.stance_interval(leg, float(t))
            t_mid = 0.5 * (start + end) if in_stance else end + 0.5 * half
            roll = ground.body_roll_rad * gait.body_reference(t_mid).pitch_rad / pitch_full
            x = float(feet[i, leg, 0])
            y = float(feet[i, leg, 1]) + gait.body_height_m * math.tan(roll)
            # A stance foot on the surface there, a swing foot as high above it as planned.
            feet[i, leg, 1] = y
            feet[i, leg, 2] += gd.cross_slope_lift_m(gp, x, 0.0, y)
            normals[i, leg] = ground.normal_at(x, y)
    blend = plan.pitch_rad / pitch_full if pitch_full != 0.0 else np.zeros(n)
    blend_rate = plan.pitch_rate_radps / pitch_full if pitch_full != 0.0 else np.zeros(n)
    roll = ground.body_roll_rad * blend
    roll_rate = ground.body_roll_rad * blend_rate
    off = np.asarray(gait.params.com_offset_m, float)
    com = np.zeros((n, 3))
    com_vel = np.zeros((n, 3))
    eps = 1e-6
    for i in range(n):
        com[i] = plan.centre_m[i] + rotation_matrix([roll[i], plan.pitch_rad[i], 0.0]) @ off
        ahead = rotation_matrix([roll[i] + eps * roll_rate[i],
                                 plan.pitch_rad[i] + eps * plan.pitch_rate_radps[i], 0.0])
        behind = rotation_matrix([roll[i] - eps * roll_rate[i],
                                  plan.pitch_rad[i] - eps * plan.pitch_rate_radps[i], 0.0])
        com_vel[i] = plan.vel_mps[i] + (ahead - behind) @ off / (2.0 * eps)
    moved = dataclasses.replace(
        plan, foot_pos_m=feet, foot_normal=normals, com_m=com, com_vel_mps=com_vel
    )
    return moved, roll, roll_rate


def scenario_data(
    gait: TrotGait,
    grid: TimeGrid,
    body: BodyForm = SAGITTAL,
    ground: YawedRamp | None = None,
) -> ScenarioData:
    """Sample the gait plan on the grid (made on ``ground.path_ramp()`` for a yawed ground)."""
    r = gait.params.foot_radius_m
    g = ground if ground is not None else YawedRamp(gait.ramp)
    pk, roll_k, roll_rate_k = _on_ground(gait.plan(grid.times_s), g, gait)
    pm, roll_m, roll_rate_m = _on_ground(gait.plan(grid.mid_times_s), g, gait)
    # Stance feet stay on their foothold over the whole interval, so the midpoint sample holds it.
    return ScenarioData(
        grid=grid,
        plan_knots=pk,
        plan_mids=pm,
        ref_knots=body.ref_state(pk, roll_k, roll_rate_k),
        ref_mids=body.ref_state(pm, roll_m, roll_rate_m),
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


_NLP_CACHE: dict[tuple[Any, ...], _Nlp] = {}
_NLP_CACHE_SIZE = 16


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


def _foot_offsets(dy: ca.SX, w: ca.SX, shift: ca.SX) -> list[ca.SX]:
    """Displacement (3,) of each of the four feet from its two shift slots ``dy`` (8), their
    weights ``w`` (8) and the legs' shift directions ``shift`` (12)."""
    return [
        (w[2 * leg] * dy[2 * leg] + w[2 * leg + 1] * dy[2 * leg + 1]) * shift[3 * leg : 3 * leg + 3]
        for leg in range(N_LEGS)
    ]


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


_WARM_DUAL_MIN_OVERLAP = 0.5
"""Fraction of a new problem's rows that must have multipliers from the warm start before they
are used (otherwise only its primal trajectory is)."""


def _get_solver(nlp: _Nlp, config: CollocationConfig, warm: str) -> ca.Function:
    """IPOPT on ``nlp``; ``warm`` is "cold", "primal" (a good trajectory, no multipliers: start
    with a small barrier so IPOPT does not push it back into the interior) or "dual"."""
    key = (config.ipopt_max_iter, config.ipopt_tol, config.print_level, warm, config.body)
    if key not in nlp.solvers:
        opts: dict[str, Any] = {
            "print_time": False,
            # IPOPT steps back from a trial point where a function is NaN; a quiet solve does
            # not print CasADi's warning for each (a receding-horizon episode met thousands).
            "show_eval_warnings": config.print_level > 0,
            "ipopt.print_level": int(config.print_level),
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(config.ipopt_max_iter),
            "ipopt.tol": float(config.ipopt_tol),
            "ipopt.constr_viol_tol": float(config.ipopt_tol),
            **nlp.derivatives,
        }
        if warm == "cold" and config.body == "3d":
            # Measured on the 3-D headline: 40 iterations instead of 77 (the monotone barrier
            # wanders with the frontal-plane moments); the sagittal problem keeps its settings.
            opts["ipopt.mu_strategy"] = "adaptive"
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
    """(N + 1, nx) COM states at the knots (``body.state_names``; sagittal
    [x, z, pitch, vx, vz, pitch_rate])."""
    thrust_wrench: np.ndarray
    """(N + 1, nu) thrust wrench at the COM, world axes (sagittal [f_x, f_z, m_y]; 3-D
    [f_x, f_y, f_z, m_x, m_y, m_z]; N and N m)."""
    grf_N: np.ndarray
    """(N + 1, 4, ng) knot GRF of each foot (world axes; sagittal [f_x, f_z], 3-D [f_x, f_y, f_z]);
    zero where not in stance."""
    grf_defined: np.ndarray
    """(N + 1, 4) bool: the foot has a GRF at that knot (it is in stance next to it)."""
    x_mid: np.ndarray
    """(N, nx) Hermite midpoint states."""
    converged: bool
    return_status: str
    iterations: int
    """IPOPT iterations (with movable footholds: of both solves, see solve_collocation)."""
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
    footholds: LateralFootholds | None = None
    """The stances whose footholds were decision variables (lateral_foothold_range_m > 0)."""
    foothold_shifts_m: np.ndarray | None = None
    """(runs,) how far each of those stances moved its foot across the walk, m."""
    edf_thrust_N: np.ndarray | None = None
    """(N + 1, 4, 3) the EDFs' thrust vectors at the knots, body axes, EDF_NAMES order (linear
    between knots), when the plan was solved with ``config.edf_limits``; else None."""
    _model: Hrom | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def body(self) -> BodyForm:
        """The HROM form the problem was transcribed on."""
        return body_form(self.config.body)

    @property
    def ground(self) -> YawedRamp:
        """The ground walked on (the ramp, turned by ``config.ramp_yaw_deg``)."""
        return YawedRamp(self.ramp, self.config.ramp_yaw_deg)

    @property
    def model(self) -> Hrom:
        """The HROM of this form and these parameters (built once)."""
        if self._model is None:
            self._model = self.body.model(self.params)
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
        """(4, ng) GRFs at the left and right ends of interval ``k`` (zero for swing feet)."""
        ng = self.body.ng
        left = np.zeros((N_LEGS, ng))
        right = np.zeros((N_LEGS, ng))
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
        """Thrust wrench (linear between knots), (nu,)."""
        return np.array(
            [np.interp(t_s, self.times_s, u) for u in self.thrust_wrench.T]
        )

    def grf_at(self, t_s: float, side: str = "right") -> np.ndarray:
        """(4, ng) GRFs acting at ``t_s`` (linear inside the interval, zero for swing feet)."""
        k = self.interval_of(t_s, side)
        left, right = self.interval_grf(k)
        tau = (t_s - self.times_s[k]) / (self.times_s[k + 1] - self.times_s[k])
        tau = min(max(tau, 0.0), 1.0)
        return (1.0 - tau) * left + tau * right

    def state_rates(self, k: int, model: Hrom | None = None) -> tuple[np.ndarray, ...]:
        """dx/dt at the left knot, midpoint and right knot of interval ``k`` (its own contacts)."""
        m = model if model is not None else self.model
        nq = self.body.nq
        contacts = self.data.contact_m[k][:, list(self.body.axes)]
        left, right = self.interval_grf(k)
        u0, u1 = self.thrust_wrench[k], self.thrust_wrench[k + 1]

        def f(x: np.ndarray, u: np.ndarray, grf: np.ndarray) -> np.ndarray:
            return np.concatenate([x[nq:], m.accelerations(x[:nq], x[nq:], u, contacts, grf)])

        return (
            f(self.states[k], u0, left),
            f(self.x_mid[k], 0.5 * (u0 + u1), 0.5 * (left + right)),
            f(self.states[k + 1], u1, right),
        )

    def state_at(self, t_s: float, model: Hrom | None = None) -> np.ndarray:
        """The collocated (Hermite cubic) state at ``t_s``, (nx,)."""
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
    body = body_form(config.body)
    m = params.hrom_mass_kg
    z0 = np.zeros(nlp.n_z)
    n = data.grid.n_intervals
    for j in range(n + 1):
        z0[nlp.x_idx[j]] = data.ref_knots[j]
        local_slope_deg = math.degrees(max(0.0, -float(data.ref_knots[j, body.pitch_idx])))
        thrust = minimum_static_thrust(m, min(local_slope_deg, 89.0), config.mu).world_N
        z0[nlp.u_idx[j]] = body.wrench_from_world(thrust)
    weight = body.gravity_world(m)
    for (j, _leg), idx in nlp.lam_idx.items():
        u = z0[nlp.u_idx[j]]
        z0[idx] = 0.5 * (weight - u[list(body.force_idx)])
    if nlp.t_idx is not None:
        z0[nlp.t_idx] = 1.0
    return _with_edf_guess(nlp, z0, params, body)


def _with_edf_guess(
    nlp: _Nlp, z0: np.ndarray, params: HuskyParams, body: BodyForm
) -> np.ndarray:
    """``z0`` with the EDF thrusts (if the NLP has them) set to the least-norm split of its
    wrench in the body axes of its state, so the guess meets the wrench rows."""
    if nlp.edf_idx is None:
        return z0
    alloc = ThrustAllocator(params)
    six = np.array(
        [body.wrench_body(x, u) for x, u in zip(z0[nlp.x_idx], z0[nlp.u_idx], strict=True)]
    )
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
    return _with_edf_guess(nlp, z0, previous.params, previous.body)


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
    body = body_form(config.body)
    lbx = np.full(nlp.n_z, -np.inf)
    ubx = np.full(nlp.n_z, np.inf)
    f_max = params.max_total_thrust_N
    m_max = moment_bound_Nm(params)
    u_max = np.zeros(body.nu)
    u_max[list(body.force_idx)] = f_max
    u_max[list(body.moment_idx)] = m_max
    for j in range(data.grid.n_intervals + 1):
        lbx[nlp.u_idx[j]] = -u_max
        ubx[nlp.u_idx[j]] = u_max
    lbx[nlp.x_idx[0]] = ubx[nlp.x_idx[0]] = x_init
    if config.terminal_constraint:
        end = data.ref_knots[-1]
        fixed = nlp.x_idx[-1] if nlp.t_idx is None else nlp.x_idx[-1][: body.nq]
        lbx[fixed] = ubx[fixed] = end[: len(fixed)]
    if nlp.t_idx is not None:
        lbx[nlp.t_idx] = config.final_time_range[0]
        ubx[nlp.t_idx] = config.final_time_range[1]
    if nlp.dy_idx is not None and nlp.footholds is not None:
        r = nlp.footholds.n_runs
        lbx[nlp.dy_idx[:r]] = -config.lateral_foothold_range_m
        ubx[nlp.dy_idx[:r]] = config.lateral_foothold_range_m
        lbx[nlp.dy_idx[r:]] = ubx[nlp.dy_idx[r:]] = 0.0

    lo = {
        "defect": 0.0,
        "cone": 0.0,
        "normal": config.f_min_N,
        "thrust": -np.inf,
        "reach": params.min_leg_length_m**2,
        "free": -np.inf,
        "terminal": 0.0,
        "hip_frontal": math.radians(params.hip_frontal_range_deg[0]),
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
        "hip_frontal": math.radians(params.hip_frontal_range_deg[1]),
        "edf_wrench": 0.0,
        "edf_limit": params.max_thrust_per_edf_N**2,
    }
    if not config.hip_frontal_limits:
        lo["hip_frontal"], hi["hip_frontal"] = -np.inf, np.inf
    lbg = np.array([lo[k] for k in nlp.g_kind])
    ubg = np.array([hi[k] for k in nlp.g_kind])
    return lbx, ubx, lbg, ubg


def _param_values(nlp: _Nlp, data: ScenarioData, config: CollocationConfig) -> np.ndarray:
    grid = data.grid
    n = grid.n_intervals
    body = body_form(config.body)
    axes = list(body.axes)
    # Contacts in the order of each interval's stance feet (the interval function's layout).
    contact = np.zeros((n, N_LEGS, body.ng))
    for k in range(n):
        for a, leg in enumerate(np.flatnonzero(grid.interval_stance[k])):
            contact[k, a] = data.contact_m[k, leg, axes]
    lam_normal = np.array(
        [data.normal[nlp.lam_interval[key], key[1], axes] for key in nlp.lam_order]
    ).reshape(len(nlp.lam_order), body.ng)
    values: dict[str, np.ndarray] = {}
    if nlp.footholds is not None:
        lf = lateral_footholds(grid.times_s, grid.interval_stance)
        sel = np.zeros((n, N_LEGS, N_LEGS))
        for k in range(n):
            for a, leg in enumerate(np.flatnonzero(grid.interval_stance[k])):
                sel[k, a, leg] = 1.0
        values = {
            "dy_w_mids": lf.mid_weights,
            "dy_shift_mids": shift_directions(data.normal),
            "dy_sel": sel,
            "dy_w_knots": lf.knot_weights,
            "dy_shift_knots": shift_directions(data.plan_knots.foot_normal),
            "w_shift": np.array([config.w_foothold_shift]),
        }
    return nlp.params.pack(
        {
            **values,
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
    model: Hrom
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
    body = body_form(cfg.body)
    p = cfg.husky_params(params)
    check_statics(cfg, p)
    x_init: np.ndarray | None = None
    if initial_state is not None:
        x_init = np.asarray(initial_state, dtype=float).ravel()
        if x_init.shape != (body.nx,):
            raise ValueError(
                f"initial_state must have shape ({body.nx},) for body {body.name!r}, "
                f"got {x_init.shape}"
            )
        for name, v in zip(body.state_names, x_init, strict=True):
            check_finite(f"initial_state[{name}]", v)
    t_build = time.perf_counter()
    ramp = cfg.ramp_config()
    ground = cfg.ground()
    gait = _gait(p, ground.path_ramp(), cfg.trot_config())
    model = body.model(p)
    grid = build_time_grid(gait, cfg.start_time_s, cfg.end_time_s, int(cfg.n_intervals))
    data = scenario_data(gait, grid, body, ground)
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
    :param initial_state: (nx,) COM state (``body.state_names``; sagittal [x, z, pitch, vx, vz,
        pitch_rate]) at the horizon start (``config.start_time_s``); default: the body reference
        there.
    :param params: robot parameters (``config.thrust_to_weight`` overrides theirs).
    :param current_contacts_m: (4, 3) measured contact points of the feet standing at the horizon
        start (NaN rows keep the plan's footholds); see :func:`with_current_contacts`.
    :raises InfeasibleScenarioError: before any solving, if the statics of the slope rule it out.
    :returns: the result, also when IPOPT fails (``converged`` False, ``message`` says why).
        With movable footholds (``lateral_foothold_range_m`` > 0) and no ``warm_start`` the
        problem with the planned footholds is solved first and starts the second solve; the
        result's iterations and solve time are those of both.
    """
    t_build = time.perf_counter()
    if warm_start is not None and config is not None and warm_start.config.body != config.body:
        raise ValueError(
            f"warm_start is a {warm_start.config.body!r} result; body {config.body!r} needs one "
            "of its own form"
        )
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
    first: CollocationResult | None = None
    if warm_start is None and nlp.dy_idx is not None:
        # Measured on the 3-D headline: from the reference guess IPOPT needs about 270
        # iterations with movable footholds, from the planned footholds' optimum about 50 (plus
        # the 40 of that solve). Its variables are this problem's first ones (the shift slots
        # come last).
        first = solve_collocation(
            prob.config.replace(lateral_foothold_range_m=0.0), None, initial_state, params,
            current_contacts_m,
        )
        if first.converged:
            z_guess[: first.z.size] = first.z
            warm = "primal"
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
    if first is not None:
        # Both solves count: the result's time and iterations are what it cost from scratch.
        # (build_time ran over the first solve: keep only its build there.)
        solve_time += first.solve_time_s
        build_time -= first.solve_time_s
        iterations += max(first.iterations, 0)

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
    model: Hrom,
) -> CollocationResult:
    body = body_form(cfg.body)
    nq = body.nq
    n = data.grid.n_intervals
    shifts: np.ndarray | None = None
    lf: LateralFootholds | None = None
    if nlp.dy_idx is not None:
        # The result's scenario holds the footholds the solve chose.
        lf = lateral_footholds(data.grid.times_s, data.grid.interval_stance)
        slots = zs[nlp.dy_idx]
        shifts = slots[: lf.n_runs].copy()
        contact, knots_c, mids_c = shifted_contacts(
            data.contact_m, data.foot_centre_knots_m, data.foot_centre_mids_m,
            data.plan_knots.foot_normal, data.normal, lf, slots,
        )
        data = dataclasses.replace(
            data, contact_m=contact, foot_centre_knots_m=knots_c, foot_centre_mids_m=mids_c
        )
    states = zs[nlp.x_idx]
    thrust = zs[nlp.u_idx]
    grf = np.zeros((n + 1, N_LEGS, body.ng))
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

    x_mid = np.zeros((n, body.nx))
    for k in range(n):
        contacts = data.contact_m[k][:, list(body.axes)]
        left = np.where(data.grid.interval_stance[k][:, None], grf[k], 0.0)
        right = np.where(data.grid.interval_stance[k][:, None], grf[k + 1], 0.0)
        h = times[k + 1] - times[k]

        def f(x: np.ndarray, u: np.ndarray, g: np.ndarray, contacts=contacts) -> np.ndarray:
            return np.concatenate([x[nq:], model.accelerations(x[:nq], x[nq:], u, contacts, g)])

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
        footholds=lf,
        foothold_shifts_m=shifts,
        edf_thrust_N=(
            None if nlp.edf_idx is None else zs[nlp.edf_idx].reshape(n + 1, len(EDF_NAMES), 3)
        ),
    )
