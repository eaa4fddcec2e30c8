"""Ground reaction forces of the feet, read from MuJoCo's contacts in their contact frames.

MuJoCo's soft contacts clamp the friction force to the cone and let the foot slip instead of
violating it, so a foot at the cone's edge shows up as utilisation |f_t| / (mu f_n) near 1 and as
slip speed, never as utilisation above 1. Both are measured here, per foot.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import mujoco
import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.model.contact_pairs import foot_ground_pair

_EPS_N = 1e-9


class FootContacts(NamedTuple):
    """Per-foot contact state at one instant, LEG_NAMES order (a named tuple: the environment
    makes one per step)."""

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


CONTACTS_OK = 0
CONTACTS_BAD_CONDIM = 1
"""Status of :func:`foot_contacts_kernel`: a foot-ground contact without condim 3."""


@kernel
def _cross(
    a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@kernel
def foot_contacts_kernel(
    geom1: np.ndarray,
    geom2: np.ndarray,
    efc_address: np.ndarray,
    dim: np.ndarray,
    frame: np.ndarray,
    pos: np.ndarray,
    efc_force: np.ndarray,
    leg_of_geom: np.ndarray,
    is_ground: np.ndarray,
    foot_geoms: np.ndarray,
    geom_bodyid: np.ndarray,
    body_rootid: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    geom_xpos: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every foot's ground contacts: (status, in_contact, normal_force_N, tangential_force_N,
    mu_eff, slip_speed_mps, grf_world_N), the fields of :class:`FootContacts`.

    The contact arrays are MjData's ``contact`` fields (length ``ncon``) and ``efc_force``;
    ``leg_of_geom`` (ngeom,) is each geom's leg or -1, ``is_ground`` (ngeom,) marks the ground.
    The contact-point velocity is ``mj_objectVelocity`` of the foot geom (world axes: the body's
    ``cvel`` moved from its tree's ``subtree_com`` to the geom centre) moved on to the contact.
    """
    n_legs = foot_geoms.shape[0]
    in_contact = np.zeros(n_legs, dtype=np.bool_)
    normal = np.zeros(n_legs)
    tangential = np.zeros((n_legs, 3))
    mu_eff = np.zeros(n_legs)
    slip = np.zeros(n_legs)
    grf = np.zeros((n_legs, 3))
    f_world = np.empty(3)
    n_hat = np.empty(3)
    for i in range(geom1.shape[0]):
        leg, foot_first = foot_ground_pair(leg_of_geom, is_ground, geom1[i], geom2[i])
        adr = efc_address[i]
        if leg < 0 or adr < 0:
            continue
        if dim[i] != 3:
            return CONTACTS_BAD_CONDIM, in_contact, normal, tangential, mu_eff, slip, grf
        # A positive normal force pushes geom2 along the frame normal, so frame.T @ f is the
        # force on geom2; flip it when the foot is geom1.
        sign = -1.0 if foot_first else 1.0
        f0, f1, f2 = efc_force[adr], efc_force[adr + 1], efc_force[adr + 2]
        for c in range(3):
            f_world[c] = sign * (frame[i, c] * f0 + frame[i, 3 + c] * f1 + frame[i, 6 + c] * f2)
            n_hat[c] = sign * frame[i, c]
        fn = f_world[0] * n_hat[0] + f_world[1] * n_hat[1] + f_world[2] * n_hat[2]
        normal[leg] += fn
        for c in range(3):
            tangential[leg, c] += f_world[c] - fn * n_hat[c]
            grf[leg, c] += f_world[c]
        geom = foot_geoms[leg]
        body = geom_bodyid[geom]
        root = body_rootid[body]
        w0, w1, w2 = cvel[body, 0], cvel[body, 1], cvel[body, 2]
        # [angular; linear] at the tree's COM, world axes: first to the geom centre ...
        x0, x1, x2 = _cross(
            geom_xpos[geom, 0] - subtree_com[root, 0],
            geom_xpos[geom, 1] - subtree_com[root, 1],
            geom_xpos[geom, 2] - subtree_com[root, 2],
            w0, w1, w2,
        )
        lin0, lin1, lin2 = cvel[body, 3] - x0, cvel[body, 4] - x1, cvel[body, 5] - x2
        # ... then to the contact point.
        y0, y1, y2 = _cross(
            w0, w1, w2,
            pos[i, 0] - geom_xpos[geom, 0],
            pos[i, 1] - geom_xpos[geom, 1],
            pos[i, 2] - geom_xpos[geom, 2],
        )
        v0, v1, v2 = lin0 + y0, lin1 + y1, lin2 + y2
        vn = v0 * n_hat[0] + v1 * n_hat[1] + v2 * n_hat[2]
        t0, t1, t2 = v0 - vn * n_hat[0], v1 - vn * n_hat[1], v2 - vn * n_hat[2]
        slip[leg] = max(slip[leg], math.sqrt(t0 * t0 + t1 * t1 + t2 * t2))
    for leg in range(n_legs):
        in_contact[leg] = normal[leg] > _EPS_N
        if in_contact[leg]:
            tx, ty, tz = tangential[leg, 0], tangential[leg, 1], tangential[leg, 2]
            mu_eff[leg] = math.sqrt(tx * tx + ty * ty + tz * tz) / normal[leg]
        else:
            slip[leg] = 0.0
    return CONTACTS_OK, in_contact, normal, tangential, mu_eff, slip, grf


@kernel
def touching_kernel(
    geom1: np.ndarray, geom2: np.ndarray, is_first: np.ndarray, is_second: np.ndarray
) -> bool:
    """True if any contact pairs a geom marked in ``is_first`` with one marked in ``is_second``
    (either order); the masks are (ngeom,) bool."""
    for i in range(geom1.shape[0]):
        g1, g2 = geom1[i], geom2[i]
        if (is_first[g1] and is_second[g2]) or (is_first[g2] and is_second[g1]):
            return True
    return False


class FootContactSensor:
    """Reads every foot's ground contacts from MuJoCo in one compiled pass.

    Needs elliptic friction cones with ``condim`` 3 on the feet (as the scene has): then the
    contact's force in its own frame is stored directly in ``efc_force`` (normal, tangent 1,
    tangent 2), which is what ``mj_contactForce`` would copy out one contact at a time.
    """

    def __init__(self, model: mujoco.MjModel, foot_geoms: np.ndarray, ground_geoms: np.ndarray):
        if model.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            raise ValueError("FootContactSensor needs cone='elliptic' in the model options")
        self.foot_geoms = np.asarray(foot_geoms, dtype=int)
        self.leg_of_geom = np.full(model.ngeom, -1, dtype=int)
        """(ngeom,) leg of each foot geom, -1 for the others."""
        self.leg_of_geom[self.foot_geoms] = np.arange(len(self.foot_geoms))
        self.is_ground = np.zeros(model.ngeom, dtype=bool)
        """(ngeom,) True for the ground geoms."""
        self.is_ground[np.asarray(ground_geoms, dtype=int)] = True
        # The model's body tree is fixed once compiled.
        self.geom_bodyid = model.geom_bodyid.copy()
        self.body_rootid = model.body_rootid.copy()

    def read(self, data: mujoco.MjData) -> FootContacts:
        con = data.contact
        status, *fields = foot_contacts_kernel(
            con.geom1, con.geom2, con.efc_address, con.dim, con.frame, con.pos, data.efc_force,
            self.leg_of_geom, self.is_ground, self.foot_geoms, self.geom_bodyid,
            self.body_rootid, data.cvel, data.subtree_com, data.geom_xpos,
        )
        if status == CONTACTS_BAD_CONDIM:
            raise ValueError("foot contacts must have condim 3")
        return FootContacts(*fields)


def foot_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    foot_geoms: np.ndarray,
    ground_geoms: np.ndarray,
) -> FootContacts:
    """One-off reading of the feet's contacts (see :class:`FootContactSensor`)."""
    return FootContactSensor(model, foot_geoms, ground_geoms).read(data)
