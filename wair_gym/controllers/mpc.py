"""Receding-horizon collocation (MPC): the paper's optimisation re-solved from the MuJoCo state.

Every ``replan_period_s`` the controller measures the robot's COM state (whole-robot COM and
velocity, body pitch and pitch rate) and the contact points of the feet that stand, and solves the
collocation problem over the next ``horizon_s`` of the scenario from there, warm-started from the
previous solution. Between re-plans it applies the latest plan's thrust for the current time.
Because it can be asked for the right action from any state, it is the expert for DAgger-style
labelling, and it corrects for disturbances the open-loop plan cannot see.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from wair_gym._validation import check_range
from wair_gym.collocation.problem import CollocationResult, solve_collocation
from wair_gym.controllers.base import thrust_action
from wair_gym.controllers.collocation import (
    PLAN_FRICTION_MARGIN,
    collocation_config_for,
    plan_for,
)
from wair_gym.envs.wair_husky_v0 import WairHuskyEnv
from wair_gym.hrom.dynamics import wrench_world_to_body
from wair_gym.model.thrusters import sagittal_to_wrench


@dataclass(frozen=True)
class MPCConfig:
    """Receding-horizon settings."""

    horizon_s: float = 0.75
    """Length of every re-solved horizon, s (one and a half trot cycles: long enough to see the
    next stance of both pairs, short enough to re-solve in a third of the period)."""
    intervals_per_s: float = 20.0
    """Collocation intervals per second of horizon (the full plan uses 20)."""
    replan_period_s: float = 0.2
    """Time between re-solves, s (the median re-solve takes under half of it on 2 cores)."""
    ipopt_tol: float = 1e-6
    """IPOPT tolerance of the re-solves (looser than the offline plan's: a re-plan is refined by
    the next one)."""
    min_horizon_s: float = 0.3
    """Near the end of the scenario, horizons shorter than this are not solved; the last plan
    is kept."""
    terminal_constraint: bool = False
    """Pin the horizon's final state to the reference (off: the tracking cost steers it)."""
    friction_margin: float = PLAN_FRICTION_MARGIN
    """Fraction of the friction coefficient the plans leave unused, as for the open-loop
    baseline (see :data:`wair_gym.controllers.collocation.PLAN_FRICTION_MARGIN`)."""
    edf_limits: bool = False
    """Plan with each EDF's thrust within its limit (``CollocationConfig.edf_limits``; off: the
    wrench environments' plans). In the per-EDF action mode the wrench reaches the EDFs through
    ``ThrustAllocator.allocate_within_limits`` either way."""

    def __post_init__(self) -> None:
        check_range("horizon_s", self.horizon_s, 0.1, 10.0)
        check_range("intervals_per_s", self.intervals_per_s, 2.0, 200.0)
        check_range("replan_period_s", self.replan_period_s, 0.0, 10.0, low_inclusive=False)
        check_range("min_horizon_s", self.min_horizon_s, 0.05, self.horizon_s)
        check_range("friction_margin", self.friction_margin, 0.0, 1.0, high_inclusive=False)


@dataclass
class MPCStats:
    """Solve statistics of one episode."""

    solve_times_s: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    failures: int = 0


def measured_com_state(env: WairHuskyEnv) -> np.ndarray:
    """[x, z, pitch, vx, vz, pitch_rate] of the whole robot, the HROM's state, from MuJoCo."""
    m, d, torso = env.model, env.data, env.index.torso_body
    mujoco.mj_subtreeVel(m, d)
    com = d.subtree_com[torso]
    vel = d.subtree_linvel[torso]
    vel6 = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, torso, vel6, 0)
    return np.array([com[0], com[2], env.body_pitch_rad(), vel[0], vel[2], vel6[1]])


def measured_contacts(env: WairHuskyEnv) -> np.ndarray:
    """(4, 3) ground contact points under the feet that touch the ground (NaN for the others)."""
    out = np.full((4, 3), np.nan)
    contacts = env._contacts
    if contacts is None:
        return out
    r = env.params.foot_radius_m
    for leg in np.flatnonzero(contacts.in_contact):
        centre = env.data.site_xpos[env.index.foot_sites[leg]]
        out[leg] = centre - r * env.ramp.normal_at(float(centre[0]))
    return out


class MPCController:
    """Collocation re-solved over a receding horizon from the measured state.

    :param config: horizon, resolution and re-planning rate.
    """

    name = "mpc"

    def __init__(self, config: MPCConfig | None = None) -> None:
        self.config = config if config is not None else MPCConfig()
        self.stats = MPCStats()
        self.plan: CollocationResult | None = None

    def reset(self, env: WairHuskyEnv) -> None:
        # The receding horizon starts from the measured sagittal state (measured_com_state).
        self._base = collocation_config_for(
            env, self.config.friction_margin, body="sagittal", edf_limits=self.config.edf_limits
        )
        # The full open-loop plan is the fall-back and the first warm start.
        self.plan = plan_for(env, self._base)
        self._next_replan_s = 0.0
        self._lookahead = 0.5 * env.dt + env.params.edf_time_constant_s
        self.stats = MPCStats()

    def _replan(self, env: WairHuskyEnv, t_s: float) -> None:
        c = self.config
        horizon = min(c.horizon_s, self._base.duration_s - t_s)
        if horizon < c.min_horizon_s:
            return
        cfg = self._base.replace(
            start_time_s=t_s,
            horizon_s=horizon,
            n_intervals=max(4, round(horizon * c.intervals_per_s)),
            terminal_constraint=c.terminal_constraint,
            ipopt_tol=c.ipopt_tol,
        )
        t0 = time.perf_counter()
        result = solve_collocation(
            cfg,
            warm_start=self.plan,
            initial_state=measured_com_state(env),
            params=env.params,
            current_contacts_m=measured_contacts(env),
        )
        self.stats.solve_times_s.append(time.perf_counter() - t0)
        self.stats.iterations.append(result.iterations)
        if result.converged:
            self.plan = result
        else:
            self.stats.failures += 1

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        t = env.time_s
        if t + 1e-9 >= self._next_replan_s:
            self._replan(env, t)
            self._next_replan_s += self.config.replan_period_s
        assert self.plan is not None
        ts, u = self.plan.times_s, self.plan.thrust_wrench
        tq = min(max(t + self._lookahead, float(ts[0])), float(ts[-1]))
        w_world = np.array([np.interp(tq, ts, u[:, i]) for i in range(3)])
        pitch = env.body_pitch_rad()
        return thrust_action(env, sagittal_to_wrench(wrench_world_to_body(w_world, pitch)))
