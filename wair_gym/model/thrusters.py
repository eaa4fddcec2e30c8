"""From the paper's thrust wrench at the COM to the four EDFs' thrust vectors, and back.

The paper treats the thrusters as one wrench ``u_e = [f_t; m_t]`` acting at the body COM. The
MuJoCo robot has four vectored EDFs (see :mod:`wair_gym.model.builder`; gimballing is an estimate).
:class:`ThrustAllocator` maps a body-frame wrench to per-EDF thrust vectors with the least-norm
allocation, then scales each EDF's vector into its norm limit, reporting whether that happened and
the wrench the limited vectors achieve. :func:`applied_wrench` reads back the wrench MuJoCo
really applies, from ``data.actuator_force`` and the EDF site frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from wair_gym.model.names import ModelIndex
from wair_gym.params import EDF_NAMES, HuskyParams

SAGITTAL_ROWS: tuple[int, int, int] = (0, 2, 4)
"""Rows of the 6-D wrench [fx, fy, fz, mx, my, mz] that form the sagittal wrench [fx, fz, my]."""


def _skew(v: np.ndarray) -> np.ndarray:
    """Matrix of the cross product v x (.)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def sagittal_to_wrench(wrench_sagittal: np.ndarray) -> np.ndarray:
    """The 6-D wrench of a sagittal wrench [fx_N, fz_N, my_Nm] (other components zero)."""
    w = np.asarray(wrench_sagittal, dtype=float)
    if w.shape != (3,):
        raise ValueError(f"wrench_sagittal must have shape (3,) [fx, fz, my], got {w.shape}")
    out = np.zeros(6)
    out[list(SAGITTAL_ROWS)] = w
    return out


@dataclass(frozen=True)
class ThrustAllocation:
    """One allocation of a COM wrench to the EDFs (body frame)."""

    requested_wrench: np.ndarray
    """(6,) the commanded [f_t (N); m_t (N m)] at the COM."""
    edf_thrust_N: np.ndarray
    """(4, 3) per-EDF thrust vectors after the norm limits, EDF_NAMES order."""
    saturated_edfs: np.ndarray
    """(4,) True where an EDF's least-norm vector exceeded its limit and was scaled down."""
    achieved_wrench: np.ndarray
    """(6,) the COM wrench the limited vectors produce."""

    @property
    def saturated(self) -> bool:
        """True if any EDF hit its limit, i.e. ``achieved_wrench`` may differ from the request."""
        return bool(np.any(self.saturated_edfs))

    @property
    def ctrl(self) -> np.ndarray:
        """(4, 3) actuator controls, in the layout of ``ModelIndex.thrust_actuators``."""
        return self.edf_thrust_N


class ThrustAllocator:
    """Least-norm allocation of a body-frame COM wrench to four vectored EDFs.

    :param params: robot parameters (EDF positions, COM offset, per-EDF thrust limit).
    """

    def __init__(self, params: HuskyParams) -> None:
        self.params = params
        self.max_thrust_N = params.max_thrust_per_edf_N
        self.lever_m = params.edf_positions_from_com_m()
        # wrench = A @ stacked thrusts: forces add up, moments are r_i x f_i about the COM.
        self.allocation_matrix = np.hstack(
            [np.vstack([np.eye(3), _skew(r)]) for r in self.lever_m]
        )
        self.pseudo_inverse = np.linalg.pinv(self.allocation_matrix)
        self.max_force_N = self._largest_unsaturated(slice(0, 3))
        """Largest pure force along any body axis that needs no EDF beyond its limit."""
        self.max_moment_Nm = self._largest_unsaturated(slice(3, 6))
        """Largest pure moment about any body axis that needs no EDF beyond its limit."""

    def _largest_unsaturated(self, rows: slice) -> float:
        # Allocations are linear in the wrench: a unit wrench along axis e needs EDF vectors
        # f_i(e), so the largest unsaturated magnitude along e is f_max / max_i |f_i(e)|. The
        # smallest of these over the three axes is available along every axis.
        best = math.inf
        for axis in range(rows.start, rows.stop):
            unit = np.zeros(6)
            unit[axis] = 1.0
            f = (self.pseudo_inverse @ unit).reshape(len(EDF_NAMES), 3)
            best = min(best, self.max_thrust_N / float(np.linalg.norm(f, axis=1).max()))
        return best

    def wrench_of(self, edf_thrust_N: np.ndarray) -> np.ndarray:
        """(6,) COM wrench of per-EDF thrust vectors (4, 3), body frame."""
        f = np.asarray(edf_thrust_N, dtype=float).reshape(len(EDF_NAMES) * 3)
        return self.allocation_matrix @ f

    def allocate(self, wrench: np.ndarray) -> ThrustAllocation:
        """Per-EDF thrust vectors for a 6-D body-frame wrench [fx, fy, fz, mx, my, mz] (N, N m)."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be a finite array of shape (6,), got {wrench!r}")
        f = (self.pseudo_inverse @ w).reshape(len(EDF_NAMES), 3)
        norms = np.linalg.norm(f, axis=1)
        saturated = norms > self.max_thrust_N * (1.0 + 1e-12)
        scale = np.where(saturated, self.max_thrust_N / np.maximum(norms, 1e-300), 1.0)
        f = f * scale[:, None]
        return ThrustAllocation(w.copy(), f, saturated, self.wrench_of(f))

    def allocate_sagittal(self, wrench_sagittal: np.ndarray) -> ThrustAllocation:
        """Allocation of the sagittal wrench [fx_N, fz_N, my_Nm] (the paper's 2-D wrench)."""
        return self.allocate(sagittal_to_wrench(wrench_sagittal))

    def apply(self, data: mujoco.MjData, index: ModelIndex, wrench: np.ndarray) -> ThrustAllocation:
        """Allocate ``wrench`` and write the thrust commands into ``data.ctrl``."""
        alloc = self.allocate(wrench)
        data.ctrl[index.thrust_actuators] = alloc.ctrl
        return alloc


def applied_wrench(
    model: mujoco.MjModel, data: mujoco.MjData, index: ModelIndex
) -> np.ndarray:
    """(6,) thrust wrench [f (N); m (N m)] MuJoCo applies at the torso COM, body frame.

    Sums the thrust actuators' forces (``data.actuator_force``, after spool-up lag and limits)
    along their sites' axes, and their moments about the torso COM. Needs positions and actuator
    forces of the current state (any ``mj_forward`` or ``mj_step`` computes them).
    """
    com = data.xipos[index.torso_body]
    body_rot = data.xmat[index.torso_body].reshape(3, 3)
    acts = index.thrust_actuators  # (4, 3): EDF x thrust axis
    # Per EDF, the thrust in its site frame is the sum over its three actuators of force x gear.
    f_site = np.einsum("ea,eaj->ej", data.actuator_force[acts], model.actuator_gear[acts, :3])
    site_rot = data.site_xmat[index.edf_sites].reshape(-1, 3, 3)
    f_world = np.einsum("eij,ej->ei", site_rot, f_site)
    force = f_world.sum(axis=0)
    moment = np.cross(data.site_xpos[index.edf_sites] - com, f_world).sum(axis=0)
    return np.concatenate([body_rot.T @ force, body_rot.T @ moment])
