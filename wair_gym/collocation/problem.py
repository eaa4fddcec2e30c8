"""The paper's collocation-based controller on the HROM: :func:`solve_collocation`, the entry point,
and the steps of one call.

:func:`build_problem` refuses scenarios the statics rule out (:func:`check_statics`), samples the
gait on the knots (:mod:`.scenario`), takes the NLP of that structure from a cache or transcribes it
(:mod:`.transcription`, the problem's decision vector, constraints and cost are described there),
and sets its bounds and parameters (:mod:`.bounds`) and the initial guess (:mod:`.initial_guess`).
:func:`solve_collocation` warm-starts from a previous result if given, picks the IPOPT options for
that kind of start (cold, a previous trajectory, or also its multipliers), solves and assembles the
:class:`~wair_gym.collocation.result.CollocationResult`. With movable footholds and no warm start
it first solves the problem with the planned footholds and starts from that solution.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from wair_gym.collocation.body import SAGITTAL, Hrom, body_form
from wair_gym.collocation.bounds import _bounds, _param_values
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.footholds import (
    LateralFootholds,
    lateral_footholds,
    shifted_contacts,
)
from wair_gym.collocation.hermite_simpson import hermite_state
from wair_gym.collocation.initial_guess import (
    _mapped_multipliers,
    _reference_guess,
    _warm_guess,
)
from wair_gym.collocation.result import CollocationResult
from wair_gym.collocation.scenario import (
    ScenarioData,
    build_time_grid,
    scenario_data,
    with_current_contacts,
)
from wair_gym.collocation.transcription import _build_nlp, _Nlp, _structure_key
from wair_gym.core.params import EDF_NAMES, GRAVITY_MPS2, HuskyParams
from wair_gym.core.statics import friction_shortfall_N
from wair_gym.core.terrain import RampConfig
from wair_gym.core.validation import check_finite
from wair_gym.gait.schedule import TrotConfig, TrotGait
from wair_gym.hrom.dynamics import N_LEGS

NX = SAGITTAL.nx
"""Sagittal state [x, z, pitch, vx, vz, pitch_rate] of the COM (m, m, rad, m/s, m/s, rad/s); the
3-D form's sizes are in :data:`wair_gym.collocation.body.BODY_3D`."""
NU = SAGITTAL.nu
"""Sagittal thrust wrench [f_x, f_z, m_y] at the COM in world axes (N, N, N m)."""
NG = SAGITTAL.ng
"""Sagittal GRF [f_x, f_z] per foot, world axes, N."""

STATE_NAMES = SAGITTAL.state_names


class InfeasibleScenarioError(ValueError):
    """The scenario cannot be walked on statics alone; raised before any solving."""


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


_NLP_CACHE: dict[tuple[Any, ...], _Nlp] = {}
_NLP_CACHE_SIZE = 16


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
