"""The trot's stance legs as force sources.

:func:`stance_force_targets` asks the ground for the body wrench of :func:`_body_wrench_request`
(the weight less the measured thrust, plus PD feedback of the COM and the attitude towards the
gait's reference; the COM velocity fed back is the whole robot's, the mass-weighted velocities of
its bodies' COMs, what ``mj_jacSubtreeCom`` times ``qvel`` gives), splits it into foot forces
inside the friction cones (:func:`~wair_gym.gait.stance.stance_force_fit`) and turns each leg's
force into the servo target with which the position servo pushes it.
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core import ground as gd
from wair_gym.gait import kernels as gk
from wair_gym.gait.mj_quantities import leg_jacobian, point_linear_velocity, point_velocity
from wair_gym.gait.stance import stance_force_fit
from wair_gym.gait.trot_ik import ground_below
from wair_gym.gait.trot_tables import (
    CI_SAGITTAL,
    CI_TORSO_BODY,
    CP_ATT_KD,
    CP_ATT_KP,
    CP_BODY_KD,
    CP_BODY_KP,
    CP_CONE_MARGIN,
    CP_F_MIN,
    CP_FOOT_R,
    CP_GRAVITY,
    CP_MASS,
    CP_MAX_TRACK,
    CP_MAX_VEL_ERR,
    CP_MOMENT_WEIGHT,
    CP_MU,
    CP_REGULARIZATION,
    TrotArrays,
    TrotState,
)
from wair_gym.gait.vec3 import cross, mat3_mul, mat_vec, norm, rotation_vector, solve3


@kernel
def _body_wrench_request(
    g: gk.GaitArrays,
    a: TrotArrays,
    t_s: float,
    centre: np.ndarray,
    rot: np.ndarray,
    omega: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    cinert: np.ndarray,
    body_mass: np.ndarray,
    thrust: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(wrench (6,) the ground must apply about the COM, the COM (3,)), world frame: weight
    less thrust, plus PD feedback towards the gait's reference."""
    cp = a.cp
    torso = a.ci[CI_TORSO_BODY]
    ref, acc_ref = gk.body_reference_and_acceleration(g, t_s)
    com = subtree_com[torso].copy()
    # The whole robot's COM velocity: the swing legs move the torso to and fro but not the
    # COM, and feeding that back would ask the ground for forces the legs' motion does not need.
    vx = vy = vz = mass = 0.0
    for b in a.subtree_bodies:
        px, py, pz = point_linear_velocity(
            cvel, subtree_com, a.body_rootid, b, xipos[b, 0], xipos[b, 1], xipos[b, 2]
        )
        m = body_mass[b]
        mass += m
        vx += m * px
        vy += m * py
        vz += m * pz
    vel = np.empty(3)
    vel[0], vel[1], vel[2] = vx / mass, vy / mass, vz / mass
    e_p = ref[0:3] - centre
    n_p = norm(e_p)
    if n_p > cp[CP_MAX_TRACK]:
        e_p *= cp[CP_MAX_TRACK] / n_p
    e_v = ref[9:12] - vel
    n_v = norm(e_v)
    if n_v > cp[CP_MAX_VEL_ERR]:
        e_v *= cp[CP_MAX_VEL_ERR] / n_v
    acc = acc_ref[0:3] + cp[CP_BODY_KP] * e_p + cp[CP_BODY_KD] * e_v
    # Attitude error as a rotation vector (world axes) from the measured to the reference
    # orientation R_y(pitch_ref) rot^T; the reference has no roll or yaw.
    c, sn = math.cos(ref[12]), math.sin(ref[12])
    ry = np.zeros((3, 3))
    ry[0, 0], ry[0, 2], ry[1, 1], ry[2, 0], ry[2, 2] = c, sn, 1.0, -sn, c
    e_r = rotation_vector(mat3_mul(ry, rot.reshape(3, 3).T))
    alpha = np.empty(3)
    for i in range(3):
        omega_ref_i = ref[13] if i == 1 else 0.0
        pitch_acc_ref_i = acc_ref[3] if i == 1 else 0.0
        alpha[i] = (
            pitch_acc_ref_i + cp[CP_ATT_KP] * e_r[i] + cp[CP_ATT_KD] * (omega_ref_i - omega[i])
        )
    ci = np.zeros(6)
    for b in a.subtree_bodies:
        for k in range(6):
            ci[k] += cinert[b, k]
    inertia = np.empty((3, 3))
    inertia[0, 0], inertia[1, 1], inertia[2, 2] = ci[0], ci[1], ci[2]
    inertia[0, 1] = inertia[1, 0] = ci[3]
    inertia[0, 2] = inertia[2, 0] = ci[4]
    inertia[1, 2] = inertia[2, 1] = ci[5]
    f_thrust = mat_vec(rot, thrust[0:3])
    m_thrust = mat_vec(rot, thrust[3:6]) + cross(xipos[torso] - com, f_thrust)
    wrench = np.empty(6)
    for i in range(3):
        wrench[i] = cp[CP_MASS] * (acc[i] + (cp[CP_GRAVITY] if i == 2 else 0.0)) - f_thrust[i]
    moment = np.empty(3)
    for i in range(3):
        moment[i] = (
            inertia[i, 0] * alpha[0] + inertia[i, 1] * alpha[1] + inertia[i, 2] * alpha[2]
        ) - m_thrust[i]
    wrench[3:6] = moment
    return wrench, com


@kernel(inline=True)
def stance_force_targets(
    g: gk.GaitArrays,
    a: TrotArrays,
    s: TrotState,
    t_s: float,
    centre: np.ndarray,
    rot: np.ndarray,
    omega: np.ndarray,
    pushing: np.ndarray,
    hold_s: float,
    qpos: np.ndarray,
    qvel: np.ndarray,
    qfrc_bias: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    cinert: np.ndarray,
    body_mass: np.ndarray,
    site_xpos: np.ndarray,
    xaxis: np.ndarray,
    xanchor: np.ndarray,
    thrust: np.ndarray,
    targets: np.ndarray,
) -> None:
    """Servo targets of the ``pushing`` legs (written into ``targets``) that make them push with
    the fitted stance forces: tau = bias - J^T f through target q + qdot h/2 + (tau + kd qdot)/kp,
    with qdot the joint velocity that keeps the contact point still."""
    cp = a.cp
    gp = g.gp
    wrench, com = _body_wrench_request(
        g, a, t_s, centre, rot, omega, xipos, cvel, subtree_com, cinert, body_mass, thrust
    )
    k = 0
    for leg in range(4):
        if pushing[leg]:
            k += 1
    legs = np.empty(k, dtype=np.int64)
    points = np.empty((k, 3))
    normals = np.empty((k, 3))
    k = 0
    for leg in range(4):
        if pushing[leg]:
            legs[k] = leg
            points[k] = ground_below(gp, cp[CP_FOOT_R], site_xpos[a.foot_sites[leg]])
            normals[k] = gd.normal_at(gp, points[k, 0], points[k, 1])
            k += 1
    forces = stance_force_fit(
        points, normals, com, wrench, (1.0 - cp[CP_CONE_MARGIN]) * cp[CP_MU], cp[CP_F_MIN],
        cp[CP_MOMENT_WEIGHT], cp[CP_REGULARIZATION], a.ci[CI_SAGITTAL] != 0,
    )
    for k in range(legs.size):
        leg = legs[k]
        jac = leg_jacobian(xaxis, xanchor, a.leg_joints[leg], points[k])
        v = point_velocity(cvel, subtree_com, a.body_rootid, a.foot_site_body[leg], points[k])
        dofs = a.leg_dof_adr[leg]
        f = forces[k]
        qdot_leg = np.empty(3)
        tau = np.empty(3)
        for j in range(3):
            qdot_leg[j] = qvel[dofs[j]]
            tau[j] = qfrc_bias[dofs[j]] - (jac[0, j] * f[0] + jac[1, j] * f[1] + jac[2, j] * f[2])
        # The joint velocity that keeps the contact point still (J_leg qdot cancels the point's
        # velocity from everything else): the servo's damping then acts on the foot's sliding.
        dq, ok = solve3(jac, v[3:6])
        qdot = qdot_leg - dq if ok else qdot_leg  # singular (stretched) leg: keep its velocity
        for j in range(3):
            kp = a.kp[leg, j]
            kd = a.kd_over_kp[leg, j] * kp
            q = qpos[a.leg_qpos_adr[leg, j]]
            targets[leg, j] = q + 0.5 * hold_s * qdot[j] + (tau[j] + kd * qdot[j]) / kp
        s.last_forces_N[leg] = f
