"""Ground reaction forces of the feet, read from MuJoCo's contacts in their contact frames.

MuJoCo's soft contacts clamp the friction force to the cone and let the foot slip instead of
violating it, so a foot at the cone's edge shows up as utilisation |f_t| / (mu f_n) near 1 and as
slip speed, never as utilisation above 1. Both are measured here, per foot.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

_EPS_N = 1e-9


@dataclass(frozen=True)
class FootContacts:
    """Per-foot contact state at one instant, LEG_NAMES order."""

    in_contact: np.ndarray
    """(4,) bool: the foot touches the ground with a positive normal force."""
    normal_force_N: np.ndarray
    """(4,) normal force, summed over the foot's ground contacts."""
    tangential_force_N: np.ndarray
    """(4, 3) friction force, world frame."""
    mu_eff: np.ndarray
    """(4,) effective friction coefficient |f_t| / f_n (0 when not in contact)."""
    slip_speed_mps: np.ndarray
    """(4,) tangential speed of the contact point (0 when not in contact)."""
    grf_world_N: np.ndarray
    """(4, 3) total ground reaction force on each foot, world frame."""


def foot_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    foot_geoms: np.ndarray,
    ground_geoms: np.ndarray,
) -> FootContacts:
    """Sum each foot's ground contacts (force in the contact frame, rotated to world) and the
    tangential velocity of its contact point."""
    normal = np.zeros(4)
    tangential = np.zeros((4, 3))
    grf = np.zeros((4, 3))
    slip = np.zeros(4)
    foot_of_geom = {int(g): i for i, g in enumerate(foot_geoms)}
    ground = {int(g) for g in ground_geoms}
    f6 = np.zeros(6)
    vel6 = np.zeros(6)
    for c in range(data.ncon):
        con = data.contact[c]
        g1, g2 = int(con.geom1), int(con.geom2)
        if g1 in foot_of_geom and g2 in ground:
            leg, sign = foot_of_geom[g1], -1.0
        elif g2 in foot_of_geom and g1 in ground:
            leg, sign = foot_of_geom[g2], 1.0
        else:
            continue
        mujoco.mj_contactForce(model, data, c, f6)
        frame = con.frame.reshape(3, 3)  # rows: normal (from geom1 to geom2), tangent 1, tangent 2
        # In the contact frame a positive normal force pushes geom2 along the normal (away from
        # geom1), so frame.T @ f is the force on geom2; flip it when the foot is geom1.
        f_world = sign * (frame.T @ f6[:3])
        n_hat = sign * frame[0]
        fn = float(f_world @ n_hat)
        normal[leg] += fn
        ft = f_world - fn * n_hat
        tangential[leg] += ft
        grf[leg] += f_world
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_GEOM, foot_geoms[leg], vel6, 0)
        # vel6 is [angular; linear] at the geom centre in world axes; move it to the contact point.
        v_point = vel6[3:] + np.cross(vel6[:3], con.pos - data.geom_xpos[foot_geoms[leg]])
        v_tan = v_point - (v_point @ n_hat) * n_hat
        slip[leg] = max(slip[leg], float(np.linalg.norm(v_tan)))
    in_contact = normal > _EPS_N
    mu_eff = np.where(in_contact, np.linalg.norm(tangential, axis=1) / np.maximum(normal, _EPS_N), 0.0)
    slip = np.where(in_contact, slip, 0.0)
    return FootContacts(in_contact, normal, tangential, mu_eff, slip, grf)
