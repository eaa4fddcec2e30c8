"""The two body forms the collocation problem is transcribed on: the paper's sagittal HROM and the
full 3-D HROM.

One :class:`BodyForm` says everything the problem builder needs to know about a form: the sizes of
state, thrust wrench and ground force, which world axes a contact point and a GRF keep, the body
reference as a state, the leg-reach distances, the friction-cone rows and the thrust components.
The builder in :mod:`wair_gym.collocation.transcription` (with its blocks,
:mod:`wair_gym.collocation.blocks`) is written once against this interface, so the time grid, gait,
cost, reach and defect code are shared and the sagittal problem is exactly the 3-D one with y, roll
and yaw and the lateral components left out.

Hip frontal joints. The 3-D form keeps the real legs' hip frontal joint angles
(:meth:`BodyForm.hip_frontal_angles`) within ``HuskyParams.hip_frontal_range_deg`` at the knots;
the sagittal form has no frontal plane to check.

Friction cones. Sagittal: the 2-D cone |t . f| <= mu n . f as two linear rows. 3-D: the exact
(second-order) cone |f - (n . f) n| <= mu n . f, written as the smooth quadratic row
mu^2 (n . f)^2 - |f - (n . f) n|^2 >= 0 beside the row n . f >= f_min. With n . f > 0 the quadratic
row is the cone itself (no pyramid, no approximation error); its gradient vanishes only at f = 0,
which f_min > 0 excludes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wair_gym.core.params import GRAVITY_MPS2, LEG_SIGN_Y, HuskyParams
from wair_gym.gait.schedule import GaitPlan
from wair_gym.hrom.dynamics import N_LEGS, Hrom3D, HromSagittal
from wair_gym.hrom.kinematics import hip_frontal_angle_sx, rotation_matrix, rotation_matrix_sx

BODIES = ("sagittal", "3d")
"""Names of the body forms, as ``CollocationConfig.body`` takes them."""

Hrom = HromSagittal | Hrom3D


@dataclass(frozen=True)
class BodyForm:
    """Sizes, axes and the small symbolic pieces of one HROM form."""

    name: str
    nq: int
    """Generalised coordinates; the state is [q; dq/dt]."""
    nu: int
    """Thrust wrench components (world axes)."""
    ng: int
    """Components of a GRF and of a contact point."""
    axes: tuple[int, ...]
    """World axes (0 x, 1 y, 2 z) kept in contact points, normals and GRFs."""
    force_idx: tuple[int, ...]
    """Thrust force components in the wrench."""
    moment_idx: tuple[int, ...]
    """Thrust moment components in the wrench."""
    position_idx: tuple[int, ...]
    """COM position entries of q."""
    angle_idx: tuple[int, ...]
    """Orientation entries of q (pitch; or roll, pitch, yaw)."""
    state_names: tuple[str, ...]
    wrench_names: tuple[str, ...]
    cone_rows: tuple[str, ...]
    """Kinds of the rows of one GRF's cone block."""

    @property
    def nx(self) -> int:
        return 2 * self.nq

    @property
    def pitch_idx(self) -> int:
        """Index of pitch in q."""
        return self.angle_idx[0] if len(self.angle_idx) == 1 else self.angle_idx[1]

    def model(self, params: HuskyParams) -> Hrom:
        """The HROM of this form (built once per parameter set)."""
        return _model(self.name, params)

    # --- numbers ---
    def ref_state(self, plan: GaitPlan, roll_rad: np.ndarray, roll_rate_radps: np.ndarray
                  ) -> np.ndarray:
        """(N, nx) body reference as a state (yaw 0: the body heads along the walk, +x)."""
        if self.name == "sagittal":
            return np.column_stack(
                [
                    plan.com_m[:, 0], plan.com_m[:, 2], plan.pitch_rad,
                    plan.com_vel_mps[:, 0], plan.com_vel_mps[:, 2], plan.pitch_rate_radps,
                ]
            )
        zero = np.zeros(plan.times_s.size)
        return np.column_stack(
            [plan.com_m, roll_rad, plan.pitch_rad, zero,
             plan.com_vel_mps, roll_rate_radps, plan.pitch_rate_radps, zero]
        )

    def wrench_from_world(self, force_world_N: np.ndarray) -> np.ndarray:
        """A pure thrust force (3,) in world axes as this form's wrench (no moment)."""
        f = np.asarray(force_world_N, float)
        if self.name == "sagittal":
            return np.array([f[0], f[2], 0.0])
        return np.concatenate([f, np.zeros(3)])

    def gravity_world(self, mass_kg: float) -> np.ndarray:
        """Weight of the body in this form's GRF components (the force the ground must carry)."""
        return np.array([0.0, mass_kg * GRAVITY_MPS2]) if self.name == "sagittal" else np.array(
            [0.0, 0.0, mass_kg * GRAVITY_MPS2]
        )

    def euler(self, x: np.ndarray) -> np.ndarray:
        """(roll, pitch, yaw) of a state."""
        if self.name == "sagittal":
            return np.array([0.0, x[2], 0.0])
        return np.asarray(x[3:6], float)

    def com(self, x: np.ndarray) -> np.ndarray:
        """World COM position (3,) of a state."""
        if self.name == "sagittal":
            return np.array([x[0], 0.0, x[1]])
        return np.asarray(x[0:3], float)

    def rotation(self, x: np.ndarray) -> np.ndarray:
        """Body-to-world rotation of a state."""
        return rotation_matrix(self.euler(x))

    def wrench_world_3d(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(force (3,), moment (3,)) of a wrench in world axes."""
        u = np.asarray(u, float)
        if self.name == "sagittal":
            return np.array([u[0], 0.0, u[1]]), np.array([0.0, u[2], 0.0])
        return u[0:3].copy(), u[3:6].copy()

    def wrench_body(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """A world wrench ``u`` as [force (3,), moment (3,)] in the body axes of state ``x``,
        (6,): the EDFs are fixed to the torso, so this is what they must make."""
        rot = self.rotation(x)
        f, m = self.wrench_world_3d(u)
        return np.concatenate([rot.T @ f, rot.T @ m])

    def vector_3d(self, v: np.ndarray) -> np.ndarray:
        """A contact point, normal or GRF (..., ng) as world 3-vectors (..., 3)."""
        a = np.asarray(v, float)
        out = np.zeros((*a.shape[:-1], 3))
        out[..., list(self.axes)] = a
        return out

    # --- symbolic pieces ---
    def reach_sq(self, x: ca.SX, hips: np.ndarray, feet: ca.SX) -> ca.SX:
        """Squared distances from the four hip sagittal joints (``hips`` (4, 3), body axes from
        the COM) to the foot centres ``feet`` (12,)."""
        out = []
        if self.name == "sagittal":
            c, s = ca.cos(x[2]), ca.sin(x[2])
            for leg in range(N_LEGS):
                hx = x[0] + c * hips[leg, 0] + s * hips[leg, 2]
                hz = x[1] - s * hips[leg, 0] + c * hips[leg, 2]
                f = feet[3 * leg : 3 * leg + 3]
                out.append((hx - f[0]) ** 2 + (float(hips[leg, 1]) - f[1]) ** 2 + (hz - f[2]) ** 2)
            return ca.vertcat(*out)
        rot = rotation_matrix_sx(x[3:6])
        for leg in range(N_LEGS):
            d = x[0:3] + rot @ ca.DM(hips[leg]) - feet[3 * leg : 3 * leg + 3]
            out.append(ca.dot(d, d))
        return ca.vertcat(*out)

    def hip_frontal_angles(self, x: ca.SX, params: HuskyParams, feet: ca.SX) -> ca.SX:
        """(4,) hip frontal joint angles (rad, abduction positive) that put the foot centres
        ``feet`` (12,) under the body of state ``x`` (3-D form)."""
        rot = rotation_matrix_sx(x[3:6])
        hf = params.hip_positions_from_com_m()
        offset = abs(float(params.sagittal_hip_offset_m[1]))
        out = []
        for leg in range(N_LEGS):
            d = rot.T @ (feet[3 * leg : 3 * leg + 3] - x[0:3]) - ca.DM(hf[leg])
            out.append(hip_frontal_angle_sx(d, float(LEG_SIGN_Y[leg]), offset))
        return ca.vertcat(*out)

    def cone(self, f: ca.SX, n: ca.SX, mu: ca.SX) -> ca.SX:
        """Rows of one GRF's cone block (kinds :attr:`cone_rows`); ``n`` the unit ground normal."""
        if self.name == "sagittal":
            # Tangent (n_z, -n_x): forward on the flat, up the incline.
            f_n = n[0] * f[0] + n[1] * f[1]
            f_t = n[1] * f[0] - n[0] * f[1]
            return ca.vertcat(mu * f_n - f_t, mu * f_n + f_t, f_n)
        f_n = ca.dot(n, f)
        f_tan = f - f_n * n
        return ca.vertcat(mu**2 * f_n**2 - ca.dot(f_tan, f_tan), f_n)

    def wrench_body_sx(self, angles: ca.SX, u: ca.SX) -> ca.SX:
        """Symbolic :meth:`wrench_body` (6,) from the state's orientation entries ``angles``
        (:attr:`angle_idx`) and the world wrench ``u``."""
        if self.name == "sagittal":
            # R_y(pitch)^T, as hrom.dynamics.wrench_world_to_body; no out-of-plane components.
            c, s = ca.cos(angles[0]), ca.sin(angles[0])
            return ca.vertcat(c * u[0] - s * u[1], 0.0, s * u[0] + c * u[1], 0.0, u[2], 0.0)
        rot_t = rotation_matrix_sx(angles[0:3]).T
        return ca.vertcat(rot_t @ u[0:3], rot_t @ u[3:6])

    def thrust_force_sq(self, u: ca.SX) -> ca.SX:
        """|f_t|^2 of a wrench."""
        return ca.sumsqr(ca.vertcat(*(u[i] for i in self.force_idx)))

    def thrust_moment_sq(self, u: ca.SX) -> ca.SX:
        """|m_t|^2 of a wrench."""
        return ca.sumsqr(ca.vertcat(*(u[i] for i in self.moment_idx)))


SAGITTAL = BodyForm(
    name="sagittal",
    nq=3,
    nu=3,
    ng=2,
    axes=(0, 2),
    force_idx=(0, 1),
    moment_idx=(2,),
    position_idx=(0, 1),
    angle_idx=(2,),
    state_names=("x_m", "z_m", "pitch_rad", "vx_mps", "vz_mps", "pitch_rate_radps"),
    wrench_names=("f_x_N", "f_z_N", "m_y_Nm"),
    cone_rows=("cone", "cone", "normal"),
)

BODY_3D = BodyForm(
    name="3d",
    nq=6,
    nu=6,
    ng=3,
    axes=(0, 1, 2),
    force_idx=(0, 1, 2),
    moment_idx=(3, 4, 5),
    position_idx=(0, 1, 2),
    angle_idx=(3, 4, 5),
    state_names=(
        "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad",
        "vx_mps", "vy_mps", "vz_mps", "roll_rate_radps", "pitch_rate_radps", "yaw_rate_radps",
    ),
    wrench_names=("f_x_N", "f_y_N", "f_z_N", "m_x_Nm", "m_y_Nm", "m_z_Nm"),
    cone_rows=("cone", "normal"),
)


def body_form(name: str) -> BodyForm:
    """The form called ``name`` (one of :data:`BODIES`)."""
    if name == "sagittal":
        return SAGITTAL
    if name == "3d":
        return BODY_3D
    raise ValueError(f"body must be one of {', '.join(BODIES)}, got {name!r}")


@functools.lru_cache(maxsize=8)
def _model(name: str, params: HuskyParams) -> Hrom:
    """One compiled HROM per form and parameter set: a receding-horizon controller solves many
    times."""
    return HromSagittal(params) if name == "sagittal" else Hrom3D(params)
