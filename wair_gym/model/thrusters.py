"""From the paper's thrust wrench at the COM to the four EDFs' thrust vectors, and back.

The paper treats the thrusters as one wrench ``u_e = [f_t; m_t]`` acting at the body COM. The
MuJoCo robot has four vectored EDFs (see :mod:`wair_gym.model.builder`; gimballing is an estimate).
:class:`ThrustAllocator` maps a body-frame wrench to per-EDF thrust vectors by one of two rules:

* :meth:`ThrustAllocator.allocate` (the wrench environments' compiled step): the least-norm
  allocation ``pinv(A) w``, then each EDF's vector scaled into its norm limit. Cheap, but once
  one EDF is scaled the achieved wrench loses its direction even when other EDFs could make up.
* :meth:`ThrustAllocator.allocate_within_limits` (the planners' controllers in the per-EDF action
  mode): the least-norm thrusts among those that produce the wrench *exactly* with every EDF
  inside its limit, a small convex program (second-order cone limits |f_i| <= F_i) solved by
  IPOPT; when no such thrusts exist, the thrusts within the limits whose wrench is closest to the
  request. When the least-norm allocation is already within the limits both rules return it.

Both report which EDFs are at their limit and the wrench the limited vectors achieve.
:func:`applied_wrench` reads back the wrench MuJoCo really applies, from ``data.actuator_force``
and the EDF site frames.

The EDFs' spool-up lag (first order, ``HuskyParams.edf_time_constant_s``) needs no limit of its
own: the thrust a lagging EDF makes is a weighted mean of its past commands, which lies inside
the (convex) norm ball when every command does. What the lag costs is delay, which the
controllers account for by sampling their plans one time constant ahead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import mujoco
import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core.params import EDF_NAMES, HuskyParams
from wair_gym.core.validation import check_positive
from wair_gym.model.names import ModelIndex

SAGITTAL_ROWS: tuple[int, int, int] = (0, 2, 4)
"""Rows of the 6-D wrench [fx, fy, fz, mx, my, mz] that form the sagittal wrench [fx, fz, my]."""

EXACT_WRENCH_TOL = 1e-6
"""Largest component of |achieved - requested wrench| (N, N m) that still counts as exact; the
allocation programs are solved to 1e-10, so a feasible wrench is met well inside it."""

_EXACT_PROBE_TOL = 1e-3
"""Closest-wrench error (N, N m) below which the exact least-norm program is tried."""

_LIMIT_ACTIVE_TOL = 1e-6
"""Relative distance to its limit within which an EDF counts as at its limit."""

MOMENT_ERROR_LEVER_M = 1.0
"""When the EDFs cannot make a wrench, the closest-wrench program counts a moment error of M
(N m) as much as a force error of M / lever (N). With 1 m the net force comes first: the stance
feet's friction cones need it and nothing else can supply it, while a moment error is taken up
by the stance feet's normal forces over their 0.4 m spacing. At the EDFs' own lever (0.17 m
RMS) the program gives up force for moment, and with saturated EDFs the robot then lacks the
force its cones need and slides back."""

_REGULARISATION = 1e-9
"""Weight of 1/2 |f|^2 in the closest-wrench program (N^-2 against the unit-weight wrench
error): it picks the least-norm thrusts among the equally close ones without moving the wrench
measurably."""


@kernel
def allocate_kernel(
    pseudo_inverse: np.ndarray, wrench: np.ndarray, max_thrust_N: float
) -> tuple[np.ndarray, np.ndarray]:
    """Least-norm EDF vectors (n_edf, 3) for a 6-D wrench, each scaled into ``max_thrust_N``,
    and (n_edf,) which were scaled. ``pseudo_inverse`` is (3 n_edf, 6)."""
    n_edf = pseudo_inverse.shape[0] // 3
    f = np.empty((n_edf, 3))
    saturated = np.zeros(n_edf, dtype=np.bool_)
    for e in range(n_edf):
        for j in range(3):
            row = 3 * e + j
            acc = 0.0
            for k in range(6):
                acc += pseudo_inverse[row, k] * wrench[k]
            f[e, j] = acc
        norm = math.sqrt(f[e, 0] * f[e, 0] + f[e, 1] * f[e, 1] + f[e, 2] * f[e, 2])
        # The tolerance keeps a vector that is at its limit by construction unflagged.
        if norm > max_thrust_N * (1.0 + 1e-12):
            saturated[e] = True
            scale = max_thrust_N / norm
            for j in range(3):
                f[e, j] = f[e, j] * scale
    return f, saturated


@kernel
def wrench_of_kernel(allocation_matrix: np.ndarray, edf_thrust_flat: np.ndarray) -> np.ndarray:
    """(6,) COM wrench of the stacked EDF vectors (3 n_edf,): ``allocation_matrix @ f``."""
    out = np.empty(6)
    for r in range(6):
        acc = 0.0
        for k in range(edf_thrust_flat.shape[0]):
            acc += allocation_matrix[r, k] * edf_thrust_flat[k]
        out[r] = acc
    return out


@kernel
def applied_wrench_kernel(
    actuator_force: np.ndarray,
    actuator_gear: np.ndarray,
    thrust_actuators: np.ndarray,
    site_xmat: np.ndarray,
    site_xpos: np.ndarray,
    edf_sites: np.ndarray,
    xipos: np.ndarray,
    xmat: np.ndarray,
    torso_body: int,
) -> np.ndarray:
    """(6,) thrust wrench at the torso COM in body axes (see :func:`applied_wrench`), from
    MjData's ``actuator_force``, ``site_xmat``, ``site_xpos``, ``xipos``, ``xmat`` and the
    model's ``actuator_gear``; ``thrust_actuators`` is (n_edf, 3), ``edf_sites`` (n_edf,)."""
    force = np.zeros(3)
    moment = np.zeros(3)
    f_site = np.empty(3)
    f_world = np.empty(3)
    for e in range(thrust_actuators.shape[0]):
        # In its site frame an EDF pushes with the sum over its actuators of force x gear.
        for j in range(3):
            acc = 0.0
            for a in range(thrust_actuators.shape[1]):
                act = thrust_actuators[e, a]
                acc += actuator_force[act] * actuator_gear[act, j]
            f_site[j] = acc
        site = edf_sites[e]
        for i in range(3):
            f_world[i] = (
                site_xmat[site, 3 * i] * f_site[0]
                + site_xmat[site, 3 * i + 1] * f_site[1]
                + site_xmat[site, 3 * i + 2] * f_site[2]
            )
        r0 = site_xpos[site, 0] - xipos[torso_body, 0]
        r1 = site_xpos[site, 1] - xipos[torso_body, 1]
        r2 = site_xpos[site, 2] - xipos[torso_body, 2]
        force[0] += f_world[0]
        force[1] += f_world[1]
        force[2] += f_world[2]
        moment[0] += r1 * f_world[2] - r2 * f_world[1]
        moment[1] += r2 * f_world[0] - r0 * f_world[2]
        moment[2] += r0 * f_world[1] - r1 * f_world[0]
    out = np.empty(6)
    for i in range(3):
        # Body axes: the transpose of the torso's rotation.
        out[i] = (xmat[torso_body, i] * force[0] + xmat[torso_body, 3 + i] * force[1]
                  + xmat[torso_body, 6 + i] * force[2])
        out[3 + i] = (xmat[torso_body, i] * moment[0] + xmat[torso_body, 3 + i] * moment[1]
                      + xmat[torso_body, 6 + i] * moment[2])
    return out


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
    """(4,) True where an EDF is held at its limit: by :meth:`ThrustAllocator.allocate`, its
    least-norm vector exceeded the limit and was scaled down; by
    :meth:`ThrustAllocator.allocate_within_limits`, its norm limit is active."""
    achieved_wrench: np.ndarray
    """(6,) the COM wrench the limited vectors produce."""

    @property
    def saturated(self) -> bool:
        """True if any EDF is at its limit (with ``allocate``, ``achieved_wrench`` may then
        differ from the request; ``allocate_within_limits`` may still be exact, see ``exact``)."""
        return bool(np.any(self.saturated_edfs))

    @property
    def wrench_error(self) -> np.ndarray:
        """(6,) achieved minus requested wrench (N, N m)."""
        return self.achieved_wrench - self.requested_wrench

    @property
    def exact(self) -> bool:
        """True if the EDFs produce the requested wrench (to :data:`EXACT_WRENCH_TOL`)."""
        return bool(np.max(np.abs(self.wrench_error)) <= EXACT_WRENCH_TOL)

    def command_fraction(self, max_thrust_N: float) -> np.ndarray:
        """(4,) each EDF's thrust norm over its limit ``max_thrust_N``."""
        return np.linalg.norm(self.edf_thrust_N, axis=1) / max_thrust_N

    @property
    def ctrl(self) -> np.ndarray:
        """(4, 3) actuator controls, in the layout of ``ModelIndex.thrust_actuators``."""
        return self.edf_thrust_N


class ThrustAllocator:
    """Allocation of a body-frame COM wrench to four vectored EDFs (see the module for the rules).

    :param params: robot parameters (EDF positions, COM offset, per-EDF thrust limit).
    :param moment_error_lever_m: how :meth:`allocate_within_limits` weighs a moment error against
        a force error when the EDFs cannot make the wrench (:data:`MOMENT_ERROR_LEVER_M`).
    """

    def __init__(
        self, params: HuskyParams, moment_error_lever_m: float = MOMENT_ERROR_LEVER_M
    ) -> None:
        check_positive("moment_error_lever_m", moment_error_lever_m)
        self.params = params
        self.moment_error_lever_m = float(moment_error_lever_m)
        self.max_thrust_N = float(params.max_thrust_per_edf_N)
        self.lever_m = params.edf_positions_from_com_m()
        # wrench = A @ stacked thrusts: forces add up, moments are r_i x f_i about the COM.
        self.allocation_matrix = np.hstack(
            [np.vstack([np.eye(3), _skew(r)]) for r in self.lever_m]
        )
        self.pseudo_inverse = np.ascontiguousarray(np.linalg.pinv(self.allocation_matrix))
        self.max_force_N = self._largest_unsaturated(slice(0, 3))
        """Largest pure force along any body axis that needs no EDF beyond its limit."""
        self.max_moment_Nm = self._largest_unsaturated(slice(3, 6))
        """Largest pure moment about any body axis that needs no EDF beyond its limit."""
        self._programs: dict[str, Any] | None = None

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
        f = np.ascontiguousarray(edf_thrust_N, dtype=float).reshape(len(EDF_NAMES) * 3)
        return wrench_of_kernel(self.allocation_matrix, f)

    def allocate(self, wrench: np.ndarray) -> ThrustAllocation:
        """Per-EDF thrust vectors for a 6-D body-frame wrench [fx, fy, fz, mx, my, mz] (N, N m)."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be a finite array of shape (6,), got {wrench!r}")
        w = w.copy()
        f, saturated = allocate_kernel(self.pseudo_inverse, w, self.max_thrust_N)
        achieved = wrench_of_kernel(self.allocation_matrix, f.ravel())
        return ThrustAllocation(w, f, saturated, achieved)

    def allocate_within_limits(self, wrench: np.ndarray) -> ThrustAllocation:
        """Per-EDF thrust vectors for a 6-D body-frame wrench that respect every EDF's limit.

        The rule, in order:

        1. the least-norm allocation ``pinv(A) w`` if every EDF is within its limit (then it is
           the answer of 2 as well, found without solving);
        2. else the least-norm thrusts with ``A f = w`` and ``|f_i| <= F_i`` if any exist;
        3. else the thrusts within the limits whose wrench minimises
           ``|f_err|^2 + |m_err / moment_error_lever_m|^2`` (force first by default; the
           least-norm ones among equally close).

        2 and 3 are convex programs (second-order cone limits) solved by IPOPT: step 3 is solved
        first, and if it comes within 1e-3 of the wrench step 2 is tried from there (kept if it
        meets the wrench to :data:`EXACT_WRENCH_TOL` within the limits).
        ``exact`` on the result says whether the request was met, ``wrench_error`` by how much
        it was missed.
        """
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be a finite array of shape (6,), got {wrench!r}")
        w = w.copy()
        f, saturated = allocate_kernel(self.pseudo_inverse, w, self.max_thrust_N)
        if not saturated.any():
            return ThrustAllocation(w, f, saturated, self.wrench_of(f))
        programs = self._limit_programs()
        f0 = f.ravel()
        closest = programs["closest"](x0=f0, p=w, lbg=-np.inf, ubg=self.max_thrust_N**2)
        f_best = np.asarray(closest["x"]).ravel()
        # A wrench on the edge of what the EDFs make is met by the closest-wrench program only
        # to its barrier's accuracy (about 1e-5 here); the exact program then settles it.
        if np.max(np.abs(self.allocation_matrix @ f_best - w)) <= _EXACT_PROBE_TOL:
            exact = programs["least_norm"](
                x0=f_best, p=w, lbg=np.r_[np.zeros(6), np.full(4, -np.inf)],
                ubg=np.r_[np.zeros(6), np.full(4, self.max_thrust_N**2)],
            )
            f_exact = np.asarray(exact["x"]).ravel()
            # A wrench on the edge of the feasible set leaves the equality program degenerate;
            # then the closest-wrench thrusts (exact already) are kept.
            if programs["least_norm"].stats()["success"] and self._within(f_exact, w):
                f_best = f_exact
        f_best = f_best.reshape(len(EDF_NAMES), 3)
        # The solvers meet the limits to their tolerance; a hair beyond it is put back inside.
        norms = np.linalg.norm(f_best, axis=1)
        f_best *= np.minimum(1.0, self.max_thrust_N / np.maximum(norms, 1e-300))[:, None]
        at_limit = np.linalg.norm(f_best, axis=1) >= self.max_thrust_N * (1.0 - _LIMIT_ACTIVE_TOL)
        return ThrustAllocation(w, f_best, at_limit, self.wrench_of(f_best))

    def __getstate__(self) -> dict[str, Any]:
        # The compiled programs do not pickle; a copy builds its own on first use.
        state = self.__dict__.copy()
        state["_programs"] = None
        return state

    def _within(self, f: np.ndarray, w: np.ndarray) -> bool:
        norms = np.linalg.norm(f.reshape(len(EDF_NAMES), 3), axis=1)
        return bool(
            np.all(norms <= self.max_thrust_N * (1.0 + _LIMIT_ACTIVE_TOL))
            and np.max(np.abs(self.allocation_matrix @ f - w)) <= EXACT_WRENCH_TOL
        )

    def _limit_programs(self) -> dict[str, Any]:
        """The two IPOPT programs of :meth:`allocate_within_limits`, built on first use (the
        wrench is their parameter)."""
        if self._programs is None:
            n = 3 * len(EDF_NAMES)
            f = ca.SX.sym("f", n)
            w = ca.SX.sym("w", 6)
            a = ca.DM(self.allocation_matrix)
            norms_sq = ca.vertcat(*[ca.sumsqr(f[3 * e : 3 * e + 3]) for e in range(len(EDF_NAMES))])
            err = ca.mtimes(a, f) - w
            scaled = ca.vertcat(err[0:3], err[3:6] / self.moment_error_lever_m)
            opts = {
                "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 200,
            }
            self._programs = {
                "closest": ca.nlpsol(
                    "edf_closest", "ipopt",
                    {"x": f, "p": w, "f": 0.5 * ca.sumsqr(scaled) + 0.5 * _REGULARISATION
                     * ca.sumsqr(f), "g": norms_sq},
                    opts,
                ),
                "least_norm": ca.nlpsol(
                    "edf_least_norm", "ipopt",
                    {"x": f, "p": w, "f": 0.5 * ca.sumsqr(f), "g": ca.vertcat(err, norms_sq)},
                    opts,
                ),
            }
        return self._programs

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
    return applied_wrench_kernel(
        data.actuator_force, model.actuator_gear, index.thrust_actuators, data.site_xmat,
        data.site_xpos, index.edf_sites, data.xipos, data.xmat, index.torso_body,
    )
