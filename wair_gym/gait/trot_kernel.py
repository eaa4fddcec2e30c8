"""The compiled control step of :class:`~wair_gym.gait.trot.TrotController`.

:func:`trot_targets` is the whole of ``TrotController.joint_targets``: the contact schedule, the
footholds picked at liftoff, the swing curves and their inverse kinematics, the body feedback,
the friction-cone force split of the stance feet and the servo targets that realise it. The
controller class builds the arrays (:class:`~wair_gym.gait.trot_tables.TrotArrays`,
:class:`~wair_gym.gait.trot_tables.TrotState`) once and passes MuJoCo's state arrays on each
call; see the class for what each part does and why.

The step itself is here: the schedule per leg, the stance feet held where they touched down,
early touchdowns, the swing curve in the measured body frame, the fallbacks of an unreachable
swing target and the joint-velocity feedforward. Its parts are in modules of their own: the
arrays in :mod:`~wair_gym.gait.trot_tables`, the footholds in
:mod:`~wair_gym.gait.trot_footholds`, the stance forces in :mod:`~wair_gym.gait.trot_stance`,
the inverse kinematics in :mod:`~wair_gym.gait.trot_ik`, MuJoCo's velocities and Jacobians in
:mod:`~wair_gym.gait.mj_quantities` and the vector helpers in :mod:`~wair_gym.gait.vec3`. All of
them are kernels of the step's group (no ``KERNEL_GROUP``), since the step calls into each.
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core import ground as gd
from wair_gym.gait import kernels as gk
from wair_gym.gait.mj_quantities import body_velocities, leg_jacobian, point_velocity
from wair_gym.gait.trot_footholds import lateral_target_m, start_swing
from wair_gym.gait.trot_ik import below_ground, ground_below, ik, lowered_swing, partial_swing
from wair_gym.gait.trot_stance import stance_force_targets
from wair_gym.gait.trot_tables import (
    CI_LAT_UPDATE,
    CI_TORSO_BODY,
    CI_TORSO_SITE,
    CI_VEL_FF,
    CP_EARLY_FRAC,
    CP_FEMUR,
    CP_FOOT_R,
    CP_TIBIA,
    TrotArrays,
    TrotMj,
    TrotState,
)
from wair_gym.gait.vec3 import mat3_mul, mat_t_vec, mat_vec, set_mat_t_vec, solve3
from wair_gym.model.contact_pairs import foot_ground_pair
from wair_gym.model.kinematics import fk_leg

REACH_INTO_GROUND_M = 0.005
"""A stance foot not yet touching aims this far into the ground, so that it does touch."""


@kernel(inline=True)
def trot_targets(
    g: gk.GaitArrays,
    a: TrotArrays,
    s: TrotState,
    t_s: float,
    mj: TrotMj,
    contact_geoms: np.ndarray,
    thrust: np.ndarray,
) -> np.ndarray:
    """Joint position targets (4, 3) for the servos at ``t_s`` (see ``joint_targets``)."""
    xpos, xmat, xipos, cvel, cdof = mj.xpos, mj.xmat, mj.xipos, mj.cvel, mj.cdof
    subtree_com, cinert, body_mass, qpos, qvel = (
        mj.subtree_com, mj.cinert, mj.body_mass, mj.qpos, mj.qvel
    )
    qfrc_bias, site_xpos, xaxis, xanchor = mj.qfrc_bias, mj.site_xpos, mj.xaxis, mj.xanchor
    cp, ci, gp = a.cp, a.ci, g.gp
    foot_r = cp[CP_FOOT_R]
    torso = ci[CI_TORSO_BODY]
    centre = xpos[torso].copy()
    rot = xmat[torso].copy()
    site = ci[CI_TORSO_SITE]
    v6 = point_velocity(cvel, subtree_com, a.body_rootid, torso, site_xpos[site])
    omega = v6[0:3].copy()
    vel = v6[3:6].copy()
    thrust_world = mat_vec(rot, thrust[0:3])
    contact = np.zeros(4, dtype=np.bool_)
    for c in range(contact_geoms.shape[0]):
        leg, _ = foot_ground_pair(a.leg_of_geom, a.is_ground, contact_geoms[c, 0], contact_geoms[c, 1])
        if leg >= 0:
            contact[leg] = True
    since = t_s - s.last_call_s[0]
    hold_s = since if 0.0 < since < 1.0 else 0.0
    s.last_call_s[0] = t_s
    feet_body = np.zeros((4, 3))
    feet_vel_body = np.zeros((4, 3))
    swing_down = np.zeros((4, 3))
    swing_lift = np.zeros(4)
    stance_now = np.zeros(4, dtype=np.bool_)
    early = np.zeros(4, dtype=np.bool_)
    for leg in range(4):
        in_stance, start, end = gk.stance_interval(g, leg, t_s)
        stance_now[leg] = in_stance
        new_interval = start != s.interval_start_s[leg]
        s.interval_start_s[leg] = start
        if in_stance:
            if new_interval and not s.in_stance[leg]:
                # Touchdown: hold the foot where it is (on the ground under it), so the stance
                # leg does not drag the foot to a point it missed.
                s.anchor_m[leg] = ground_below(gp, foot_r, site_xpos[a.foot_sites[leg]])
            s.in_stance[leg] = True
            # Until it touches, reach for the ground a little into it, the foot held still in
            # the world so that it does not land sliding.
            nx, nz = gd.normal_xz(gp, s.anchor_m[leg, 0], s.anchor_m[leg, 1])
            k = foot_r - REACH_INTO_GROUND_M
            rx = s.anchor_m[leg, 0] + k * nx - centre[0]
            ry = s.anchor_m[leg, 1] - centre[1]
            rz = s.anchor_m[leg, 2] + k * nz - centre[2]
            set_mat_t_vec(feet_body, leg, rot, rx, ry, rz)
            set_mat_t_vec(
                feet_vel_body, leg, rot,
                -vel[0] - (omega[1] * rz - omega[2] * ry),
                -vel[1] - (omega[2] * rx - omega[0] * rz),
                -vel[2] - (omega[0] * ry - omega[1] * rx),
            )
            continue
        s.in_stance[leg] = False
        if new_interval:
            start_swing(
                g, a, s, site_xpos, leg, t_s, end, centre, rot, vel, thrust_world[0],
                thrust_world[1], thrust_world[2],
            )
            s.early_touchdown[leg] = False
        u = (t_s - start) / (end - start)
        if contact[leg] and (s.early_touchdown[leg] or u >= cp[CP_EARLY_FRAC]):
            # Landed before the schedule's touchdown: from here on a stance foot, held where it
            # landed, instead of being dragged along the ground to the end of its curve.
            if not s.early_touchdown[leg]:
                s.anchor_m[leg] = ground_below(gp, foot_r, site_xpos[a.foot_sites[leg]])
                s.early_touchdown[leg] = True
            early[leg] = True
            continue
        ty = s.target_m[leg, 1]
        if ci[CI_LAT_UPDATE] != 0:
            ty = lateral_target_m(
                g, a, leg, centre, rot, vel, t_s, end, thrust_world[1], thrust_world[2]
            )
        lo_x, lo_y, lo_z = s.liftoff_m[leg, 0], s.liftoff_m[leg, 1], s.liftoff_m[leg, 2]
        tx = s.target_m[leg, 0]
        # Moved across the path in the swing, the foothold stays on the surface (a turned ramp's
        # rises across it).
        tz = s.target_m[leg, 2] + gd.cross_slope_lift_m(gp, tx, s.target_m[leg, 1], ty)
        px, py, pz = gk.swing_point_xyz(g, lo_x, lo_y, lo_z, tx, ty, tz, u)
        n0x, n0z = gd.normal_xz(gp, lo_x, lo_y)
        n1x, n1z = gd.normal_xz(gp, tx, ty)
        nx, nz = (1.0 - u) * n0x + u * n1x, (1.0 - u) * n0z + u * n1z
        nn = math.sqrt(nx * nx + nz * nz)
        nx, ny, nz = nx / nn, 0.0, nz / nn
        rx = px + foot_r * nx - centre[0]
        ry = py + foot_r * ny - centre[1]
        rz = pz + foot_r * nz - centre[2]
        set_mat_t_vec(feet_body, leg, rot, rx, ry, rz)
        set_mat_t_vec(swing_down, leg, rot, nx, ny, nz)
        swing_lift[leg] = max((pz - gd.height_m(gp, px, py)) * nz, 0.0)
        du = 1e-3
        u_hi, u_lo = min(u + du, 1.0), max(u - du, 0.0)
        hx, hy, hz = gk.swing_point_xyz(g, lo_x, lo_y, lo_z, tx, ty, tz, u_hi)
        lx, ly, lz = gk.swing_point_xyz(g, lo_x, lo_y, lo_z, tx, ty, tz, u_lo)
        # The leg moves the foot relative to the body, which moves too: without the body's
        # velocity here the foot would land moving with the body.
        dt_curve = (u_hi - u_lo) * (end - start)
        fvx, fvy, fvz = (hx - lx) / dt_curve, (hy - ly) / dt_curve, (hz - lz) / dt_curve
        set_mat_t_vec(
            feet_vel_body, leg, rot,
            fvx - vel[0] - (omega[1] * rz - omega[2] * ry),
            fvy - vel[1] - (omega[2] * rx - omega[0] * rz),
            fvz - vel[2] - (omega[0] * ry - omega[1] * rx),
        )
    pushing = np.zeros(4, dtype=np.bool_)
    for leg in range(4):
        pushing[leg] = (stance_now[leg] or early[leg]) and contact[leg]
    targets = np.zeros((4, 3))
    for leg in range(4):
        if pushing[leg]:
            continue
        q, ok = ik(a, leg, feet_body[leg])
        if not ok and not stance_now[leg] and swing_lift[leg] > 0.0:
            q, ok = lowered_swing(a, leg, feet_body[leg], swing_down[leg], swing_lift[leg])
        if not ok and not stance_now[leg]:
            foot = centre + mat_vec(
                rot, fk_leg(a.hip_m[leg], a.hs_offset_m[leg], a.sign_y[leg], cp[CP_FEMUR],
                            cp[CP_TIBIA], q)
            )
            if below_ground(gp, foot_r, foot):
                foot_now = mat_t_vec(rot, site_xpos[a.foot_sites[leg]] - centre)
                q, ok = partial_swing(a, leg, foot_now, feet_body[leg])
        targets[leg] = q
        s.reachable[leg] = ok
    if ci[CI_VEL_FF] != 0:
        # Planned joint velocities of the position-servoed legs: with target
        # q_des + (kd/kp + h/2) qdot_des held for h, the torque is on average
        # kp (q_des(t) - q) + kd (qdot_des - qdot) for the moving q_des(t).
        for leg in range(4):
            if pushing[leg]:
                continue
            jac = leg_jacobian(xaxis, xanchor, a.leg_joints[leg], site_xpos[a.foot_sites[leg]])
            jac_body = mat3_mul(rot.reshape(3, 3).T, jac)
            qdot, ok = solve3(jac_body, feet_vel_body[leg])
            if not ok:
                continue  # singular leg (fully stretched): no feedforward this step
            for j in range(3):
                targets[leg, j] += (a.kd_over_kp[leg, j] + 0.5 * hold_s) * qdot[j]
    s.last_forces_N[:] = 0.0
    any_pushing = False
    for leg in range(4):
        any_pushing = any_pushing or pushing[leg]
    if any_pushing:
        # The stance legs act on the velocities of now (see mj_quantities.body_velocities);
        # the torso velocity above, like the contact list, is that of the last forward stage.
        cvel_now = body_velocities(cdof, qvel, a.body_parentid, a.body_dofadr, a.body_dofnum)
        stance_force_targets(
            g, a, s, t_s, centre, rot, omega, pushing, hold_s, qpos, qvel, qfrc_bias, xipos,
            cvel_now, subtree_com, cinert, body_mass, site_xpos, xaxis, xanchor, thrust, targets,
        )
        for leg in range(4):
            if pushing[leg]:
                s.reachable[leg] = True
    for leg in range(4):
        for j in range(3):
            targets[leg, j] = min(max(targets[leg, j], a.ctrl_lo[leg, j]), a.ctrl_hi[leg, j])
    return targets
