"""Thrust allocation, what MuJoCo really applies, spool-up lag, and thrust-assisted standing."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from wair_gym.core.params import HuskyParams
from wair_gym.core.statics import friction_shortfall_N, minimum_static_thrust
from wair_gym.core.terrain import RampConfig
from wair_gym.model.builder import build_model
from wair_gym.model.names import BODY_MODES, ModelIndex
from wair_gym.model.poses import place_standing
from wair_gym.model.thrusters import (
    SAGITTAL_ROWS,
    ThrustAllocator,
    applied_wrench,
    sagittal_to_wrench,
)

PARAMS = HuskyParams()
ALLOC = ThrustAllocator(PARAMS)


def test_allocation_is_the_least_norm_exact_solution() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        wrench = rng.uniform(-1.0, 1.0, 6) * np.array([5, 5, 5, 0.5, 0.5, 0.5])
        alloc = ALLOC.allocate(wrench)
        assert not alloc.saturated
        np.testing.assert_allclose(alloc.achieved_wrench, wrench, atol=1e-10)
        # Least norm: no other exact solution is shorter, i.e. the solution has no component
        # in the null space of the allocation matrix.
        f = alloc.edf_thrust_N.ravel()
        _, _, vt = np.linalg.svd(ALLOC.allocation_matrix)
        null = vt[6:]
        np.testing.assert_allclose(null @ f, 0.0, atol=1e-10)


def test_allocation_matrix_is_force_sum_and_moments_about_the_com() -> None:
    f = np.zeros((4, 3))
    f[0] = [0.0, 0.0, 2.0]  # FR EDF pushing up
    w = ALLOC.wrench_of(f)
    r = np.asarray(PARAMS.edf_positions_m[0]) - np.asarray(PARAMS.com_offset_m)
    np.testing.assert_allclose(w[:3], f[0])
    np.testing.assert_allclose(w[3:], np.cross(r, f[0]))


def test_saturated_allocation_keeps_each_edf_in_its_limit() -> None:
    big = np.array([80.0, 0.0, 40.0, 0.0, 3.0, 0.0])
    alloc = ALLOC.allocate(big)
    assert alloc.saturated
    norms = np.linalg.norm(alloc.edf_thrust_N, axis=1)
    assert np.all(norms <= PARAMS.max_thrust_per_edf_N * (1 + 1e-12))
    np.testing.assert_allclose(alloc.achieved_wrench, ALLOC.wrench_of(alloc.edf_thrust_N))
    assert np.linalg.norm(alloc.achieved_wrench[:3]) < np.linalg.norm(big[:3])


def test_advertised_limits_are_unsaturated_along_every_axis() -> None:
    for axis in range(6):
        unit = np.eye(6)[axis]
        limit = ALLOC.max_force_N if axis < 3 else ALLOC.max_moment_Nm
        assert not ALLOC.allocate(0.999 * limit * unit).saturated
    assert ALLOC.max_force_N <= PARAMS.max_total_thrust_N


def test_sagittal_wrench_maps_to_fx_fz_my() -> None:
    alloc = ALLOC.allocate_sagittal(np.array([3.0, -2.0, 0.4]))
    np.testing.assert_allclose(alloc.achieved_wrench, [3.0, 0.0, -2.0, 0.0, 0.4, 0.0], atol=1e-10)
    np.testing.assert_allclose(sagittal_to_wrench(np.array([1.0, 2.0, 3.0]))[list(SAGITTAL_ROWS)],
                               [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="wrench_sagittal must have shape"):
        sagittal_to_wrench(np.zeros(6))
    with pytest.raises(ValueError, match="wrench must be a finite array of shape"):
        ALLOC.allocate(np.array([1.0, np.nan, 0, 0, 0, 0]))


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_mujoco_applies_the_commanded_wrench_after_spool_up(body_mode: str) -> None:
    model = build_model(PARAMS, RampConfig(slope_deg=30.0, mu=0.35), body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
    wrench = np.array([6.0, 0.0, -4.0, 0.0, 0.5, 0.0])
    if body_mode == "3d":
        wrench = np.array([6.0, 1.5, -4.0, 0.3, 0.5, -0.2])
    ALLOC.apply(data, idx, wrench)
    tau = PARAMS.edf_time_constant_s
    steps_tau = round(tau / model.opt.timestep)
    mujoco.mj_step(model, data, nstep=steps_tau)
    # First-order lag: 1 - 1/e of the command after one time constant.
    mujoco.mj_forward(model, data)
    nonzero = wrench != 0
    frac = applied_wrench(model, data, idx)[nonzero] / wrench[nonzero]
    np.testing.assert_allclose(frac, 1.0 - math.exp(-1.0), rtol=0.02)
    mujoco.mj_step(model, data, nstep=12 * steps_tau)
    mujoco.mj_forward(model, data)
    got = applied_wrench(model, data, idx)
    np.testing.assert_allclose(got, wrench, rtol=0.01, atol=1e-3)
    # Independent check on what reaches the dynamics: the generalized force of the thrusters on
    # the root joints equals that of the wrench applied at the torso COM.
    rot = data.xmat[idx.torso_body].reshape(3, 3)
    expected = np.zeros(model.nv)
    mujoco.mj_applyFT(model, data, rot @ wrench[:3], rot @ wrench[3:],
                      data.xipos[idx.torso_body].copy(), idx.torso_body, expected)
    # Joint servos act on their own joint only, so on the root rows qfrc_actuator is the thrust.
    root = idx.root_dof_adr
    np.testing.assert_allclose(data.qfrc_actuator[root], expected[root], rtol=0.01, atol=1e-3)


def _stand_with_thrust(fraction: float, body_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and COM displacement along the 30 deg slope (mu 0.35) over 2 s with a constant
    thrust of ``fraction`` times the analytic minimum, in its direction."""
    ramp = RampConfig(slope_deg=30.0, mu=0.35)
    model = build_model(PARAMS, ramp, body_mode)
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    mass = float(np.sum(model.body_mass))
    thrust_world = fraction * minimum_static_thrust(mass, ramp.slope_deg, ramp.mu).world_N
    place_standing(model, data, idx, PARAMS, ramp, 1.0, thrust_world_N=thrust_world)

    def command() -> None:
        rot = data.xmat[idx.torso_body].reshape(3, 3)
        ALLOC.apply(data, idx, np.concatenate([rot.T @ thrust_world, np.zeros(3)]))

    command()
    # Start with the fans spun up, as if the thrust had been held before letting go.
    data.act[model.actuator_actadr[idx.thrust_actuators.ravel()]] = data.ctrl[
        idx.thrust_actuators.ravel()
    ]
    mujoco.mj_forward(model, data)
    start = ramp.distance_along_slope_m(data.subtree_com[idx.torso_body])
    times, disp = [], []
    for _ in range(round(2.0 / model.opt.timestep)):
        command()
        mujoco.mj_step(model, data)
        times.append(data.time)
        disp.append(ramp.distance_along_slope_m(data.subtree_com[idx.torso_body]) - start)
    return np.array(times), np.array(disp)


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_thrust_above_the_minimum_holds_on_30_deg(body_mode: str) -> None:
    _, disp = _stand_with_thrust(1.2, body_mode)
    assert np.max(np.abs(disp)) < 0.02


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_thrust_below_the_minimum_slides_at_the_coulomb_rate(body_mode: str) -> None:
    t, disp = _stand_with_thrust(0.8, body_mode)
    assert disp[-1] < -0.05
    # With thrust k times the minimum along (1, mu), the net force down the slope is
    # (1 - k) m g (sin(alpha) - mu cos(alpha)); fit the acceleration.
    mass = PARAMS.total_mass_kg
    expected = -(1.0 - 0.8) * friction_shortfall_N(mass, 30.0, 0.35) / mass
    window = t > 0.2
    fitted = 2.0 * np.polyfit(t[window], disp[window], 2)[0]
    assert fitted == pytest.approx(expected, rel=0.05)


def test_allocation_matches_the_pseudo_inverse_and_norm_limits() -> None:
    # First principles: f = pinv(A) w per EDF, scaled to the limit where its norm exceeds it.
    rng = np.random.default_rng(11)
    limit = PARAMS.max_thrust_per_edf_N
    n_saturated = 0
    for _ in range(300):
        wrench = rng.uniform(-1.0, 1.0, 6) * np.array([80, 80, 80, 6, 6, 6]) * rng.uniform(0, 1.5)
        alloc = ALLOC.allocate(wrench)
        f = (np.linalg.pinv(ALLOC.allocation_matrix) @ wrench).reshape(4, 3)
        norms = np.linalg.norm(f, axis=1)
        over = norms > limit
        f[over] *= (limit / norms[over])[:, None]
        np.testing.assert_allclose(alloc.edf_thrust_N, f, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(alloc.saturated_edfs, over)
        np.testing.assert_allclose(alloc.achieved_wrench, ALLOC.allocation_matrix @ f.ravel(),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(alloc.requested_wrench, wrench)
        n_saturated += int(over.any())
    assert 30 < n_saturated < 270


@pytest.mark.parametrize("body_mode", BODY_MODES)
def test_applied_wrench_matches_mujocos_transmission_in_random_states(body_mode: str) -> None:
    # Independent of the site frames read here: MuJoCo's own transmission of the thrust
    # actuators (leg servos switched off) to generalized forces equals the applied wrench's.
    model = build_model(PARAMS, RampConfig(slope_deg=20.0, mu=0.35), body_mode)
    idx = ModelIndex.from_model(model)
    legs = idx.leg_actuators.ravel()
    model.actuator_gainprm[legs] = 0.0
    model.actuator_biasprm[legs] = 0.0
    data = mujoco.MjData(model)
    rng = np.random.default_rng(12)
    thrust = idx.thrust_actuators.ravel()
    for _ in range(25):
        mujoco.mj_resetDataKeyframe(model, data, idx.home_key)
        data.qpos[idx.leg_qpos_adr.ravel()] += rng.uniform(-0.3, 0.3, 12)
        if body_mode == "3d":
            quat = rng.standard_normal(4)
            data.qpos[idx.root_qpos_adr[3:7]] = quat / np.linalg.norm(quat)
        else:
            data.qpos[idx.root_qpos_adr[2]] = rng.uniform(-1.0, 1.0)
        data.act[model.actuator_actadr[thrust]] = rng.uniform(-15.0, 15.0, thrust.size)
        mujoco.mj_forward(model, data)
        w = applied_wrench(model, data, idx)
        rot = data.xmat[idx.torso_body].reshape(3, 3)
        expected = np.zeros(model.nv)
        mujoco.mj_applyFT(model, data, rot @ w[:3], rot @ w[3:],
                          data.xipos[idx.torso_body].copy(), idx.torso_body, expected)
        np.testing.assert_allclose(data.qfrc_actuator, expected, rtol=1e-10, atol=1e-10)
        assert np.abs(w).max() > 1.0


def _wrench_from_geometry(edf_thrust_N: np.ndarray) -> np.ndarray:
    """COM wrench of body-frame EDF vectors recomputed from the EDF positions: sum of forces and
    of r_i x f_i (independent of the allocator's matrix)."""
    r = np.asarray(PARAMS.edf_positions_m) - np.asarray(PARAMS.com_offset_m)
    return np.concatenate([edf_thrust_N.sum(axis=0), np.cross(r, edf_thrust_N).sum(axis=0)])


def _least_norm_oracle(wrench: np.ndarray, start: np.ndarray) -> np.ndarray:
    """SciPy's SLSQP on min |f|^2 s.t. the wrench and the norm limits (an independent solver)."""
    from scipy.optimize import minimize

    limit = PARAMS.max_thrust_per_edf_N
    res = minimize(
        lambda f: 0.5 * f @ f, start, jac=lambda f: f, method="SLSQP",
        constraints=[
            {"type": "eq", "fun": lambda f: _wrench_from_geometry(f.reshape(4, 3)) - wrench},
            {"type": "ineq", "fun": lambda f: limit**2 - (f.reshape(4, 3) ** 2).sum(axis=1)},
        ],
        options={"ftol": 1e-12, "maxiter": 500},
    )
    assert res.success, res.message
    return res.x.reshape(4, 3)


def test_within_limits_meets_every_feasible_wrench_exactly_with_the_least_norm() -> None:
    # Wrenches the EDFs can make by construction: vectors inside the limits, all four near one
    # random direction and near their limit, where the least-norm split mostly asks one EDF
    # for more than it has (and then loses the wrench).
    rng = np.random.default_rng(5)
    limit = PARAMS.max_thrust_per_edf_N
    pinv_lost = 0
    for _ in range(40):
        directions = rng.standard_normal(3) + 0.3 * rng.standard_normal((4, 3))
        directions /= np.linalg.norm(directions, axis=1)[:, None]
        f_true = directions * limit * rng.uniform(0.97, 1.0, 4)[:, None]
        wrench = _wrench_from_geometry(f_true)
        alloc = ALLOC.allocate_within_limits(wrench)
        assert alloc.exact
        np.testing.assert_allclose(_wrench_from_geometry(alloc.edf_thrust_N), wrench, atol=1e-6)
        assert np.all(np.linalg.norm(alloc.edf_thrust_N, axis=1) <= limit * (1 + 1e-12))
        assert np.linalg.norm(alloc.edf_thrust_N) <= np.linalg.norm(f_true) + 1e-9
        if ALLOC.allocate(wrench).saturated:
            pinv_lost += 1
            oracle = _least_norm_oracle(wrench, f_true.ravel())
            assert np.linalg.norm(alloc.edf_thrust_N) == pytest.approx(
                np.linalg.norm(oracle), rel=1e-5
            )
            # At least one EDF's limit is what makes the least-norm split infeasible.
            assert alloc.saturated
    assert pinv_lost >= 20


def test_within_limits_is_the_least_norm_allocation_when_that_fits() -> None:
    rng = np.random.default_rng(6)
    for _ in range(20):
        wrench = rng.uniform(-1.0, 1.0, 6) * np.array([5, 5, 5, 0.5, 0.5, 0.5])
        a, b = ALLOC.allocate_within_limits(wrench), ALLOC.allocate(wrench)
        assert not b.saturated and not a.saturated and a.exact
        np.testing.assert_array_equal(a.edf_thrust_N, b.edf_thrust_N)


def test_within_limits_reports_a_wrench_beyond_the_edfs_and_comes_closest() -> None:
    from scipy.optimize import minimize

    limit = PARAMS.max_thrust_per_edf_N
    lever = ALLOC.moment_error_lever_m
    rng = np.random.default_rng(8)
    for wrench in (np.array([70.0, 0.0, 10.0, 0.0, 1.0, 0.0]),
                   np.array([0.0, 0.0, 20.0, 0.0, 6.0, 0.0]),
                   rng.uniform(-1, 1, 6) * np.array([60, 60, 60, 8, 8, 8])):
        alloc = ALLOC.allocate_within_limits(wrench)
        assert not alloc.exact and alloc.saturated
        np.testing.assert_allclose(alloc.wrench_error, alloc.achieved_wrench - wrench)
        np.testing.assert_allclose(alloc.achieved_wrench, _wrench_from_geometry(alloc.edf_thrust_N),
                                   atol=1e-9)
        assert np.all(np.linalg.norm(alloc.edf_thrust_N, axis=1) <= limit * (1 + 1e-12))

        def miss(f: np.ndarray, wrench: np.ndarray = wrench) -> float:
            e = _wrench_from_geometry(f.reshape(4, 3)) - wrench
            return 0.5 * float(e[:3] @ e[:3] + e[3:] @ e[3:] / lever**2)

        # No point of an independent solver's search comes closer than the allocation.
        best = minimize(
            miss, np.zeros(12), method="SLSQP",
            constraints=[{"type": "ineq",
                          "fun": lambda f: limit**2 - (f.reshape(4, 3) ** 2).sum(axis=1)}],
            options={"ftol": 1e-12, "maxiter": 500},
        )
        assert miss(alloc.edf_thrust_N.ravel()) <= best.fun + 1e-6


def test_a_lagging_edf_never_exceeds_its_limit() -> None:
    # Commands at the limit that swing through opposite directions: the first-order lag mixes
    # them, and the norm ball is convex, so what the EDF makes stays inside it.
    model = build_model(PARAMS, RampConfig(slope_deg=0.0, mu=0.35), "sagittal")
    data = mujoco.MjData(model)
    idx = ModelIndex.from_model(model)
    limit = PARAMS.max_thrust_per_edf_N
    acts = model.actuator_actadr[idx.thrust_actuators]
    peak = 0.0
    for angle in np.linspace(0.0, 3.0 * math.pi, 40):
        command = limit * np.array([math.cos(angle), 0.0, math.sin(angle)])
        data.ctrl[idx.thrust_actuators] = -command if int(angle) % 2 else command
        for _ in range(5):
            mujoco.mj_step(model, data)
            peak = max(peak, float(np.linalg.norm(data.act[acts], axis=1).max()))
    assert 0.5 * limit < peak <= limit * (1 + 1e-12)


def test_allocator_pickles_after_building_its_programs() -> None:
    import pickle

    alloc = ThrustAllocator(PARAMS)
    big = np.array([70.0, 0.0, 10.0, 0.0, 1.0, 0.0])
    first = alloc.allocate_within_limits(big)
    copy = pickle.loads(pickle.dumps(alloc))
    np.testing.assert_allclose(copy.allocate_within_limits(big).edf_thrust_N, first.edf_thrust_N)


def test_moment_error_lever_is_validated() -> None:
    with pytest.raises(ValueError, match=r"moment_error_lever_m must be in \(0, inf\), got 0.0"):
        ThrustAllocator(PARAMS, moment_error_lever_m=0.0)
