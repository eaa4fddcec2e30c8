"""Where IPOPT starts: the guess made from the body reference, a previous solution carried onto the
new knots, and the previous multipliers of the rows two problems share.

A receding-horizon controller solves nearly the same problem again and again; starting from the
last plan, and from its multipliers when most rows are shared (same kind, knot time and leg), saves
most of IPOPT's iterations. The IPOPT options for each kind of start are chosen with the solve
(:func:`~wair_gym.collocation.problem.solve_collocation`).
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym.collocation.body import BodyForm, body_form
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.result import CollocationResult
from wair_gym.collocation.scenario import ScenarioData
from wair_gym.collocation.transcription import _Nlp
from wair_gym.core.params import HuskyParams
from wair_gym.core.statics import minimum_static_thrust
from wair_gym.model.thrusters import ThrustAllocator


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


_WARM_DUAL_MIN_OVERLAP = 0.5
"""Fraction of a new problem's rows that must have multipliers from the warm start before they
are used (otherwise only its primal trajectory is)."""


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
