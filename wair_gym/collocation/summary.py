"""The numbers of ``summary.json`` for a collocation result (:func:`summarize`), with the checks
among them: the Hermite-Simpson defects recomputed in NumPy from the returned trajectory, and the
statics of the incline window (the mean thrust along and into the slope against the friction
shortfall plus the momentum change over the window).

Everything works for both body forms (``result.body``); the no-thrust GRFs of the paper's Fig. 5
are solved per foot in the sagittal plane only (in 3-D the summary gives the net contact force the
motion would need without thrust), and the frontal-plane numbers are 3-D only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wair_gym.collocation.bounds import moment_bound_Nm
from wair_gym.collocation.edf_usage import body_frame_wrench, edf_commands, edf_min_norm_load
from wair_gym.collocation.friction import (
    StanceSamples,
    friction_usage,
    max_mu_eff_between_knots,
    stance_samples,
)
from wair_gym.collocation.hermite_simpson import collocation_defects
from wair_gym.collocation.leg_geometry import hip_frontal_angles_deg, leg_lengths_m
from wair_gym.collocation.no_thrust import NO_THRUST_CHOICE, no_thrust_grfs, no_thrust_net_mu_eff
from wair_gym.collocation.result import CollocationResult
from wair_gym.collocation.smoothness import (
    ZIGZAG_THRESHOLD_N,
    ZIGZAG_THRESHOLD_NM,
    grf_max_alternation_run,
    grf_second_difference_N,
    thrust_max_alternation_run,
)
from wair_gym.core.params import EDF_NAMES, GRAVITY_MPS2, LEG_NAMES
from wair_gym.core.statics import friction_shortfall_N, minimum_static_thrust
from wair_gym.hrom.dynamics import N_LEGS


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
