"""The collocation optimiser on the 3-D HROM, checked against first principles: Newton-Euler
dynamics written out here, 3-D friction cones at knots and between them, slope statics, the
sagittal problem as its frontal-plane-held special case, and a ramp yawed from the walk."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wair_gym.collocation import CollocationConfig, build_problem, solve_collocation, summarize
from wair_gym.collocation.body import BODY_3D, body_form
from wair_gym.collocation.footholds import lateral_footholds, stance_runs
from wair_gym.core.params import GRAVITY_MPS2, LEG_SIGN_Y, HuskyParams
from wair_gym.core.statics import minimum_static_thrust
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.hrom import Hrom3D, rotation_matrix
from wair_gym.hrom.kinematics import euler_rate_matrix

HEADLINE_3D = CollocationConfig(body="3d")
YAW_DEG = 20.0
YAWED = CollocationConfig(body="3d", ramp_yaw_deg=YAW_DEG)
LATERAL_M = 0.03
YAWED_PLACED = YAWED.replace(lateral_foothold_range_m=LATERAL_M)


@pytest.fixture(scope="module")
def headline():
    r = solve_collocation(HEADLINE_3D)
    assert r.converged, r.message
    return r


@pytest.fixture(scope="module")
def sagittal():
    r = solve_collocation(CollocationConfig())
    assert r.converged, r.message
    return r


@pytest.fixture(scope="module")
def yawed():
    r = solve_collocation(YAWED)
    assert r.converged, r.message
    return r


@pytest.fixture(scope="module")
def yawed_placed():
    r = solve_collocation(YAWED_PLACED)
    assert r.converged, r.message
    return r


# --- first-principles dynamics and transcription, written out independently -----------------


def _newton_euler_rates(result, x: np.ndarray, u: np.ndarray, contacts, grfs) -> np.ndarray:
    """dx/dt of the rigid body: Newton for the COM, Euler's equations in body axes."""
    m = result.params.hrom_mass_kg
    inertia = np.diag(result.params.body_inertia_kgm2)
    pos, euler, vel, rates = x[0:3], x[3:6], x[6:9], x[9:12]
    force = u[:3] + grfs.sum(axis=0) - np.array([0.0, 0.0, m * GRAVITY_MPS2])
    moment = u[3:] + sum(np.cross(c - pos, g) for c, g in zip(contacts, grfs, strict=True))
    e_mat = euler_rate_matrix(euler)
    omega = e_mat @ rates
    omega_dot = np.linalg.solve(
        inertia, rotation_matrix(euler).T @ moment - np.cross(omega, inertia @ omega)
    )
    eps = 1e-6
    e_dot = (euler_rate_matrix(euler + eps * rates) - euler_rate_matrix(euler - eps * rates)) / (
        2 * eps
    )
    euler_acc = np.linalg.solve(e_mat, omega_dot - e_dot @ rates)
    return np.concatenate([vel, rates, force / m, euler_acc])


def _interval_rates(result, k: int):
    contacts = result.data.contact_m[k]
    left, right = result.interval_grf(k)
    u0, u1 = result.thrust_wrench[k], result.thrust_wrench[k + 1]

    def f(x, tau):
        u = (1 - tau) * u0 + tau * u1
        g = (1 - tau) * left + tau * right
        return _newton_euler_rates(result, x, u, contacts, g)

    return f


def test_headline_converges_with_defects_recomputed_from_newton_euler(headline) -> None:
    r = headline
    assert r.body.name == "3d" and r.states.shape == (r.n_intervals + 1, 12)
    assert r.thrust_wrench.shape == (r.n_intervals + 1, 6)
    assert r.grf_N.shape == (r.n_intervals + 1, 4, 3)
    assert r.max_defect <= 1e-6
    worst = 0.0
    for k in range(r.n_intervals):
        f = _interval_rates(r, k)
        h = r.times_s[k + 1] - r.times_s[k]
        x0, x1 = r.states[k], r.states[k + 1]
        f0, f1 = f(x0, 0.0), f(x1, 1.0)
        x_mid = 0.5 * (x0 + x1) + h / 8 * (f0 - f1)
        defect = x1 - x0 - h / 6 * (f0 + 4 * f(x_mid, 0.5) + f1)
        worst = max(worst, float(np.max(np.abs(defect))))
    assert worst <= 1e-6
    assert np.allclose(r.states[0], r.data.ref_knots[0], atol=1e-9)
    assert np.allclose(r.states[-1], r.data.ref_knots[-1], atol=1e-7)


def test_acting_forces_reproduce_the_collocated_motion(headline) -> None:
    """RK4 of the Newton-Euler body under the piecewise-linear thrust and GRFs, interval by
    interval from each knot: it lands on the next knot."""
    r = headline
    worst = 0.0
    for k in range(0, r.n_intervals, 3):
        f = _interval_rates(r, k)
        h = r.times_s[k + 1] - r.times_s[k]
        x, n = r.states[k].copy(), 10
        for i in range(n):
            t0, dt = i / n, 1.0 / n
            k1 = f(x, t0)
            k2 = f(x + 0.5 * h * dt * k1, t0 + 0.5 * dt)
            k3 = f(x + 0.5 * h * dt * k2, t0 + 0.5 * dt)
            k4 = f(x + h * dt * k3, t0 + dt)
            x = x + h * dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        worst = max(worst, float(np.max(np.abs(x - r.states[k + 1]))))
    assert worst < 1e-3


def _check_cones(r) -> float:
    """Every stance GRF inside its 3-D cone with n.f >= f_min at knots and between them; returns
    the largest effective friction coefficient seen."""
    mu, f_min, tol = r.config.mu, r.config.f_min_N, 1e-6
    worst = 0.0
    for k in range(r.n_intervals):
        left, right = r.interval_grf(k)
        for leg in np.flatnonzero(r.interval_stance[k]):
            n = r.data.normal[k, leg]
            assert abs(np.linalg.norm(n) - 1.0) < 1e-12
            for tau in (0.0, 0.25, 0.5, 0.75, 1.0):
                f = (1 - tau) * left[leg] + tau * right[leg]
                f_n = f @ n
                f_tan = np.linalg.norm(f - f_n * n)
                assert f_n >= f_min - tol
                assert f_tan <= mu * f_n + tol
                worst = max(worst, f_tan / f_n)
    return worst


def test_every_3d_grf_inside_its_cone_at_knots_and_between(headline) -> None:
    worst = _check_cones(headline)
    # The cone is really used on the slope.
    assert worst == pytest.approx(HEADLINE_3D.mu, abs=1e-5)
    s = summarize(headline)
    assert s["grf_within_cone"] and s["max_mu_eff"] <= HEADLINE_3D.mu + 1e-6
    assert s["max_mu_eff_between_knots"] <= HEADLINE_3D.mu + 1e-6
    # The feet push sideways too (3-D cones, not a sagittal force in a 3-D array).
    lo, hi = s["grf_lateral_range_N"]
    assert lo < -1.0 and hi > 1.0


def test_thrust_and_leg_reach_limits(headline) -> None:
    p = headline.params
    assert np.all(np.linalg.norm(headline.thrust_wrench[:, :3], axis=1) <= p.max_total_thrust_N)
    s = summarize(headline)
    lo, hi = s["leg_length_range_m"]
    assert lo >= p.min_leg_length_m - 1e-6 and hi <= p.max_leg_length_m + 1e-6
    assert s["edf_min_norm_max_load_fraction"] <= 1.0


# --- statics and the sagittal special case ------------------------------------------------------


def _slope_window(r) -> np.ndarray:
    ground = r.ground
    ks = [
        k
        for k in range(r.n_intervals)
        if all(
            ground.on_incline(float(c[0]), float(c[1]))
            for c in r.data.contact_m[k, np.flatnonzero(r.interval_stance[k])]
        )
    ]
    return np.array(ks)


def _mean_force(r, ks: np.ndarray) -> np.ndarray:
    h = np.diff(r.times_s)[ks]
    u = 0.5 * (r.thrust_wrench[ks] + r.thrust_wrench[ks + 1])
    mean = (h[:, None] * u).sum(axis=0) / h.sum()
    return mean[:3] if r.body.name == "3d" else np.array([mean[0], 0.0, mean[1]])


def _check_statics(r) -> tuple[float, float, float]:
    """Momentum balance along the fall line with every foot in its cone; returns the mean thrust
    (parallel, into, lateral) in incline axes."""
    cfg, m = r.config, r.mass_kg
    ground = r.ground
    t, n = ground.fall_tangent, ground.slope_normal
    lat = np.cross(n, t)
    ks = _slope_window(r)
    assert ks.size >= 60 and np.all(np.diff(ks) == 1)
    mean = _mean_force(r, ks)
    par, into = mean @ t, -(mean @ n)
    assert par > 0.0 and into > 0.0
    dv = r.states[ks[-1] + 1, 6:9] - r.states[ks[0], 6:9]
    a = math.radians(cfg.slope_deg)
    shortfall = m * GRAVITY_MPS2 * (math.sin(a) - cfg.mu * math.cos(a))
    duration = r.times_s[ks[-1] + 1] - r.times_s[ks[0]]
    assert par + cfg.mu * into >= shortfall + m * (dv @ t - cfg.mu * (dv @ n)) / duration - 1e-6
    analytic = minimum_static_thrust(m, cfg.slope_deg, cfg.mu).norm_N
    assert 0.8 * analytic <= np.linalg.norm(mean) <= 1.5 * analytic
    return float(par), float(into), float(mean @ lat)


def test_slope_thrust_statics_consistent(headline) -> None:
    par, into, lateral = _check_statics(headline)
    # A straight ramp: no reason to push sideways on average.
    assert abs(lateral) < 0.02 * math.hypot(par, into)
    # Paper: forward and downward in the body frame.
    s = summarize(headline)
    b = s["thrust_mean_slope_body_frame_N"]
    assert b["forward"] > 0.0 and b["up"] < 0.0


def test_flat_ground_thrust_near_zero(headline) -> None:
    s = summarize(headline)
    assert s["thrust_mean_flat_N"] < 0.05 * headline.mass_kg * GRAVITY_MPS2


def test_sagittal_problem_is_the_3d_one_with_the_frontal_plane_held(headline, sagittal) -> None:
    """Same scenario (30 deg, mu 0.35): the 3-D plan's thrust along and into the slope agrees with
    the sagittal plan's within 5 %, and its frontal-plane motion stays at the reference."""
    ks3, ks2 = _slope_window(headline), _slope_window(sagittal)
    assert np.array_equal(ks3, ks2)
    f3, f2 = _mean_force(headline, ks3), _mean_force(sagittal, ks2)
    assert np.linalg.norm(f3 - f2) <= 0.05 * np.linalg.norm(f2)
    for comp in (0, 2):
        assert abs(f3[comp] - f2[comp]) <= 0.05 * abs(f2[comp])
    # x, z, pitch of the two plans agree closely; y, roll and yaw stay held near zero.
    assert np.max(np.abs(headline.states[:, [0, 2, 4]] - sagittal.states[:, :3])) < 5e-3
    assert np.max(np.abs(headline.states[:, 1])) < 5e-3
    assert np.degrees(np.max(np.abs(headline.states[:, [3, 5]]))) < 0.5
    # With the frontal plane free the 3-D plan needs the moment about the line through the two
    # stance feet (no foot force has any about it): the roll/yaw moments the sagittal one lacks.
    s = summarize(headline)
    assert s["thrust_max_abs_roll_moment_Nm"] > 0.1
    assert headline.objective >= sagittal.objective - 1e-6


# --- a ramp yawed from the walking direction -----------------------------------------------------


def test_yawed_ramp_geometry_from_first_principles() -> None:
    ramp = RampConfig(slope_deg=30.0)
    g = YawedRamp(ramp, 20.0)
    a, psi = math.radians(30.0), math.radians(20.0)
    # The normal is perpendicular to the surface: along the gradient of z - h(x, y).
    x, y, d = 1.6, 0.12, 1e-6
    dhdx = (g.height_m(x + d, y) - g.height_m(x - d, y)) / (2 * d)
    dhdy = (g.height_m(x, y + d) - g.height_m(x, y - d)) / (2 * d)
    n = np.array([-dhdx, -dhdy, 1.0]) / math.sqrt(1 + dhdx**2 + dhdy**2)
    assert np.allclose(n, g.normal_at(x, y), atol=1e-8)
    assert abs(g.fall_tangent @ g.slope_normal) < 1e-12
    # The steepest way up is the fall line, tan(a) steep; along the walk tan(a) cos(psi).
    assert math.hypot(dhdx, dhdy) == pytest.approx(math.tan(a), rel=1e-8)
    assert math.atan2(dhdy, dhdx) == pytest.approx(psi, abs=1e-8)
    assert math.tan(math.radians(g.path_slope_deg)) == pytest.approx(math.tan(a) * math.cos(psi))
    # The foot line is turned: at y > 0 the incline starts earlier along x.
    assert g.on_incline(ramp.slope_start_m - 0.02, 0.2) and not g.on_incline(
        ramp.slope_start_m - 0.02, -0.2
    )
    # A body parallel to the incline: R(roll, pitch, 0) e_z is the normal.
    pitch = -math.radians(g.path_slope_deg)
    r = rotation_matrix(np.array([g.body_roll_rad, pitch, 0.0]))
    assert np.allclose(r[:, 2], g.slope_normal, atol=1e-12)
    # The path ramp has this ramp's profile along y = 0.
    path = g.path_ramp()
    for xq in (0.5, 1.3, 2.0, 2.9):
        assert float(path.height_m(xq)) == pytest.approx(float(g.height_m(xq, 0.0)), abs=1e-12)
    # Unturned, it is the ramp itself.
    flat = YawedRamp(ramp, 0.0)
    assert flat.path_ramp() is ramp
    assert np.allclose(flat.normal_at(1.5, 0.3), ramp.normal_at(1.5))


def test_yawed_ramp_plan_pushes_up_the_fall_line(yawed) -> None:
    """The thrust follows the fall line, 20 deg to the left of the walk, and the statics of the
    true 30 deg slope (not the 28.5 deg path slope) hold along it."""
    r = yawed
    assert r.max_defect <= 1e-6
    assert _check_cones(r) == pytest.approx(YAWED.mu, abs=1e-5)
    par, into, lateral = _check_statics(r)
    assert abs(lateral) < 0.05 * math.hypot(par, into)
    mean = _mean_force(r, _slope_window(r))
    heading = math.degrees(math.atan2(mean[1], mean[0]))
    assert heading == pytest.approx(YAW_DEG, abs=3.0)
    # The body rolls with the cross-slope.
    s = summarize(r)
    assert s["cross_slope_deg"] > 10.0
    ks = _slope_window(r)
    assert np.mean(r.states[ks, 3]) == pytest.approx(r.ground.body_roll_rad, abs=math.radians(1))
    # Contacts lie on the yawed surface, and the stance normals are its normal.
    for k in ks[::10]:
        for leg in np.flatnonzero(r.interval_stance[k]):
            c = r.data.contact_m[k, leg]
            assert c[2] == pytest.approx(float(r.ground.height_m(c[0], c[1])), abs=1e-9)
            assert np.allclose(r.data.normal[k, leg], r.ground.slope_normal)


def test_only_the_3d_body_takes_a_yawed_ramp() -> None:
    with pytest.raises(ValueError, match="ramp_yaw_deg must be 0 with body 'sagittal'"):
        CollocationConfig(ramp_yaw_deg=20.0)
    with pytest.raises(ValueError, match=r"ramp_yaw_deg .*\[-45, 45\]"):
        CollocationConfig(body="3d", ramp_yaw_deg=60.0)
    with pytest.raises(ValueError, match="body must be one of"):
        CollocationConfig(body="2d")


# --- the model, the derivatives and bad input -----------------------------------------------------


def test_closed_form_accelerations_equal_the_euler_lagrange_ones() -> None:
    """Hrom3D's accelerations (closed Newton-Euler form) solve the Lagrangian's
    M dv/dt + h = B u_e + sum J^T lambda, built from its own mass matrix, bias and Jacobians."""
    model = Hrom3D(HuskyParams())
    f = model.functions
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-1.2, 1.2, 3)])
        v = rng.uniform(-3, 3, 6)
        u = rng.uniform(-20, 20, 6)
        contacts = q[:3] + rng.uniform(-0.5, 0.5, (4, 3))
        grfs = rng.uniform(-40, 40, (4, 3))
        rhs = np.asarray(f.input_matrix(q)) @ u - np.asarray(f.bias(q, v)).ravel()
        for c, g in zip(contacts, grfs, strict=True):
            rhs += np.asarray(f.contact_jacobian(q, c)).T @ g
        vdot_el = np.linalg.solve(np.asarray(f.mass_matrix(q, v)), rhs)
        assert np.allclose(model.accelerations(q, v, u, contacts, grfs), vdot_el, atol=1e-9)


@pytest.mark.parametrize(("lateral_m", "edf_limits"), [(0.0, False), (0.02, False), (0.02, True)])
def test_assembled_derivatives_equal_automatic_ones_3d(lateral_m: float, edf_limits: bool) -> None:
    cfg = CollocationConfig(
        body="3d", start_time_s=1.5, horizon_s=1.0, n_intervals=10, free_final_time=True,
        ramp_yaw_deg=15.0, lateral_foothold_range_m=lateral_m, edf_limits=edf_limits,
    )
    prob = build_problem(cfg)
    nlp = prob.nlp
    z, p, f, g = nlp.nlp["x"], nlp.nlp["p"], nlp.nlp["f"], nlp.nlp["g"]
    sigma, lam = ca.MX.sym("s"), ca.MX.sym("l", g.numel())
    auto = ca.Function(
        "auto", [z, p, sigma, lam],
        [ca.gradient(f, z), ca.jacobian(g, z),
         ca.triu(ca.hessian(sigma * f + ca.dot(lam, g), z)[0])],
    )
    rng = np.random.default_rng(1)
    z0 = prob.z_guess + rng.normal(scale=0.05, size=prob.n_variables)
    lam0 = rng.normal(size=g.numel())
    grad_a, jac_a, hess_a = (np.asarray(ca.DM(v).full()) for v in auto(z0, prob.p, 0.7, lam0))
    _, grad_b = nlp.derivatives["grad_f"](z0, prob.p)
    _, jac_b = nlp.derivatives["jac_g"](z0, prob.p)
    hess_b = nlp.derivatives["hess_lag"](z0, prob.p, 0.7, lam0)
    assert np.allclose(np.asarray(ca.DM(grad_b).full()).ravel(), grad_a.ravel(), atol=1e-9)
    assert np.allclose(np.asarray(ca.DM(jac_b).full()), jac_a, atol=1e-9)
    assert np.allclose(np.asarray(ca.DM(hess_b).full()), hess_a, atol=1e-8)


def test_3d_cone_row_is_the_second_order_cone() -> None:
    """The smooth row mu^2 f_n^2 - |f_tan|^2 >= 0 (with f_n >= f_min) accepts a force exactly when
    the angle from the normal is at most atan(mu)."""
    f, nrm, mu = ca.SX.sym("f", 3), ca.SX.sym("n", 3), ca.SX.sym("mu")
    cone = ca.Function("cone", [f, nrm, mu], [BODY_3D.cone(f, nrm, mu)])
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        force = rng.normal(scale=10.0, size=3) + 8.0 * n
        m = float(rng.uniform(0.1, 1.0))
        quad, f_n = np.asarray(cone(force, n, m)).ravel()
        angle = math.acos(np.clip(force @ n / np.linalg.norm(force), -1, 1))
        if f_n > 0:
            assert (quad >= 0) == (angle <= math.atan(m))
        assert f_n == pytest.approx(force @ n)


def test_3d_inputs_are_checked() -> None:
    with pytest.raises(ValueError, match=r"initial_state must have shape \(12,\) for body '3d'"):
        build_problem(HEADLINE_3D, initial_state=np.zeros(6))
    with pytest.raises(ValueError, match="roll_rad"):
        build_problem(HEADLINE_3D, initial_state=np.array([0, 0, 0.4, np.nan] + [0.0] * 8))
    assert body_form("3d") is BODY_3D
    with pytest.raises(ValueError, match="body must be one of sagittal, 3d"):
        body_form("planar")


def test_warm_start_must_be_of_the_same_body(sagittal) -> None:
    with pytest.raises(ValueError, match="warm_start is a 'sagittal' result"):
        solve_collocation(HEADLINE_3D, warm_start=sagittal)


# --- frontal-plane foot placement and the hip frontal joints -----------------------------------


def _hip_frontal_deg(r) -> tuple[np.ndarray, np.ndarray]:
    """Hip frontal angles of the real legs at the knots, by hand: in the hip frontal joint's
    y-z plane the hip sagittal joint sits ``offset`` outward and the foot below it, so the joint
    turns the line to the foot by atan2(y, -z) less the offset's own angle; and which legs
    stand at each knot."""
    p = r.params
    hf_joints = p.hip_positions_from_com_m()
    offset = abs(p.sagittal_hip_offset_m[1])
    out = np.zeros((r.n_intervals + 1, 4))
    for j, x in enumerate(r.states):
        rot = rotation_matrix(x[3:6])
        for leg in range(4):
            d = rot.T @ (r.data.foot_centre_knots_m[j, leg] - x[:3]) - hf_joints[leg]
            side = LEG_SIGN_Y[leg]
            below = math.sqrt(d[1] ** 2 + d[2] ** 2 - offset**2)
            angle = math.atan2(d[1], -d[2]) - math.atan2(side * offset, below)
            out[j, leg] = math.degrees(side * angle)
    standing = np.zeros(out.shape, dtype=bool)
    standing[:-1] |= r.interval_stance
    standing[1:] |= r.interval_stance
    return out, standing


def test_standing_legs_keep_their_hip_frontal_joints_in_range(
    headline, yawed, yawed_placed
) -> None:
    lo, hi = HuskyParams().hip_frontal_range_deg
    for r in (headline, yawed, yawed_placed):
        hf, standing = _hip_frontal_deg(r)
        assert np.all(hf[standing] >= lo - 1e-4) and np.all(hf[standing] <= hi + 1e-4)
        s = summarize(r)
        assert s["hip_frontal_stance_range_deg"] == pytest.approx(
            [hf[standing].min(), hf[standing].max()], abs=1e-6
        )
    # On the straight ramp the planned feet stand right below the hip sagittal joints.
    hf, standing = _hip_frontal_deg(headline)
    assert np.max(np.abs(hf[standing])) < 0.5


def test_feet_placed_across_the_walk_stay_pinned_and_save_thrust(yawed, yawed_placed) -> None:
    r = yawed_placed
    shifts = r.foothold_shifts_m
    assert shifts is not None and shifts.size == len(stance_runs(r.interval_stance))
    assert np.all(np.abs(shifts) <= LATERAL_M + 1e-6)
    assert np.max(np.abs(shifts)) > 0.01  # the optimiser does use them
    # Every stance foot stands still on the surface for its whole stance, moved across the walk
    # (along its plane) by its stance's shift from the planned foothold.
    planned = yawed.data.contact_m
    for r_idx, (leg, first, last) in enumerate(stance_runs(r.interval_stance)):
        c = r.data.contact_m[first : last + 1, leg]
        assert np.allclose(c, c[0], atol=1e-12)
        assert c[0, 1] - planned[first, leg, 1] == pytest.approx(shifts[r_idx], abs=1e-12)
        assert c[0, 2] == pytest.approx(float(r.ground.height_m(c[0, 0], c[0, 1])), abs=1e-9)
    assert r.max_defect <= 1e-6
    assert _check_cones(r) <= YAWED.mu + 1e-6
    _check_statics(r)
    # The planned footholds are a feasible choice, so moving them can only lower the optimum.
    assert r.objective < yawed.objective
    s = summarize(r)
    assert s["lateral_foothold_shift_range_m"] == pytest.approx(
        [shifts.min(), shifts.max()], abs=1e-12
    )


def test_shift_slots_blend_the_swing_between_its_stances() -> None:
    stance = np.array([[1, 0, 0, 1]] * 3 + [[0, 1, 1, 0]] * 3 + [[1, 0, 0, 1]] * 3, dtype=bool)
    times = np.linspace(0.0, 0.9, 10)
    lf = lateral_footholds(times, stance)
    runs = stance_runs(stance)
    assert runs[0] == (0, 0, 2) and runs[1] == (0, 6, 8)
    # FR stands in runs 0 and 1; in between it swings: weights go from run 0 to run 1.
    assert tuple(lf.mid_pairs[0, 0]) == (0, lf.zero_slot(0))
    assert tuple(lf.mid_weights[0, 0]) == (1.0, 0.0)
    for k in (3, 4, 5):
        a, b = lf.mid_pairs[k, 0]
        assert (a, b) == (0, 1)
        sigma = (0.5 * (times[k] + times[k + 1]) - times[3]) / (times[6] - times[3])
        assert lf.mid_weights[k, 0] == pytest.approx([1 - sigma, sigma])
    # HR swings first: only the stance after is in the horizon.
    assert tuple(lf.mid_pairs[0, 1]) == (2, lf.zero_slot(1))
    assert np.all(lf.knot_weights.sum(axis=-1) == pytest.approx(1.0))


def test_lateral_footholds_are_3d_only() -> None:
    with pytest.raises(ValueError, match="lateral_foothold_range_m must be 0 with body"):
        CollocationConfig(lateral_foothold_range_m=0.02)
    with pytest.raises(ValueError, match=r"lateral_foothold_range_m must be in \[0, 0.1\]"):
        CollocationConfig(body="3d", lateral_foothold_range_m=0.5)


def test_hip_frontal_limits_off_leaves_those_rows_unbounded_and_the_default_unrecorded() -> None:
    kept, free = build_problem(HEADLINE_3D), build_problem(HEADLINE_3D.replace(hip_frontal_limits=False))
    kinds = np.array(kept.constraint_kinds)
    rows = kinds == "hip_frontal"
    assert rows.sum() > 0 and kinds.tolist() == free.constraint_kinds
    lo, hi = np.radians(HuskyParams().hip_frontal_range_deg)
    np.testing.assert_allclose(kept.lbg[rows], lo)
    np.testing.assert_allclose(kept.ubg[rows], hi)
    assert np.all(np.isneginf(free.lbg[rows])) and np.all(np.isposinf(free.ubg[rows]))
    np.testing.assert_array_equal(kept.lbg[~rows], free.lbg[~rows])
    np.testing.assert_array_equal(kept.ubg[~rows], free.ubg[~rows])
    # The default is left out of the recorded settings (hashes of earlier plans hold); off is
    # recorded and read back.
    assert "hip_frontal_limits" not in HEADLINE_3D.to_dict()
    off = HEADLINE_3D.replace(hip_frontal_limits=False)
    assert CollocationConfig.from_dict(off.to_dict()) == off
    assert CollocationConfig.from_dict(HEADLINE_3D.to_dict()) == HEADLINE_3D
