"""Equations of motion of the HROM, derived by Euler-Lagrange in CasADi SX.

The body is one rigid body with the whole robot's mass (``params.hrom_mass_kg``: the torso and the
four legs lumped together so that the HROM's statics match the MuJoCo robot) and the torso's
rotational inertia ``params.body_inertia_kgm2`` about the COM (the legs' own inertia is left out:
the paper's legs are massless). The Lagrangian is

    L = 1/2 m |dp_B/dt|^2 + 1/2 omega_B^T I_B omega_B - m g z_B,

(the paper's eq. for K drops the 1/2 of the rotational term; that is a typo, the 1/2 is needed for
energy conservation). Euler-Lagrange gives

    M(q) dv/dt + h(q, v) = B(q) u_e + sum_i J_i(q)^T lambda_i,

with ``v = dq/dt``. The thrust wrench ``u_e = [f_t; m_t]`` acts at the COM and is expressed in
WORLD axes; :func:`wrench_world_to_body` converts it for plots in the body frame.
``lambda_i`` is the ground reaction force (GRF) of foot i in world axes, acting at its contact
point, and ``J_i`` is the Jacobian of that point moving rigidly with the body: massless legs with
actuated hips pass a point force at the foot on to the body unchanged, so the leg coordinates
themselves do not enter the body dynamics.

On the multipliers. The paper solves lambda_i from the no-slip conditions J_i dv/dt + dJ_i/dt v = 0.
With two pinned stance feet in the sagittal plane that gives 4 conditions on 3 body coordinates, so
the multipliers are not unique: an internal force along the line between the feet changes nothing.
The collocation problem therefore makes the GRFs decision variables inside their friction cones
and enforces no-slip by pinning each stance foot at its foothold (the leg state then follows from
body pose and foothold, :func:`wair_gym.hrom.kinematics.leg_state_from_foot`). These models only
provide the dynamics with the GRFs as inputs.

Two forms: :class:`Hrom3D` (q = [x, y, z, roll, pitch, yaw], 6 DOF, wrench in R^6) and
:class:`HromSagittal` (q = [x, z, pitch], 3 DOF, wrench [f_x, f_z, m_y]), the form the paper's
results use with frontal-plane motion constrained.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.hrom.kinematics import (
    euler_rate_matrix_inverse_sx,
    euler_rate_matrix_sx,
    rotation_matrix_sx,
)

N_LEGS = 4


def euler_lagrange(lagrangian: ca.SX, q: ca.SX, v: ca.SX) -> tuple[ca.SX, ca.SX]:
    """M(q, v) and h(q, v) of d/dt(dL/dv) - dL/dq = Q for generalised velocities v = dq/dt.

    d/dt(dL/dv) = (d^2L/dv dv) dv/dt + (d^2L/dv dq) v, so M = d^2L/dv^2 and
    h = (d^2L/dv dq) v - dL/dq (Coriolis, centrifugal and gravity terms).
    """
    dl_dv = ca.gradient(lagrangian, v)
    mass = ca.jacobian(dl_dv, v)
    bias = ca.jacobian(dl_dv, q) @ v - ca.gradient(lagrangian, q)
    return mass, bias


@dataclass(frozen=True)
class HromFunctions:
    """CasADi functions of one HROM form (all SX, so calling them on SX inlines them).

    ``nq`` generalised coordinates, ``nu`` wrench components, ``nc`` components per GRF. Contact
    inputs are matrices with one column per leg in LEG_NAMES order; a swing leg gets a zero GRF.
    """

    nq: int
    nu: int
    nc: int
    mass_matrix: ca.Function
    """(q, v) -> M."""
    bias: ca.Function
    """(q, v) -> h."""
    input_matrix: ca.Function
    """q -> B, the generalised force of a unit thrust wrench component."""
    contact_jacobian: ca.Function
    """(q, c) -> J of a body-fixed point currently at world point c."""
    accelerations: ca.Function
    """(q, v, u_e, contacts (nc x 4), grfs (nc x 4)) -> dv/dt."""
    ode: ca.Function
    """(x = [q; v], u_e, contacts, grfs) -> dx/dt."""
    energy: ca.Function
    """(q, v) -> kinetic + potential energy, J."""


def _build(
    q: ca.SX,
    v: ca.SX,
    lagrangian: ca.SX,
    energy: ca.SX,
    twist: ca.SX,
    point_world: ca.SX,
    r_body: ca.SX,
    r_of_c: ca.SX,
    c: ca.SX,
    nu: int,
    explicit_accelerations: Callable[[ca.SX, ca.SX, ca.SX, ca.SX], ca.SX] | None = None,
) -> HromFunctions:
    """Assemble the functions from the Lagrangian and the body-fixed point map.

    ``twist`` is the COM velocity and world angular velocity in the wrench's components, so
    B = (d twist / d v)^T by virtual power. ``point_world(q, r_body)`` is the world position of the
    body-fixed point ``r_body`` (body axes, from the COM); ``r_of_c`` is r_body in terms of the
    world point ``c`` it occupies now. ``explicit_accelerations(q, v, u_e, contacts, grfs)``, if
    given, is dv/dt of the same equations in a closed form for ``accelerations`` and ``ode``
    (``mass_matrix``, ``bias`` and the Jacobians stay those of the Lagrangian, and a test holds
    the two equal).
    """
    nq = q.numel()
    nc = c.numel()
    mass, bias = euler_lagrange(lagrangian, q, v)
    b_mat = ca.jacobian(twist, v).T
    jac = ca.substitute(ca.jacobian(point_world, q), r_body, r_of_c)
    jac_f = ca.Function("contact_jacobian", [q, c], [jac], ["q", "c"], ["J"])

    u = ca.SX.sym("u_e", nu)
    contacts = ca.SX.sym("contacts", nc, N_LEGS)
    grfs = ca.SX.sym("grfs", nc, N_LEGS)
    force = b_mat @ u
    for i in range(N_LEGS):
        force += jac_f(q, contacts[:, i]).T @ grfs[:, i]
    if explicit_accelerations is None:
        # M is constant or block-diagonal-ish and tiny: solve() keeps the expression exact.
        vdot = ca.solve(mass, force - bias)
    else:
        vdot = explicit_accelerations(q, v, u, contacts, grfs)
    x = ca.vertcat(q, v)
    return HromFunctions(
        nq=nq,
        nu=nu,
        nc=nc,
        mass_matrix=ca.Function("mass_matrix", [q, v], [mass], ["q", "v"], ["M"]),
        bias=ca.Function("bias", [q, v], [bias], ["q", "v"], ["h"]),
        input_matrix=ca.Function("input_matrix", [q], [b_mat], ["q"], ["B"]),
        contact_jacobian=jac_f,
        accelerations=ca.Function(
            "accelerations",
            [q, v, u, contacts, grfs],
            [vdot],
            ["q", "v", "u_e", "contacts", "grfs"],
            ["vdot"],
        ),
        ode=ca.Function(
            "ode",
            [x, u, contacts, grfs],
            [ca.vertcat(v, vdot)],
            ["x", "u_e", "contacts", "grfs"],
            ["xdot"],
        ),
        energy=ca.Function("energy", [q, v], [energy], ["q", "v"], ["E"]),
    )


class _HromNumeric:
    """NumPy evaluation shared by the 3-D and sagittal models (``_dim`` is the size of a contact
    point and of a GRF: 3, or 2 for [x, z])."""

    functions: HromFunctions
    _dim: int

    def accelerations(
        self,
        q: np.ndarray,
        v: np.ndarray,
        u_e: np.ndarray,
        contacts_m: np.ndarray | None = None,
        grfs_N: np.ndarray | None = None,
    ) -> np.ndarray:
        """dv/dt for NumPy inputs; ``contacts_m``/``grfs_N`` are (4, dim), rows in LEG_NAMES
        order (dim 3 in 3-D, 2 [x, z] in the sagittal plane)."""
        shape = (self._dim, N_LEGS)
        c = np.zeros(shape) if contacts_m is None else np.asarray(contacts_m, float).T
        g = np.zeros(shape) if grfs_N is None else np.asarray(grfs_N, float).T
        return np.asarray(self.functions.accelerations(q, v, u_e, c, g)).ravel()

    def energy_J(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic plus potential energy, J."""
        return float(self.functions.energy(q, v))


class Hrom3D(_HromNumeric):
    """The full 6-DOF HROM: q = [x, y, z, roll, pitch, yaw] (COM position in metres, Z-Y-X Euler
    angles in radians), u_e = [f_x, f_y, f_z, m_x, m_y, m_z] in world axes (N, N m), GRFs in R^3."""

    _dim = 3

    def __init__(self, params: HuskyParams | None = None, gravity_mps2: float = GRAVITY_MPS2):
        self.params = params if params is not None else HuskyParams()
        self.mass_kg = self.params.hrom_mass_kg
        self.inertia_kgm2 = np.diag(self.params.body_inertia_kgm2)
        self.gravity_mps2 = float(gravity_mps2)

        q = ca.SX.sym("q", 6)
        v = ca.SX.sym("v", 6)
        pos, euler = q[0:3], q[3:6]
        rot = rotation_matrix_sx(euler)
        omega_b = euler_rate_matrix_sx(euler) @ v[3:6]
        inertia = ca.SX(self.inertia_kgm2)
        kinetic = 0.5 * self.mass_kg * ca.dot(v[0:3], v[0:3]) + 0.5 * ca.dot(
            omega_b, inertia @ omega_b
        )
        potential = self.mass_kg * self.gravity_mps2 * pos[2]
        twist = ca.vertcat(v[0:3], rot @ omega_b)
        r_body = ca.SX.sym("r_body", 3)
        c = ca.SX.sym("c", 3)
        self.functions = _build(
            q,
            v,
            kinetic - potential,
            kinetic + potential,
            twist,
            pos + rot @ r_body,
            r_body,
            rot.T @ (c - pos),
            c,
            nu=6,
            explicit_accelerations=self._newton_euler,
        )

    def _newton_euler(
        self, q: ca.SX, v: ca.SX, u: ca.SX, contacts: ca.SX, grfs: ca.SX
    ) -> ca.SX:
        """dv/dt in closed form: Newton for the COM, Euler's equations I dw/dt + w x I w = tau in
        body axes with w = E(Phi) dPhi/dt, so d^2Phi/dt^2 = E^-1 (dw/dt - dE/dt dPhi/dt).

        The same equations as M dv/dt + h = B u_e + sum J^T lambda of the Lagrangian, but a few
        hundred operations instead of a symbolic factorisation of M: the collocation problem
        differentiates this twice per interval."""
        pos, euler, rates = q[0:3], q[3:6], v[3:6]
        force = u[0:3] + ca.sum2(grfs) - ca.vertcat(0, 0, self.mass_kg * self.gravity_mps2)
        moment = u[3:6]
        for i in range(N_LEGS):
            moment += ca.cross(contacts[:, i] - pos, grfs[:, i])
        e_mat = euler_rate_matrix_sx(euler)
        omega = e_mat @ rates
        inertia = ca.SX(self.inertia_kgm2)
        inv_inertia = ca.SX(np.diag(1.0 / np.diag(self.inertia_kgm2)))
        omega_dot = inv_inertia @ (
            rotation_matrix_sx(euler).T @ moment - ca.cross(omega, inertia @ omega)
        )
        e_dot = ca.jtimes(e_mat, euler, rates)
        e_inv = euler_rate_matrix_inverse_sx(euler)
        return ca.vertcat(force / self.mass_kg, e_inv @ (omega_dot - e_dot @ rates))



class HromSagittal(_HromNumeric):
    """The sagittal-plane HROM: q = [x, z, pitch] (COM in metres, pitch about +y in radians),
    u_e = [f_x, f_z, m_y] (N, N, N m, world axes; m_y is the same in body axes), GRFs [f_x, f_z].

    Frontal-plane motion (y, roll, yaw) is constrained, as in the paper's results: the lateral
    GRF components and roll/yaw moments that constraint needs are not modelled.
    """

    _dim = 2

    def __init__(self, params: HuskyParams | None = None, gravity_mps2: float = GRAVITY_MPS2):
        self.params = params if params is not None else HuskyParams()
        self.mass_kg = self.params.hrom_mass_kg
        self.inertia_yy_kgm2 = float(self.params.body_inertia_kgm2[1])
        self.gravity_mps2 = float(gravity_mps2)

        q = ca.SX.sym("q", 3)
        v = ca.SX.sym("v", 3)
        pitch = q[2]
        cp, sp = ca.cos(pitch), ca.sin(pitch)
        # The x-z block of R_y(pitch).
        rot = ca.vertcat(ca.horzcat(cp, sp), ca.horzcat(-sp, cp))
        kinetic = 0.5 * self.mass_kg * (v[0] ** 2 + v[1] ** 2) + 0.5 * self.inertia_yy_kgm2 * v[
            2
        ] ** 2
        potential = self.mass_kg * self.gravity_mps2 * q[1]
        r_body = ca.SX.sym("r_body", 2)
        c = ca.SX.sym("c", 2)
        self.functions = _build(
            q,
            v,
            kinetic - potential,
            kinetic + potential,
            v,
            q[0:2] + rot @ r_body,
            r_body,
            rot.T @ (c - q[0:2]),
            c,
            nu=3,
        )



def wrench_world_to_body(wrench_world: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
    """Sagittal wrenches [f_x, f_z, m_y] (shape (..., 3)) from world into body axes.

    Body axes are the world axes turned by R_y(pitch), so body components are R_y(pitch)^T f.
    """
    w = np.asarray(wrench_world, float)
    p = np.asarray(pitch_rad, float)
    c, s = np.cos(p), np.sin(p)
    fx, fz = w[..., 0], w[..., 1]
    return np.stack([c * fx - s * fz, s * fx + c * fz, w[..., 2]], axis=-1)
