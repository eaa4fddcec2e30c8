"""The trot's footholds, chosen at each liftoff (:func:`start_swing`).

Along the path the foothold is the open-loop plan's for the hip where it will be, or the
velocity heuristic's on the measured hip and speed; with ``centre_footholds_on_com`` (by
default on the free body) it is shifted so that the diagonal support lines cross the line of
action of the ground force through the COM (:func:`_foothold_shift_m`, the force's tilt from
:func:`_ground_force_tilt_rad`). Across the path it is Raibert's placement on the measured
sideways velocity plus the sideways half of the same rule (:func:`lateral_target_m`, which the
step also calls during a swing with ``lateral_update_in_swing``). The swing from the liftoff
point to the foothold follows the gait's curve (:func:`~wair_gym.gait.kernels.swing_point_xyz`)
in :func:`~wair_gym.gait.trot_kernel.trot_targets`.
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core import ground as gd
from wair_gym.gait import kernels as gk
from wair_gym.gait.trot_ik import ground_below
from wair_gym.gait.trot_tables import (
    CI_CENTRE_ON_COM,
    CI_PLAN_SOURCE,
    CI_SAGITTAL,
    CP_COM_LEAD,
    CP_FOOT_R,
    CP_GRAVITY,
    CP_LAT_PGAIN,
    CP_LAT_VGAIN,
    CP_MASS,
    CP_MU,
    TrotArrays,
    TrotState,
)
from wair_gym.gait.vec3 import mat_vec, pitch_of


@kernel
def _foothold_shift_m(
    g: gk.GaitArrays,
    a: TrotArrays,
    leg: int,
    t_touchdown_s: float,
    thrust_x_N: float,
    thrust_z_N: float,
) -> float:
    """Shift of ``leg``'s foothold along the path that puts the crossing of the diagonal support
    lines where the ground force's line of action through the COM meets the ground, at
    mid-stance (see ``TrotControllerConfig.centre_footholds_on_com``); the thrust (world x and
    z, N) is the one applied now."""
    if a.ci[CI_CENTRE_ON_COM] == 0:
        return 0.0
    gp = g.gp
    t_mid_s = t_touchdown_s + 0.5 * gp[gk.GP_HALF]
    cx, cz, pitch = gk.centre_at(g, gk.body_path_length_m(gp, t_mid_s))
    com_x, _, com_z = gk._com_of(g, cx, cz, pitch)
    tilt = _ground_force_tilt_rad(a, gp, com_x, thrust_x_N, thrust_z_N)
    # Unshifted, the hip-symmetric footholds of a pair cross at the footprint (along the body's
    # down axis, as the hips' footprints) of the body point at the mean hip-sagittal x.
    hip_x = g.com_offset[0] - a.cp[CP_COM_LEAD]
    px, pz = cx + math.cos(pitch) * hip_x, cz - math.sin(pitch) * hip_x
    crossing = gd.ground_path_length_below_m(gp, px, pz, pitch)
    support = gd.ground_path_length_below_m(gp, com_x, com_z, tilt) - crossing
    return support - gk.lean_shift_m(g, leg, t_mid_s)


@kernel
def _ground_force_tilt_rad(
    a: TrotArrays, gp: np.ndarray, x: float, thrust_x_N: float, thrust_z_N: float
) -> float:
    """Angle from the vertical (towards +x) of the ground force that holds the robot against
    gravity and the thrust, F = m g e_z - f_thrust, kept inside the friction cone of the ground
    under world x (the ground cannot give more).

    Two diagonal feet make no moment about the line through them, so that line must cross the
    line of action of F through the COM; without thrust F is vertical and the line passes under
    the COM's vertical projection."""
    fx = -thrust_x_N
    fz = a.cp[CP_MASS] * a.cp[CP_GRAVITY] - thrust_z_N
    if fz <= 0.0:
        return 0.0  # the thrust lifts the robot: no support to place, keep the vertical rule
    nx, nz = gd.normal_xz(gp, x, 0.0)
    normal = math.atan2(nx, nz)
    cone = math.atan(a.cp[CP_MU])
    return min(max(math.atan2(fx, fz), normal - cone), normal + cone)


@kernel
def lateral_target_m(
    g: gk.GaitArrays,
    a: TrotArrays,
    leg: int,
    centre: np.ndarray,
    rot: np.ndarray,
    vel: np.ndarray,
    t_s: float,
    t_touchdown_s: float,
    thrust_y_N: float,
    thrust_z_N: float,
) -> float:
    """World y of a foothold across the path: Raibert's placement about the hip,
    y_hip + v_y (t_td - t) + v_y T_stance / 2 + k_v v_y + k_p y, plus the support-line shift
    across the path (:func:`_lateral_support_shift_m`)."""
    half = 0.5 * g.gp[gk.GP_HALF]
    vy = vel[1]
    hip_y = centre[1] + mat_vec(rot, a.sagittal_hips_m[leg])[1]
    return (
        hip_y
        + vy * (t_touchdown_s - t_s)
        + vy * half
        + a.cp[CP_LAT_VGAIN] * vy
        + a.cp[CP_LAT_PGAIN] * centre[1]
        + _lateral_support_shift_m(g, a, t_touchdown_s, thrust_y_N, thrust_z_N)
    )


@kernel
def _lateral_support_shift_m(
    g: gk.GaitArrays, a: TrotArrays, t_touchdown_s: float, thrust_y_N: float, thrust_z_N: float
) -> float:
    """Shift across the path of both feet of a pair that puts their diagonal support line
    under the point where the ground force's line of action through the COM meets the ground,
    at mid-stance: the across-the-path half of the rule of :func:`_foothold_shift_m`. The
    ground force F = m g e_z - f_thrust leans across by F_y / F_z (at most mu, the cone's
    edge), so its line meets the ground the COM's height times -F_y / F_z = f_thrust_y / F_z
    beside the COM; a thrust across the walk (which a ramp turned from it asks for) would
    otherwise tip the body about the support line. The free body always follows it, also with
    the along-the-path half off (``centre_footholds_on_com=False``, ``WairHusky3D-v2``): there the
    open-loop plan climbed 2 of 5 episodes on each of the ramps turned 15 and 20 deg from the
    walk with it, none without."""
    if a.ci[CI_SAGITTAL] != 0:
        return 0.0
    fz = a.cp[CP_MASS] * a.cp[CP_GRAVITY] - thrust_z_N
    if fz <= 0.0:
        return 0.0  # the thrust lifts the robot: no support to place
    gp = g.gp
    cx, cz, pitch = gk.centre_at(g, gk.body_path_length_m(gp, t_touchdown_s + 0.5 * gp[gk.GP_HALF]))
    com_x, com_y, com_z = gk._com_of(g, cx, cz, pitch)
    lean = min(max(thrust_y_N / fz, -a.cp[CP_MU]), a.cp[CP_MU])
    return (com_z - gd.height_m(gp, com_x, com_y)) * lean


@kernel(inline=True)
def start_swing(
    g: gk.GaitArrays,
    a: TrotArrays,
    s: TrotState,
    site_xpos: np.ndarray,
    leg: int,
    t_s: float,
    t_touchdown_s: float,
    centre: np.ndarray,
    rot: np.ndarray,
    vel: np.ndarray,
    thrust_x_N: float,
    thrust_y_N: float,
    thrust_z_N: float,
) -> None:
    """Liftoff: remember where the foot leaves from and pick its foothold (``thrust_*``: the
    applied thrust force, world, N)."""
    gp = g.gp
    s.liftoff_m[leg] = ground_below(gp, a.cp[CP_FOOT_R], site_xpos[a.foot_sites[leg]])
    normal = gd.normal_at(gp, centre[0], centre[1])
    speed = vel[0] * normal[2] - vel[2] * normal[0]  # along the tangent (n_z, 0, -n_x)
    pitch = pitch_of(rot)
    hip = centre + mat_vec(rot, a.sagittal_hips_m[leg])
    hip_s = gd.ground_path_length_below_m(gp, hip[0], hip[2], pitch)
    if a.ci[CI_PLAN_SOURCE] != 0:
        # The plan's foothold for the hip where it will really be: the reference hip at
        # touchdown, moved back by how far the measured hip trails the reference now.
        lag = gk.hip_path_length_m(g, leg, t_s) - hip_s
        hip_s_touchdown = (
            gk.hip_path_length_m(g, leg, t_touchdown_s) - lag
            + _foothold_shift_m(g, a, leg, t_touchdown_s, thrust_x_N, thrust_z_N)
        )
        s.target_m[leg] = gk.select_foothold(g, leg, t_touchdown_s, hip_s_touchdown, gp[gk.GP_SPEED])
    else:
        travel = gk.body_path_length_m(gp, t_touchdown_s) - gk.body_path_length_m(gp, t_s)
        hip_s_touchdown = hip_s + travel + _foothold_shift_m(
            g, a, leg, t_touchdown_s, thrust_x_N, thrust_z_N
        )
        s.target_m[leg] = gk.select_foothold(g, leg, t_touchdown_s, hip_s_touchdown, speed)
    # The predefined footholds have the height of the walking line's profile (y = 0): on a
    # turned ramp the foothold is lifted to the surface where it is (nothing on an unturned one).
    x = s.target_m[leg, 0]
    y = lateral_target_m(g, a, leg, centre, rot, vel, t_s, t_touchdown_s, thrust_y_N, thrust_z_N)
    s.target_m[leg, 1] = y
    s.target_m[leg, 2] += gd.cross_slope_lift_m(gp, x, 0.0, y)
