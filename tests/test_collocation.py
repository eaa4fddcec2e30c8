"""The collocation optimiser: the paper's 30 deg result, checked against first principles."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wair_gym.collocation import (
    CollocationConfig,
    InfeasibleScenarioError,
    build_problem,
    solve_collocation,
    summarize,
)
from wair_gym.collocation import problem as problem_module
from wair_gym.collocation.friction import friction_usage, stance_samples
from wair_gym.collocation.leg_geometry import leg_states
from wair_gym.collocation.no_thrust import _cone_friendliest, _minimax_1d, no_thrust_grfs
from wair_gym.collocation.scenario import build_time_grid, contact_switch_times
from wair_gym.collocation.smoothness import alternation_run
from wair_gym.collocation.summary import recomputed_max_defect
from wair_gym.core.params import GRAVITY_MPS2
from wair_gym.core.statics import minimum_static_thrust
from wair_gym.gait.schedule import TrotGait
from wair_gym.hrom import LegState, foot_position_m

HEADLINE = CollocationConfig()


@pytest.fixture(scope="module")
def headline():
    result = solve_collocation(HEADLINE)
    assert result.converged, result.message
    return result


@pytest.fixture(scope="module")
def headline_summary(headline):
    return summarize(headline)


def _slope_axes(slope_deg: float) -> tuple[np.ndarray, np.ndarray]:
    a = math.radians(slope_deg)
    return np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])


def _intervals_all_feet_on(result, incline: bool) -> np.ndarray:
    start = result.ramp.slope_start_m
    ks = []
    for k in range(result.n_intervals):
        legs = np.flatnonzero(result.interval_stance[k])
        xs = result.data.contact_m[k, legs, 0]
        if (incline and np.all(xs >= start)) or (not incline and np.all(xs < start)):
            ks.append(k)
    return np.array(ks)


# --- transcription and constraints ---------------------------------------------------------


def test_headline_converges_with_tiny_defects(headline) -> None:
    assert headline.converged
    assert headline.n_intervals == 120
    assert headline.max_defect <= 1e-6
    # Independently: the defects of the returned trajectory, evaluated again in NumPy.
    assert recomputed_max_defect(headline) <= 1e-6
    assert headline.times_s[0] == 0.0 and headline.times_s[-1] == pytest.approx(6.0)


def test_initial_and_final_state_on_the_reference(headline) -> None:
    assert np.allclose(headline.states[0], headline.data.ref_knots[0], atol=1e-9)
    assert np.allclose(headline.states[-1], headline.data.ref_knots[-1], atol=1e-7)


def test_every_stance_grf_inside_cone_and_above_f_min(headline) -> None:
    mu, f_min = HEADLINE.mu, HEADLINE.f_min_N
    st = stance_samples(headline)
    use = friction_usage(st.grf_N, st.normal)
    tol = 1e-6
    assert np.all(np.abs(use.tangential_N) <= mu * use.normal_N + tol)
    assert np.all(use.normal_N >= f_min - tol)
    # The acting force between knots is the straight line between them: check midpoints too.
    for k in range(headline.n_intervals):
        left, right = headline.interval_grf(k)
        for leg in np.flatnonzero(headline.interval_stance[k]):
            n = headline.data.normal[k, leg, [0, 2]]
            for tau in (0.25, 0.5, 0.75):
                f = (1 - tau) * left[leg] + tau * right[leg]
                f_n = f @ n
                f_t = f @ np.array([n[1], -n[0]])
                assert abs(f_t) <= mu * f_n + tol
                assert f_n >= f_min - tol
    # The cone is really used on the slope (the solution is not trivially interior).
    assert np.max(use.mu_eff) == pytest.approx(mu, abs=1e-5)


def test_thrust_and_leg_reach_limits(headline) -> None:
    p = headline.params
    assert np.all(np.linalg.norm(headline.thrust_wrench[:, :2], axis=1) <= p.max_total_thrust_N)
    s = summarize(headline)
    lo, hi = s["leg_length_range_m"]
    assert lo >= p.min_leg_length_m - 1e-6 and hi <= p.max_leg_length_m + 1e-6


def test_leg_states_put_the_feet_on_the_footholds(headline) -> None:
    q_l = leg_states(headline)
    hips = headline.params.hip_positions_from_com_m()
    for j in (0, 37, 90):
        x = headline.states[j]
        for leg in range(4):
            foot = foot_position_m(
                np.array([x[0], 0.0, x[1]]), np.array([0.0, x[2], 0.0]), hips[leg],
                LegState(*q_l[j, leg]),
            )
            assert np.allclose(foot, headline.data.foot_centre_knots_m[j, leg], atol=1e-12)


# --- the paper's claims and statics ----------------------------------------------------------


def test_flat_ground_thrust_near_zero(headline) -> None:
    ks = _intervals_all_feet_on(headline, incline=False)
    assert ks.size >= 20
    norms = np.linalg.norm(headline.thrust_wrench[np.unique(np.r_[ks, ks + 1]), :2], axis=1)
    weight = headline.mass_kg * GRAVITY_MPS2
    assert norms.mean() < 0.05 * weight


def test_slope_thrust_up_and_into_the_slope_consistent_with_statics(headline) -> None:
    """Time-mean thrust over the window with every stance foot on the incline, in slope axes."""
    cfg, m = HEADLINE, headline.mass_kg
    tangent, normal = _slope_axes(cfg.slope_deg)
    ks = _intervals_all_feet_on(headline, incline=True)
    assert ks.size >= 60
    assert np.all(np.diff(ks) == 1)  # one contiguous window
    h = np.diff(headline.times_s)[ks]
    u = 0.5 * (headline.thrust_wrench[ks, :2] + headline.thrust_wrench[ks + 1, :2])
    mean = (h[:, None] * u).sum(axis=0) / h.sum()
    parallel, into = mean @ tangent, -(mean @ normal)
    assert parallel > 0.0 and into > 0.0
    # Momentum balance with every foot in its cone: a + mu b >= m g (sin - mu cos) + m dv_t/T
    # - mu m dv_n/T over the window.
    dv = headline.states[ks[-1] + 1, 3:5] - headline.states[ks[0], 3:5]
    a = math.radians(cfg.slope_deg)
    shortfall = m * GRAVITY_MPS2 * (math.sin(a) - cfg.mu * math.cos(a))
    rhs = shortfall + m * (dv @ tangent - cfg.mu * (dv @ normal)) / h.sum()
    assert parallel + cfg.mu * into >= rhs - 1e-6
    # Within 1.5 x the analytic minimum static thrust (and not implausibly below it).
    analytic = minimum_static_thrust(m, cfg.slope_deg, cfg.mu).norm_N
    assert 0.8 * analytic <= np.linalg.norm(mean) <= 1.5 * analytic
    # Paper: forward and downward in the body frame (the body is parallel to the slope).
    pitch = headline.states[ks, 2].mean()
    c, s = math.cos(pitch), math.sin(pitch)
    assert c * mean[0] - s * mean[1] > 0.0  # body x
    assert s * mean[0] + c * mean[1] < 0.0  # body z


def test_below_the_friction_limit_no_thrust_is_needed() -> None:
    """tan(15 deg) = 0.27 < mu: friction alone holds the robot, the optimum uses no thrust."""
    r = solve_collocation(CollocationConfig(slope_deg=15.0, n_intervals=48))
    assert r.converged
    s = summarize(r)
    weight = r.mass_kg * GRAVITY_MPS2
    assert s["thrust_slope_mean_of_norm_N"] < 0.05 * weight
    assert s["thrust_mean_flat_N"] < 0.05 * weight


def test_summary_reports_the_headline_numbers(headline_summary) -> None:
    s = headline_summary
    for key in (
        "converged", "solve_time_s", "iterations", "max_defect", "mass_kg", "slope_deg", "mu",
        "f_min_N", "max_mu_eff", "min_normal_force_N", "thrust_mean_flat_N",
        "thrust_mean_slope_frame_N", "no_thrust_max_mu_eff", "no_thrust_min_normal_force_N",
    ):
        assert key in s
    assert s["converged"] and s["grf_within_cone"] and s["statics_check"]["satisfied"]
    assert s["mass_kg"] == pytest.approx(HEADLINE.husky_params().hrom_mass_kg)
    assert s["max_mu_eff"] <= HEADLINE.mu + 1e-6
    assert s["thrust_mean_slope_frame_N"]["parallel"] > 0.0


# --- no gaming of the quadrature ---------------------------------------------------------------


def test_alternation_metric_sees_a_zigzag() -> None:
    t = np.arange(12)
    smooth = 30.0 + 2.0 * t + 0.3 * t**2
    zigzag = smooth + 3.0 * (-1.0) ** t
    assert alternation_run(smooth, 0.5) == 0
    assert alternation_run(zigzag, 0.5) == len(t) - 3
    step = np.where(t < 6, 40.0 - t, 60.0 - t)
    assert alternation_run(step, 0.5) <= 2


def test_no_knot_to_knot_oscillation(headline) -> None:
    for leg in range(4):
        st = headline.interval_stance[:, leg]
        k = 0
        while k < headline.n_intervals:
            if not st[k]:
                k += 1
                continue
            start = k
            while k < headline.n_intervals and st[k]:
                k += 1
            knots = np.arange(start, k + 1)
            for c in range(2):
                assert alternation_run(headline.grf_N[knots, leg, c], 0.5) <= 2
    for c, thr in ((0, 0.5), (1, 0.5), (2, 0.05)):
        assert alternation_run(headline.thrust_wrench[:, c], thr) <= 1


def test_acting_forces_reproduce_the_collocated_motion(headline) -> None:
    """Integrate the HROM with the piecewise-linear thrust and GRFs (fine RK4) and compare."""
    model = headline.model
    x = headline.states[0].copy()
    worst_local = 0.0
    for k in range(headline.n_intervals):
        h = headline.times_s[k + 1] - headline.times_s[k]
        c = headline.data.contact_m[k][:, [0, 2]]
        left, right = headline.interval_grf(k)
        u0, u1 = headline.thrust_wrench[k], headline.thrust_wrench[k + 1]

        def f(x, tau, c=c, left=left, right=right, u0=u0, u1=u1):
            u = (1 - tau) * u0 + tau * u1
            g = (1 - tau) * left + tau * right
            return np.concatenate([x[3:], model.accelerations(x[:3], x[3:], u, c, g)])

        def step(x, n=20, f=f, h=h):
            for i in range(n):
                t0, dt = i / n, 1.0 / n
                k1 = f(x, t0)
                k2 = f(x + 0.5 * h * dt * k1, t0 + 0.5 * dt)
                k3 = f(x + 0.5 * h * dt * k2, t0 + 0.5 * dt)
                k4 = f(x + h * dt * k3, t0 + dt)
                x = x + h * dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            return x

        local = np.abs(step(headline.states[k]) - headline.states[k + 1])
        worst_local = max(worst_local, float(np.max(local)))
        x = step(x)
    assert worst_local < 1e-3
    # Open loop over all 6 s: translation is exact for linear forces, pitch drifts only a little.
    assert np.allclose(x[:2], headline.states[-1, :2], atol=1e-6)
    assert abs(x[2] - headline.states[-1, 2]) < math.radians(1.0)


# --- without thrust (the paper's Fig. 5) --------------------------------------------------------


def test_same_motion_without_thrust_breaks_the_cone(headline, headline_summary) -> None:
    s = headline_summary
    assert (
        s["no_thrust_max_mu_eff"] > HEADLINE.mu
        or s["no_thrust_min_normal_force_N"] < HEADLINE.f_min_N
    )
    # The paper: without thrust the normal forces become "close to zero or even negative".
    assert s["no_thrust_min_normal_force_N"] < HEADLINE.f_min_N
    # Independent of how the internal force is chosen: the net contact force the motion needs
    # without thrust leans further from the slope normal than mu allows.
    tangent, normal = _slope_axes(HEADLINE.slope_deg)
    ks = _intervals_all_feet_on(headline, incline=True)
    ratios = []
    for k in ks:
        left, _ = headline.interval_grf(k)
        net = headline.thrust_wrench[k, :2] + left.sum(axis=0)
        ratios.append(abs(net @ tangent) / (net @ normal))
    assert np.mean(ratios) > HEADLINE.mu


def test_no_thrust_grfs_reproduce_the_wrench_and_are_cone_friendliest() -> None:
    rng = np.random.default_rng(4)
    a = math.radians(30.0)
    nrm = np.array([[-math.sin(a), math.cos(a)]] * 2)
    tan = np.stack([nrm[:, 1], -nrm[:, 0]], axis=1)
    for _ in range(20):
        d = np.array([[0.2, -0.35], [-0.2, -0.4]]) + rng.normal(scale=0.02, size=(2, 2))
        force = np.array([20.0, 45.0]) + rng.normal(scale=3.0, size=2)
        moment = float(rng.normal(scale=0.5))
        lam = _cone_friendliest(force, moment, d, nrm, tan, 0.35)
        assert np.allclose(lam.sum(axis=0), force)
        assert np.sum(d[:, 1] * lam[:, 0] - d[:, 0] * lam[:, 1]) == pytest.approx(moment)
        # Shifting along the internal-force direction can only make the worst violation worse.
        e = (d[0] - d[1]) / np.linalg.norm(d[0] - d[1])

        def worst(lam_):
            return max(abs(tan[i] @ lam_[i]) - 0.35 * (nrm[i] @ lam_[i]) for i in range(2))

        for s in np.linspace(-5, 5, 41):
            shifted = lam + s * np.array([e, -e])
            assert worst(shifted) >= worst(lam) - 1e-9
    rows = np.array([[1.0, -1.0], [-2.0, -1.0], [0.5, -1.0]])
    rhs = -np.array([0.0, 1.0, -0.5])
    s = _minimax_1d(rows, rhs)
    grid = np.linspace(-5, 5, 10001)
    vals = np.max(rows[:, :1] * grid[None, :] - rhs[:, None], axis=0)
    assert np.max(rows[:, 0] * s - rhs) <= vals.min() + 1e-12


def test_no_thrust_samples_cover_stance_feet(headline) -> None:
    nt = no_thrust_grfs(headline)
    assert nt.grf_N.shape[0] == 3 * 2 * headline.n_intervals


# --- bad input and failures ---------------------------------------------------------------------


def test_statics_refusal_names_the_shortfall_before_solving(monkeypatch) -> None:
    def no_nlp(*args, **kwargs):
        raise AssertionError("the NLP must not be built for a refused scenario")

    monkeypatch.setattr(problem_module, "_build_nlp", no_nlp)
    monkeypatch.setattr(problem_module.ca, "nlpsol", no_nlp)
    cfg = CollocationConfig(slope_deg=60.0, mu=0.1, thrust_to_weight=0.2)
    p = cfg.husky_params()
    m = p.hrom_mass_kg
    shortfall = m * GRAVITY_MPS2 * (math.sin(math.radians(60)) - 0.1 * math.cos(math.radians(60)))
    available = 0.2 * m * GRAVITY_MPS2 * math.sqrt(1 + 0.1**2)
    with pytest.raises(InfeasibleScenarioError) as info:
        solve_collocation(cfg)
    msg = str(info.value)
    assert f"{shortfall:.2f} N" in msg
    assert f"short by {shortfall - available:.2f} N" in msg


def test_f_min_beyond_what_weight_and_thrust_press_is_refused() -> None:
    with pytest.raises(InfeasibleScenarioError, match="f_min_N"):
        build_problem(CollocationConfig(f_min_N=200.0))


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("slope_deg", 95.0, "[0, 80]"),
        ("mu", 0.0, "(0, 2]"),
        ("n_intervals", 2, "[4, 5000]"),
        ("f_min_N", -1.0, "[0, 1000]"),
        ("w_force", 0.0, "(0, 1e+06]"),
        ("horizon_s", 10.0, "(0, 6]"),
    ],
)
def test_bad_config_values_name_the_field_and_range(field, value, allowed) -> None:
    with pytest.raises(ValueError) as info:
        CollocationConfig(**{field: value})
    assert str(info.value).startswith(field) and allowed in str(info.value)


def test_bad_initial_state_is_refused() -> None:
    with pytest.raises(ValueError, match="initial_state"):
        build_problem(HEADLINE, initial_state=np.zeros(5))
    with pytest.raises(ValueError, match="pitch_rad"):
        build_problem(HEADLINE, initial_state=np.array([0, 0.4, np.nan, 0, 0, 0]))


def test_solver_failure_is_a_result_not_an_exception() -> None:
    r = solve_collocation(CollocationConfig(n_intervals=24, ipopt_max_iter=2))
    assert not r.converged
    assert "Maximum_Iterations_Exceeded" in r.return_status
    assert "did not converge" in r.message
    s = summarize(r)
    assert s["converged"] is False and s["return_status"] == r.return_status


def test_config_round_trips_through_json_dict() -> None:
    cfg = CollocationConfig(slope_deg=25.0, free_final_time=True, horizon_s=2.0)
    assert CollocationConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown"):
        CollocationConfig.from_dict({"slope": 3})


# --- grid, derivatives, warm starts, MPC use ----------------------------------------------------


def test_knots_on_every_contact_switch_from_any_start() -> None:
    cfg = CollocationConfig()
    gait = TrotGait(cfg.husky_params(), cfg.ramp_config(), cfg.trot_config())
    grid = build_time_grid(gait, 0.13, 2.13, 40)
    for t in contact_switch_times(gait, 0.13, 2.13):
        assert np.min(np.abs(grid.times_s - t)) < 1e-9
    for k in range(grid.n_intervals):
        for tau in np.linspace(0.01, 0.99, 7):
            t = grid.times_s[k] + tau * (grid.times_s[k + 1] - grid.times_s[k])
            assert np.array_equal(gait.stance(t), grid.interval_stance[k])
    assert abs(grid.n_intervals - 40) <= 8


@pytest.mark.parametrize("edf_limits", [False, True])
def test_assembled_derivatives_equal_automatic_ones(edf_limits: bool) -> None:
    """The NLP's block-assembled gradient, Jacobian and Lagrangian Hessian are exact."""
    cfg = CollocationConfig(
        start_time_s=1.5, horizon_s=1.0, n_intervals=12, free_final_time=True,
        edf_limits=edf_limits,
    )
    prob = build_problem(cfg)
    nlp = prob.nlp
    z, p = nlp.nlp["x"], nlp.nlp["p"]
    f, g = nlp.nlp["f"], nlp.nlp["g"]
    sigma = ca.MX.sym("s")
    lam = ca.MX.sym("l", g.numel())
    auto = ca.Function(
        "auto", [z, p, sigma, lam],
        [
            ca.gradient(f, z),
            ca.jacobian(g, z),
            ca.triu(ca.hessian(sigma * f + ca.dot(lam, g), z)[0]),
        ],
    )
    rng = np.random.default_rng(0)
    z0 = prob.z_guess + rng.normal(scale=0.05, size=prob.n_variables)
    lam0 = rng.normal(size=g.numel())
    grad_a, jac_a, hess_a = (np.asarray(ca.DM(v).full()) for v in auto(z0, prob.p, 0.7, lam0))
    _, grad_b = nlp.derivatives["grad_f"](z0, prob.p)
    _, jac_b = nlp.derivatives["jac_g"](z0, prob.p)
    hess_b = nlp.derivatives["hess_lag"](z0, prob.p, 0.7, lam0)
    assert np.allclose(np.asarray(ca.DM(grad_b).full()).ravel(), grad_a.ravel(), atol=1e-9)
    assert np.allclose(np.asarray(ca.DM(jac_b).full()), jac_a, atol=1e-9)
    assert np.allclose(np.asarray(ca.DM(hess_b).full()), hess_a, atol=1e-8)


def test_warm_start_from_a_solution_needs_few_iterations(headline) -> None:
    again = solve_collocation(HEADLINE, warm_start=headline)
    assert again.converged
    assert again.iterations <= max(8, headline.iterations // 3)
    assert again.objective == pytest.approx(headline.objective, rel=1e-6)


def test_receding_horizon_use_from_a_perturbed_state(headline) -> None:
    cfg = CollocationConfig(
        start_time_s=2.5, horizon_s=1.0, n_intervals=20, terminal_constraint=False
    )
    x0 = headline.state_at(2.5) + np.array([0.01, -0.005, 0.02, 0.05, 0.0, 0.1])
    first = solve_collocation(cfg, initial_state=x0)
    assert first.converged and first.max_defect <= 1e-6
    assert np.allclose(first.states[0], x0)
    assert first.times_s[0] == pytest.approx(2.5) and first.times_s[-1] == pytest.approx(3.5)
    # The next horizon, one knot later, warm-started from the previous solve.
    nxt = cfg.replace(start_time_s=2.55)
    x1 = first.state_at(2.55)
    warm = solve_collocation(nxt, initial_state=x1, warm_start=first)
    cold = solve_collocation(nxt, initial_state=x1)
    assert warm.converged and cold.converged
    assert warm.objective == pytest.approx(cold.objective, rel=1e-5, abs=1e-6)
    assert warm.iterations <= cold.iterations


def test_free_final_time_is_no_worse_than_fixed() -> None:
    fixed = solve_collocation(CollocationConfig(n_intervals=60))
    free = solve_collocation(CollocationConfig(n_intervals=60, free_final_time=True))
    assert fixed.converged and free.converged
    lo, hi = CollocationConfig().final_time_range
    assert lo * 6.0 - 1e-6 <= free.final_time_s <= hi * 6.0 + 1e-6
    # The fixed-time solution is feasible for the free problem (scale 1).
    assert free.objective <= fixed.objective + 1e-6 * abs(fixed.objective)
    assert free.max_defect <= 1e-6
