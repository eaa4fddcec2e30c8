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


class FootContactSensor:
    """Reads every foot's ground contacts from MuJoCo in one vectorised pass.

    Needs elliptic friction cones with ``condim`` 3 on the feet (as the scene has): then the
    contact's force in its own frame is stored directly in ``efc_force`` (normal, tangent 1,
    tangent 2), which is what ``mj_contactForce`` would copy out one contact at a time.
    """

    def __init__(self, model: mujoco.MjModel, foot_geoms: np.ndarray, ground_geoms: np.ndarray):
        if model.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            raise ValueError("FootContactSensor needs cone='elliptic' in the model options")
        self.foot_geoms = np.asarray(foot_geoms, dtype=int)
        self._leg_of_geom = np.full(model.ngeom, -1, dtype=int)
        self._leg_of_geom[self.foot_geoms] = np.arange(len(self.foot_geoms))
        self._is_ground = np.zeros(model.ngeom, dtype=bool)
        self._is_ground[np.asarray(ground_geoms, dtype=int)] = True
        self._model = model
        self._vel6 = np.zeros(6)

    def read(self, data: mujoco.MjData) -> FootContacts:
        n_legs = len(self.foot_geoms)
        normal = np.zeros(n_legs)
        tangential = np.zeros((n_legs, 3))
        grf = np.zeros((n_legs, 3))
        slip = np.zeros(n_legs)
        n = data.ncon
        if n:
            con = data.contact
            g1, g2 = con.geom1[:n], con.geom2[:n]
            leg1, leg2 = self._leg_of_geom[g1], self._leg_of_geom[g2]
            foot_first = (leg1 >= 0) & self._is_ground[g2]
            foot_second = (leg2 >= 0) & self._is_ground[g1]
            adr = con.efc_address[:n]
            keep = np.flatnonzero((foot_first | foot_second) & (adr >= 0))
            if keep.size:
                if np.any(con.dim[keep] != 3):
                    raise ValueError("foot contacts must have condim 3")
                legs = np.where(foot_first[keep], leg1[keep], leg2[keep])
                # A positive normal force pushes geom2 along the frame normal, so frame.T @ f is
                # the force on geom2; flip it when the foot is geom1.
                sign = np.where(foot_first[keep], -1.0, 1.0)
                f_local = data.efc_force[adr[keep, None] + np.arange(3)]
                frame = con.frame[keep].reshape(-1, 3, 3)
                f_world = sign[:, None] * np.einsum("kji,kj->ki", frame, f_local)
                n_hat = sign[:, None] * frame[:, 0]
                fn = np.einsum("ki,ki->k", f_world, n_hat)
                ft = f_world - fn[:, None] * n_hat
                np.add.at(normal, legs, fn)
                np.add.at(tangential, legs, ft)
                np.add.at(grf, legs, f_world)
                pos = con.pos[keep]
                for k, leg in enumerate(legs):
                    geom = self.foot_geoms[leg]
                    mujoco.mj_objectVelocity(
                        self._model, data, mujoco.mjtObj.mjOBJ_GEOM, geom, self._vel6, 0
                    )
                    # [angular; linear] at the geom centre, world axes: move it to the contact.
                    v = self._vel6[3:] + np.cross(self._vel6[:3], pos[k] - data.geom_xpos[geom])
                    v_tan = v - (v @ n_hat[k]) * n_hat[k]
                    slip[leg] = max(slip[leg], float(np.linalg.norm(v_tan)))
        in_contact = normal > _EPS_N
        mu_eff = np.zeros(n_legs)
        mu_eff[in_contact] = np.linalg.norm(tangential[in_contact], axis=1) / normal[in_contact]
        slip[~in_contact] = 0.0
        return FootContacts(in_contact, normal, tangential, mu_eff, slip, grf)


def foot_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    foot_geoms: np.ndarray,
    ground_geoms: np.ndarray,
) -> FootContacts:
    """One-off reading of the feet's contacts (see :class:`FootContactSensor`)."""
    return FootContactSensor(model, foot_geoms, ground_geoms).read(data)
