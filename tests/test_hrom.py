"""HROM: Euler-Lagrange dynamics against first principles (energy, Newton-Euler), kinematics."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.hrom import (
    Hrom3D,
    HromSagittal,
    LegState,
    euler_lagrange,
    euler_rate_matrix,
    foot_position_m,
    leg_state_from_foot,
    rotation_matrix,
    wrench_world_to_body,
)
from wair_gym.hrom.kinematics import rot_x, rot_y, rot_z

PARAMS = HuskyParams()


@pytest.fixture(scope="module")
def model3d() -> Hrom3D:
    return Hrom3D(PARAMS)


@pytest.fixture(scope="module")
def sagittal() -> HromSagittal:
    return HromSagittal(PARAMS)


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _euler_rate_matrix_dot(euler: np.ndarray, euler_rate: np.ndarray) -> np.ndarray:
    """d/dt E(Phi), differentiated by hand from E = [[1,0,-sp],[0,cr,sr cp],[0,-sr,cr cp]]."""
    r, p, _ = euler
    dr, dp, _ = euler_rate
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    return np.array(
        [
            [0.0, 0.0, -cp * dp],
            [0.0, -sr * dr, cr * cp * dr - sr * sp * dp],
            [0.0, -cr * dr, -sr * cp * dr - cr * sp * dp],
        ]
    )


def _rk4(f, x: np.ndarray, dt: float) -> np.ndarray:
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_euler_lagrange_of_a_pendulum_matches_textbook() -> None:
    q = ca.SX.sym("q")
    v = ca.SX.sym("v")
    m, length, g = 2.0, 0.7, 9.81
    lagr = 0.5 * m * length**2 * v**2 + m * g * length * ca.cos(q)
    mass, bias = euler_lagrange(lagr, q, v)
    f = ca.Function("f", [q, v], [mass, bias])
    mv, hv = f(0.4, 1.3)
    assert float(mv) == pytest.approx(m * length**2)
    assert float(hv) == pytest.approx(m * g * length * math.sin(0.4))


def test_rotation_matrix_is_zyx(model3d: Hrom3D) -> None:
    e = np.array([0.3, -0.5, 1.1])
    expected = rot_z(1.1) @ rot_y(-0.5) @ rot_x(0.3)
    assert np.allclose(rotation_matrix(e), expected, atol=1e-14)
    # Nose-up about +y is a negative pitch: the body x axis then points upward.
    assert rotation_matrix(np.array([0.0, -0.3, 0.0]))[2, 0] > 0.0


def test_euler_rate_matrix_gives_body_angular_velocity() -> None:
    # omega^B from the rotation itself: skew(omega^B) = R^T dR/dt.
    rng = np.random.default_rng(3)
    for _ in range(5):
        e = rng.uniform(-1.0, 1.0, 3)
        de = rng.uniform(-2.0, 2.0, 3)
        h = 1e-6
        r_dot = (rotation_matrix(e + h * de) - rotation_matrix(e - h * de)) / (2 * h)
        w = rotation_matrix(e).T @ r_dot
        omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
        assert np.allclose(euler_rate_matrix(e) @ de, omega, atol=1e-8)


def test_energy_conserved_free_flight_3d(model3d: Hrom3D) -> None:
    """No contact, no thrust, tumbling in 3D: total energy is constant along an RK4 solution."""
    zero_u = np.zeros(6)

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[6:], model3d.accelerations(x[:6], x[6:], zero_u)])

    x = np.array([0.1, -0.2, 0.5, 0.2, -0.3, 0.4, 0.5, 0.2, 1.0, 3.0, -2.0, 4.0])
    e0 = model3d.energy_J(x[:6], x[6:])
    kinetic0 = e0 - model3d.mass_kg * GRAVITY_MPS2 * x[2]
    dt = 2e-4
    drift = 0.0
    for _ in range(2500):
        x = _rk4(f, x, dt)
        drift = max(drift, abs(model3d.energy_J(x[:6], x[6:]) - e0))
        assert abs(x[4]) < 1.4  # keep clear of the Z-Y-X gimbal singularity
    # The body really rotated about all three axes.
    assert np.all(np.abs(x[9:]) > 1e-3)
    assert drift / kinetic0 < 1e-9


def test_energy_conserved_free_flight_sagittal(sagittal: HromSagittal) -> None:
    zero_u = np.zeros(3)

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[3:], sagittal.accelerations(x[:3], x[3:], zero_u)])

    x = np.array([0.0, 0.4, -0.2, 0.4, 1.5, 5.0])
    e0 = sagittal.energy_J(x[:3], x[3:])
    for _ in range(1000):
        x = _rk4(f, x, 5e-4)
    assert abs(sagittal.energy_J(x[:3], x[3:]) - e0) / e0 < 1e-10
    # Free flight: the parabola is exact.
    assert x[1] == pytest.approx(0.4 + 1.5 * 0.5 - 0.5 * GRAVITY_MPS2 * 0.25, abs=1e-9)


def test_euler_lagrange_matches_newton_euler_3d(model3d: Hrom3D) -> None:
    rng = np.random.default_rng(7)
    m = model3d.mass_kg
    inertia = model3d.inertia_kgm2
    for _ in range(20):
        q = np.concatenate([rng.uniform(-1, 1, 3), rng.uniform(-1.0, 1.0, 3)])
        v = rng.uniform(-3, 3, 6)
        u = rng.uniform(-20, 20, 6)
        contacts = q[:3] + rng.uniform(-0.5, 0.5, (4, 3))
        grfs = rng.uniform(-40, 40, (4, 3))
        vdot = model3d.accelerations(q, v, u, contacts, grfs)

        pos, euler, euler_rate = q[:3], q[3:], v[3:]
        rot = rotation_matrix(euler)
        e_mat = euler_rate_matrix(euler)
        omega = e_mat @ euler_rate
        # Newton: linear momentum of the COM.
        force = u[:3] + grfs.sum(axis=0) - np.array([0.0, 0.0, m * GRAVITY_MPS2])
        assert np.allclose(vdot[:3], force / m, rtol=1e-10, atol=1e-10)
        # Euler: I domega/dt + omega x I omega = torque, all in body axes.
        torque_w = u[3:] + sum(np.cross(c - pos, g) for c, g in zip(contacts, grfs, strict=True))
        torque_b = rot.T @ torque_w
        omega_dot_ne = np.linalg.solve(inertia, torque_b - np.cross(omega, inertia @ omega))
        omega_dot_el = e_mat @ vdot[3:] + _euler_rate_matrix_dot(euler, euler_rate) @ euler_rate
        assert np.allclose(omega_dot_el, omega_dot_ne, rtol=1e-8, atol=1e-8)


def test_euler_lagrange_matches_newton_euler_sagittal(sagittal: HromSagittal) -> None:
    rng = np.random.default_rng(11)
    m, iyy = sagittal.mass_kg, sagittal.inertia_yy_kgm2
    for _ in range(20):
        q = rng.uniform(-1, 1, 3)
        v = rng.uniform(-3, 3, 3)
        u = rng.uniform(-20, 20, 3)
        contacts = q[:2] + rng.uniform(-0.5, 0.5, (4, 2))
        grfs = rng.uniform(-40, 40, (4, 2))
        vdot = sagittal.accelerations(q, v, u, contacts, grfs)
        force = u[:2] + grfs.sum(axis=0) - np.array([0.0, m * GRAVITY_MPS2])
        d = contacts - q[:2]
        # Moment about +y of a force at offset (dx, dz): dz fx - dx fz.
        torque = u[2] + np.sum(d[:, 1] * grfs[:, 0] - d[:, 0] * grfs[:, 1])
        assert np.allclose(vdot[:2], force / m, rtol=1e-12, atol=1e-10)
        assert vdot[2] == pytest.approx(torque / iyy, rel=1e-10)


def test_sagittal_form_is_3d_form_restricted_to_the_plane(
    model3d: Hrom3D, sagittal: HromSagittal
) -> None:
    rng = np.random.default_rng(5)
    for _ in range(10):
        x, z, pitch = rng.uniform(-1, 1, 3)
        vx, vz, rate = rng.uniform(-2, 2, 3)
        u = rng.uniform(-10, 10, 3)
        c2 = np.array([x, z]) + rng.uniform(-0.5, 0.5, (4, 2))
        g2 = rng.uniform(-30, 30, (4, 2))
        # Feet off the midline: their lateral offsets only make roll/yaw moments.
        y = np.array([-0.1, -0.1, 0.1, 0.1])
        c3 = np.column_stack([c2[:, 0], y, c2[:, 1]])
        g3 = np.column_stack([g2[:, 0], np.zeros(4), g2[:, 1]])
        a3 = model3d.accelerations(
            np.array([x, 0.0, z, 0.0, pitch, 0.0]),
            np.array([vx, 0.0, vz, 0.0, rate, 0.0]),
            np.array([u[0], 0.0, u[1], 0.0, u[2], 0.0]),
            c3,
            g3,
        )
        a2 = sagittal.accelerations(
            np.array([x, z, pitch]), np.array([vx, vz, rate]), u, c2, g2
        )
        assert np.allclose(a3[[0, 2, 4]], a2, rtol=1e-9, atol=1e-9)


def test_contact_jacobian_is_the_velocity_of_a_body_fixed_point(model3d: Hrom3D) -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(-0.8, 0.8, 6)
    v = rng.uniform(-1, 1, 6)
    c = q[:3] + np.array([0.2, -0.1, -0.4])
    r_body = rotation_matrix(q[3:]).T @ (c - q[:3])
    jac = np.asarray(model3d.functions.contact_jacobian(q, c))
    h = 1e-6

    def point(qq: np.ndarray) -> np.ndarray:
        return qq[:3] + rotation_matrix(qq[3:]) @ r_body

    vel_fd = (point(q + h * v) - point(q - h * v)) / (2 * h)
    assert np.allclose(jac @ v, vel_fd, atol=1e-8)


def test_forward_kinematics_by_hand() -> None:
    hip = PARAMS.hip_positions_from_com_m()[0]
    com = np.array([0.3, 0.0, 0.5])
    # Level body, phi positive swings the foot backward.
    foot = foot_position_m(com, np.zeros(3), hip, LegState(0.3, 0.0, 0.4))
    assert np.allclose(foot, com + hip + 0.4 * np.array([-math.sin(0.3), 0.0, -math.cos(0.3)]))
    # gamma positive moves the foot towards +y.
    foot = foot_position_m(com, np.zeros(3), hip, LegState(0.0, 0.2, 0.4))
    assert np.allclose(foot, com + hip + 0.4 * np.array([0.0, math.sin(0.2), -math.cos(0.2)]))
    # Pitched body: the leg turns with it.
    e = np.array([0.0, -0.5, 0.0])
    foot = foot_position_m(com, e, hip, LegState(0.0, 0.0, 0.4))
    assert np.allclose(foot, com + rot_y(-0.5) @ (hip + np.array([0.0, 0.0, -0.4])))


def test_leg_inverse_kinematics_round_trip() -> None:
    rng = np.random.default_rng(9)
    hips = PARAMS.hip_positions_from_com_m()
    for _ in range(50):
        com = rng.uniform(-1, 1, 3)
        e = rng.uniform(-0.6, 0.6, 3)
        leg = LegState(rng.uniform(-1.2, 1.2), rng.uniform(-1.0, 1.0), rng.uniform(0.2, 0.45))
        hip = hips[rng.integers(4)]
        foot = foot_position_m(com, e, hip, leg)
        back = leg_state_from_foot(com, e, hip, foot)
        assert back.length_m == pytest.approx(leg.length_m, abs=1e-12)
        assert back.phi_rad == pytest.approx(leg.phi_rad, abs=1e-10)
        assert back.gamma_rad == pytest.approx(leg.gamma_rad, abs=1e-10)
        assert np.linalg.norm(foot - (com + rotation_matrix(e) @ hip)) == pytest.approx(
            leg.length_m
        )


def test_leg_inverse_kinematics_rejects_a_foot_at_the_hip() -> None:
    hip = PARAMS.hip_positions_from_com_m()[0]
    with pytest.raises(ValueError, match="hip-to-foot distance"):
        leg_state_from_foot(np.zeros(3), np.zeros(3), hip, hip)


def test_wrench_world_to_body_rotates_with_pitch() -> None:
    # On a nose-up body (pitch -30 deg) a force straight up the slope is along body +x.
    a = math.radians(30.0)
    w = np.array([math.cos(a), math.sin(a), 0.7])
    b = wrench_world_to_body(w, -a)
    assert np.allclose(b, [1.0, 0.0, 0.7], atol=1e-12)
    # Inverse check through the rotation matrix.
    r = rotation_matrix(np.array([0.0, -a, 0.0]))
    assert np.allclose(r[[0, 2]][:, [0, 2]] @ b[:2], w[:2])
