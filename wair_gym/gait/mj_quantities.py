"""MuJoCo quantities of the trot step, recomputed from MjData's arrays rather than by calls into
MuJoCo:

* velocity of a point p fixed to body b: ``cvel[b]`` (angular; linear at the subtree COM of b's
  root) moved to p, v = v_c + omega x (p - subtree_com[root]) (what ``mj_objectVelocity``
  does);
* every body's ``cvel`` for the current ``qvel``, from the dof axes ``cdof`` (what MuJoCo's
  Jacobians times ``qvel`` give, where ``data.cvel`` is one integration step older);
* the 3 x 3 block of a point Jacobian for a leg's hinges: column j is axis_j x (p - anchor_j)
  (what ``mj_jac`` gives for those dofs).

``tests/test_trot_kernel.py`` checks each against MuJoCo's function.
"""

from __future__ import annotations

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.gait.vec3 import cross


@kernel
def point_linear_velocity(
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    rootid: np.ndarray,
    body: int,
    px: float,
    py: float,
    pz: float,
) -> tuple[float, float, float]:
    """Linear part of :func:`point_velocity`, on scalars."""
    c = subtree_com[rootid[body]]
    dx, dy, dz = px - c[0], py - c[1], pz - c[2]
    wx, wy, wz = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    return (
        cvel[body, 3] + (wy * dz - wz * dy),
        cvel[body, 4] + (wz * dx - wx * dz),
        cvel[body, 5] + (wx * dy - wy * dx),
    )


@kernel
def point_velocity(
    cvel: np.ndarray, subtree_com: np.ndarray, rootid: np.ndarray, body: int, p: np.ndarray
) -> np.ndarray:
    """(6,) [angular; linear] velocity of the point p fixed to ``body`` (world axes)."""
    out = np.empty(6)
    out[0], out[1], out[2] = cvel[body, 0], cvel[body, 1], cvel[body, 2]
    out[3], out[4], out[5] = point_linear_velocity(cvel, subtree_com, rootid, body, p[0], p[1], p[2])
    return out


@kernel
def body_velocities(
    cdof: np.ndarray,
    qvel: np.ndarray,
    parent: np.ndarray,
    dofadr: np.ndarray,
    dofnum: np.ndarray,
) -> np.ndarray:
    """(nbody, 6) ``cvel`` for the current ``qvel``: the dof axes ``cdof`` of the last
    position update times the velocities now, summed down the tree. ``data.cvel`` holds the
    velocities of the last ``mj_forward`` stage, one integration step older; this is what
    MuJoCo's Jacobians times ``data.qvel`` give."""
    nbody = parent.size
    out = np.zeros((nbody, 6))
    for b in range(1, nbody):
        for i in range(6):
            out[b, i] = out[parent[b], i]
        for j in range(dofadr[b], dofadr[b] + dofnum[b]):
            for i in range(6):
                out[b, i] += cdof[j, i] * qvel[j]
    return out


@kernel
def leg_jacobian(
    xaxis: np.ndarray, xanchor: np.ndarray, joints: np.ndarray, p: np.ndarray
) -> np.ndarray:
    """(3, 3) d(point)/d(leg joint angles) of a point moving with the shank."""
    jac = np.empty((3, 3))
    d = np.empty(3)
    for j in range(3):
        jid = joints[j]
        for i in range(3):
            d[i] = p[i] - xanchor[jid, i]
        col = cross(xaxis[jid], d)
        for i in range(3):
            jac[i, j] = col[i]
    return jac
