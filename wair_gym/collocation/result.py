"""The result of a collocation solve: the knot trajectory, thrust wrench and GRFs, the solver's
statistics and multipliers, and what evaluates the plan between knots (thrust and GRFs linear,
states on the Hermite cubic) or warm-starts another solve.

:func:`~wair_gym.collocation.problem.solve_collocation` makes it (also when IPOPT fails);
:mod:`.summary` turns it into the numbers of ``summary.json`` and :mod:`.output` into a run's
files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wair_gym.collocation.body import BodyForm, Hrom, body_form
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.footholds import LateralFootholds
from wair_gym.collocation.hermite_simpson import hermite_state
from wair_gym.collocation.scenario import ScenarioData
from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.hrom.dynamics import N_LEGS


@dataclass
class CollocationResult:
    """A solved (or failed) collocation problem with everything needed to analyse or reuse it."""

    config: CollocationConfig
    params: HuskyParams
    ramp: RampConfig
    data: ScenarioData
    times_s: np.ndarray
    """(N + 1,) knot times (re-timed if the final time was free)."""
    states: np.ndarray
    """(N + 1, nx) COM states at the knots (``body.state_names``; sagittal
    [x, z, pitch, vx, vz, pitch_rate])."""
    thrust_wrench: np.ndarray
    """(N + 1, nu) thrust wrench at the COM, world axes (sagittal [f_x, f_z, m_y]; 3-D
    [f_x, f_y, f_z, m_x, m_y, m_z]; N and N m)."""
    grf_N: np.ndarray
    """(N + 1, 4, ng) knot GRF of each foot (world axes; sagittal [f_x, f_z], 3-D [f_x, f_y, f_z]);
    zero where not in stance."""
    grf_defined: np.ndarray
    """(N + 1, 4) bool: the foot has a GRF at that knot (it is in stance next to it)."""
    x_mid: np.ndarray
    """(N, nx) Hermite midpoint states."""
    converged: bool
    return_status: str
    iterations: int
    """IPOPT iterations (with movable footholds: of both solves, see solve_collocation)."""
    solve_time_s: float
    build_time_s: float
    objective: float
    max_defect: float
    z: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    structure_key: tuple[Any, ...]
    final_time_s: float
    z_labels: list[tuple[Any, ...]]
    g_labels: list[tuple[Any, ...]]
    message: str = ""
    footholds: LateralFootholds | None = None
    """The stances whose footholds were decision variables (lateral_foothold_range_m > 0)."""
    foothold_shifts_m: np.ndarray | None = None
    """(runs,) how far each of those stances moved its foot across the walk, m."""
    edf_thrust_N: np.ndarray | None = None
    """(N + 1, 4, 3) the EDFs' thrust vectors at the knots, body axes, EDF_NAMES order (linear
    between knots), when the plan was solved with ``config.edf_limits``; else None."""
    _model: Hrom | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def body(self) -> BodyForm:
        """The HROM form the problem was transcribed on."""
        return body_form(self.config.body)

    @property
    def ground(self) -> YawedRamp:
        """The ground walked on (the ramp, turned by ``config.ramp_yaw_deg``)."""
        return YawedRamp(self.ramp, self.config.ramp_yaw_deg)

    @property
    def model(self) -> Hrom:
        """The HROM of this form and these parameters (built once)."""
        if self._model is None:
            self._model = self.body.model(self.params)
        return self._model

    @property
    def interval_stance(self) -> np.ndarray:
        return self.data.grid.interval_stance

    @property
    def n_intervals(self) -> int:
        return self.data.grid.n_intervals

    @property
    def mass_kg(self) -> float:
        return self.params.hrom_mass_kg

    def interval_grf(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(4, ng) GRFs at the left and right ends of interval ``k`` (zero for swing feet)."""
        ng = self.body.ng
        left = np.zeros((N_LEGS, ng))
        right = np.zeros((N_LEGS, ng))
        for leg in np.flatnonzero(self.interval_stance[k]):
            left[leg] = self.grf_N[k, leg]
            right[leg] = self.grf_N[k + 1, leg]
        return left, right

    def interval_of(self, t_s: float, side: str = "right") -> int:
        """Index of the interval holding ``t_s``; at a knot ``side`` picks the later or earlier."""
        t = self.times_s
        k = int(np.searchsorted(t, t_s, side="right" if side == "right" else "left")) - 1
        return min(max(k, 0), self.n_intervals - 1)

    def thrust_at(self, t_s: float) -> np.ndarray:
        """Thrust wrench (linear between knots), (nu,)."""
        return np.array(
            [np.interp(t_s, self.times_s, u) for u in self.thrust_wrench.T]
        )

    def grf_at(self, t_s: float, side: str = "right") -> np.ndarray:
        """(4, ng) GRFs acting at ``t_s`` (linear inside the interval, zero for swing feet)."""
        k = self.interval_of(t_s, side)
        left, right = self.interval_grf(k)
        tau = (t_s - self.times_s[k]) / (self.times_s[k + 1] - self.times_s[k])
        tau = min(max(tau, 0.0), 1.0)
        return (1.0 - tau) * left + tau * right

    def state_rates(self, k: int, model: Hrom | None = None) -> tuple[np.ndarray, ...]:
        """dx/dt at the left knot, midpoint and right knot of interval ``k`` (its own contacts)."""
        m = model if model is not None else self.model
        nq = self.body.nq
        contacts = self.data.contact_m[k][:, list(self.body.axes)]
        left, right = self.interval_grf(k)
        u0, u1 = self.thrust_wrench[k], self.thrust_wrench[k + 1]

        def f(x: np.ndarray, u: np.ndarray, grf: np.ndarray) -> np.ndarray:
            return np.concatenate([x[nq:], m.accelerations(x[:nq], x[nq:], u, contacts, grf)])

        return (
            f(self.states[k], u0, left),
            f(self.x_mid[k], 0.5 * (u0 + u1), 0.5 * (left + right)),
            f(self.states[k + 1], u1, right),
        )

    def state_at(self, t_s: float, model: Hrom | None = None) -> np.ndarray:
        """The collocated (Hermite cubic) state at ``t_s``, (nx,)."""
        k = self.interval_of(t_s)
        f0, _, f1 = self.state_rates(k, model)
        h = self.times_s[k + 1] - self.times_s[k]
        tau = min(max((t_s - self.times_s[k]) / h, 0.0), 1.0)
        return np.asarray(hermite_state(self.states[k], self.states[k + 1], f0, f1, h, tau))
