"""The numbers a built NLP is solved with: the bounds of its variables and of its constraint rows,
and its parameter vector.

The NLP (:mod:`.transcription`) is built once per structure; what changes between solves of one
structure (initial state, references, footholds, weights, mu, thrust and leg limits) enters here,
as a bound per kind of constraint row or as the parameter blocks the transcription laid out.
:func:`moment_bound_Nm` is the necessary bound on the thrust moments, also reported in the
summary.
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym.collocation.body import body_form
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.footholds import lateral_footholds, shift_directions
from wair_gym.collocation.scenario import ScenarioData
from wair_gym.collocation.transcription import _Nlp
from wair_gym.core.params import HuskyParams
from wair_gym.hrom.dynamics import N_LEGS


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
