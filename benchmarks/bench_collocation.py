"""Collocation speed: the headline solve (sagittal or 3-D HROM), and IPOPT with exact derivatives
against SLSQP with finite-difference gradients on the same (reduced) NLP.

Each solve prints IPOPT's wall time and the process CPU time it took (IPOPT runs on one thread,
so on a shared machine the CPU time is the figure other users' load does not inflate).

SLSQP with finite differences is what a MATLAB fmincon user gets by default (no user gradients):
every gradient costs one function evaluation per decision variable. Both solvers start from the
same reference-based guess and see exactly the same objective, constraints and bounds (the
initial state, fixed by bounds, is eliminated for SLSQP, which has no equality bounds).

Run: python benchmarks/bench_collocation.py [--repeats 3] [--slsqp-intervals 12]
     python benchmarks/bench_collocation.py --body 3d [--ramp-yaw-deg 20]
         [--lateral-foothold-range-m 0.03] --no-slsqp
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import minimize

from wair_gym.cli.flags import command_summary
from wair_gym.collocation import CollocationConfig, build_problem, solve_collocation


def headline(repeats: int, body: str, ramp_yaw_deg: float, lateral_m: float) -> None:
    print(
        f"== headline, {body} HROM: 30 deg, mu 0.35, fall line {ramp_yaw_deg:g} deg from the "
        f"walk, footholds movable by {lateral_m:g} m across it, 6 s, ~120 intervals =="
    )
    cfg = CollocationConfig(
        body=body, ramp_yaw_deg=ramp_yaw_deg, lateral_foothold_range_m=lateral_m
    )
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        r = solve_collocation(cfg)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
        label = "first (builds the NLP)" if i == 0 else "again (cached NLP)"
        print(
            f"{label:24s} converged={r.converged} iterations={r.iterations} "
            f"IPOPT solve {r.solve_time_s:.3f} s, build {r.build_time_s:.3f} s, "
            f"total {total:.3f} s (CPU {cpu:.3f} s), max defect {r.max_defect:.1e}, "
            f"objective {r.objective:.4f}",
            flush=True,
        )
    t0 = time.perf_counter()
    w = solve_collocation(cfg, warm_start=r)
    print(
        f"{'warm start':24s} converged={w.converged} iterations={w.iterations} "
        f"IPOPT solve {w.solve_time_s:.3f} s, total {time.perf_counter() - t0:.3f} s"
    )


def compare(n_intervals: int, horizon_s: float, maxiter: int) -> None:
    cfg = CollocationConfig(start_time_s=2.5, horizon_s=horizon_s, n_intervals=n_intervals)
    print(
        f"\n== same NLP, {horizon_s:g} s on the slope, {n_intervals} intervals: "
        "IPOPT (exact) vs SLSQP (finite differences) =="
    )
    t0 = time.perf_counter()
    r = solve_collocation(cfg)
    ipopt_total = time.perf_counter() - t0
    prob = build_problem(cfg)
    lbx, ubx, lbg, ubg = prob.lbx, prob.ubx, prob.lbg, prob.ubg
    fixed = lbx == ubx
    free = ~fixed
    z_fixed = lbx.copy()

    def full(y: np.ndarray) -> np.ndarray:
        z = z_fixed.copy()
        z[free] = y
        return z

    eq = lbg == ubg
    lo = ~eq & np.isfinite(lbg)
    hi = ~eq & np.isfinite(ubg)

    def g_eq(y: np.ndarray) -> np.ndarray:
        return prob.constraints(full(y))[eq] - lbg[eq]

    def g_ineq(y: np.ndarray) -> np.ndarray:
        g = prob.constraints(full(y))
        return np.concatenate([g[lo] - lbg[lo], ubg[hi] - g[hi]])

    bounds = [
        (None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
        for a, b in zip(lbx[free], ubx[free], strict=True)
    ]
    t0 = time.perf_counter()
    res = minimize(
        lambda y: prob.objective(full(y)),
        prob.z_guess[free],
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "eq", "fun": g_eq}, {"type": "ineq", "fun": g_ineq}],
        options={"maxiter": maxiter, "ftol": 1e-10},
    )
    slsqp_time = time.perf_counter() - t0
    z_s = full(res.x)
    g_s = prob.constraints(z_s)
    viol_s = float(max(np.max(np.maximum(lbg - g_s, 0.0)), np.max(np.maximum(g_s - ubg, 0.0))))
    g_i = prob.constraints(r.z)
    viol_i = float(max(np.max(np.maximum(lbg - g_i, 0.0)), np.max(np.maximum(g_i - ubg, 0.0))))
    f_i, f_s = prob.objective(r.z), float(res.fun)
    print(
        f"decision variables {prob.n_variables} ({int(free.sum())} free), "
        f"constraints {len(lbg)} ({int(eq.sum())} equalities)"
    )
    print(
        f"IPOPT : converged={r.converged} iterations={r.iterations} solve {r.solve_time_s:.3f} s "
        f"(with NLP build {ipopt_total:.3f} s) objective {f_i:.6f} max violation {viol_i:.1e}"
    )
    print(
        f"SLSQP : success={res.success} ({res.message}) iterations={res.nit} "
        f"function evaluations={res.nfev} time {slsqp_time:.3f} s objective {f_s:.6f} "
        f"max violation {viol_s:.1e}"
    )
    better = f_i <= f_s + 1e-6 * max(1.0, abs(f_s))
    print(
        f"speed ratio SLSQP / IPOPT: {slsqp_time / r.solve_time_s:.1f}x (solve only), "
        f"{slsqp_time / ipopt_total:.1f}x (IPOPT including NLP build); "
        f"IPOPT objective {'equal or better' if better else 'WORSE'} "
        f"(difference {f_s - f_i:+.3e})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--repeats", type=int, default=3, help="headline solves")
    ap.add_argument("--body", choices=("sagittal", "3d"), default="sagittal", help="HROM form")
    ap.add_argument("--ramp-yaw-deg", type=float, default=0.0, help="fall line from the walk (3d)")
    ap.add_argument("--lateral-foothold-range-m", type=float, default=0.0,
                    help="frontal-plane foot placement range (3d)")
    ap.add_argument("--no-slsqp", action="store_true", help="skip the SLSQP comparison")
    ap.add_argument("--slsqp-intervals", type=int, default=12, help="intervals of the reduced NLP")
    ap.add_argument("--slsqp-horizon-s", type=float, default=1.5, help="horizon of the reduced NLP")
    ap.add_argument("--slsqp-maxiter", type=int, default=1000, help="SLSQP iteration limit")
    args = ap.parse_args()
    headline(args.repeats, args.body, args.ramp_yaw_deg, args.lateral_foothold_range_m)
    if not args.no_slsqp:
        compare(args.slsqp_intervals, args.slsqp_horizon_s, args.slsqp_maxiter)


if __name__ == "__main__":
    main()
