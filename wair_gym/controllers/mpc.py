"""Receding-horizon collocation (MPC): the paper's optimisation re-solved from the MuJoCo state.

Every ``replan_period_s`` the controller measures the robot's COM state (whole-robot COM and
velocity, body pitch and pitch rate) and the contact points of the feet that stand, and solves the
collocation problem over the next ``horizon_s`` of the scenario from there, warm-started from the
previous solution. Between re-plans it applies the latest plan's thrust for the current time.
Because it can be asked for the right action from any state, it is the expert for DAgger-style
labelling, and it corrects for disturbances the open-loop plan cannot see.

On a 3-D environment it re-plans the 3-D problem (``--body 3d``) from the measured 3-D state
(COM, roll, pitch and yaw and their rates), every ``replan_period_3d_s``: the 6-D wrench's roll
moment is the feedback that two diagonal feet cannot give about the line through them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from wair_gym.collocation.body import BODIES
from wair_gym.collocation.problem import solve_collocation
from wair_gym.collocation.result import CollocationResult
from wair_gym.controllers.collocation import (
    PLAN_FRICTION_MARGIN,
    collocation_config_for,
    plan_body,
    plan_for,
    planned_thrust_action,
)
from wair_gym.core.validation import check_choice, check_range
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.hrom.kinematics import euler_rate_matrix


@dataclass(frozen=True)
class MPCConfig:
    """Receding-horizon settings."""

    horizon_s: float = 0.75
    """Length of every re-solved horizon, s (one and a half trot cycles: long enough to see the
    next stance of both pairs, short enough to re-solve in a third of the period)."""
    intervals_per_s: float = 20.0
    """Collocation intervals per second of horizon (the full plan uses 20)."""
    replan_period_s: float = 0.2
    """Time between re-solves of the sagittal problem, s: long enough for a re-solve to finish
    well within it, so that the sagittal MPC could run in real time (``benchmarks/bench_mpc.py``
    checks that the median re-solve takes at most half of it)."""
    replan_period_3d_s: float = 0.05
    """Time between re-solves of the 3-D problem, s. In two-foot stance the body tips about the
    line through the diagonal feet within about a tenth of a second, and only the plan's roll
    moment holds it, so the re-plans must come well within that time: with longer periods
    the MPC climbs less often. A 3-D re-solve takes several times this period, so this MPC does
    not run in real time (the simulation waits for it)."""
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
    friction_margin_turned: float = 0.4
    """The same on a ramp turned from the walk (``ramp_yaw_deg`` != 0): the cross-slope makes
    the feet spend friction across the walk, so the re-plans need a larger margin than on the
    straight ramp, at the price of more thrust. ``WairHusky3D-v2``'s trot, which keeps the
    plan's footholds along the path, needs a larger one still on the most turned ramps."""
    hip_frontal_limits: bool = False
    """3-D re-plans keep the real legs' hip frontal joint range at their knots
    (``CollocationConfig.hip_frontal_limits``; the open-loop plan always does). Off by default:
    the HROM's massless legs are not the real ones, and from a body rolled by the trot the range
    can make re-plans infeasible, after which the robot falls; with the range free they solve."""
    edf_limits: bool = False
    """Plan with each EDF's thrust within its limit (``CollocationConfig.edf_limits``; off: the
    wrench environments' plans). In the per-EDF action mode the wrench reaches the EDFs through
    ``ThrustAllocator.allocate_within_limits`` either way."""

    def __post_init__(self) -> None:
        check_range("horizon_s", self.horizon_s, 0.1, 10.0)
        check_range("intervals_per_s", self.intervals_per_s, 2.0, 200.0)
        check_range("replan_period_s", self.replan_period_s, 0.0, 10.0, low_inclusive=False)
        check_range(
            "replan_period_3d_s", self.replan_period_3d_s, 0.0, 10.0, low_inclusive=False
        )
        check_range("min_horizon_s", self.min_horizon_s, 0.05, self.horizon_s)
        check_range("friction_margin", self.friction_margin, 0.0, 1.0, high_inclusive=False)
        check_range(
            "friction_margin_turned", self.friction_margin_turned, 0.0, 1.0, high_inclusive=False
        )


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


def measured_com_state_3d(env: WairHuskyEnv) -> np.ndarray:
    """[x, y, z, roll, pitch, yaw, vx, vy, vz, roll rate, pitch rate, yaw rate] of the whole
    robot, the 3-D HROM's state (COM and its velocity; the torso's Z-Y-X Euler angles and their
    rates, from its body-frame angular velocity), from MuJoCo."""
    m, d, torso = env.model, env.data, env.index.torso_body
    mujoco.mj_subtreeVel(m, d)
    com, vel = d.subtree_com[torso].copy(), d.subtree_linvel[torso].copy()
    vel6 = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, torso, vel6, 1)  # body frame
    euler = np.array(env.body_rpy_rad())
    rates = np.linalg.solve(euler_rate_matrix(euler), vel6[0:3])
    return np.concatenate([com, euler, vel, rates])


def measured_contacts(env: WairHuskyEnv) -> np.ndarray:
    """(4, 3) ground contact points under the feet that touch the ground (NaN for the others)."""
    out = np.full((4, 3), np.nan)
    contacts = env._contacts
    if contacts is None:
        return out
    r = env.params.foot_radius_m
    for leg in np.flatnonzero(contacts.in_contact):
        centre = env.data.site_xpos[env.index.foot_sites[leg]]
        out[leg] = centre - r * env.gait.ground_normal_at(centre)
    return out


class MPCController:
    """Collocation re-solved over a receding horizon from the measured state.

    :param config: horizon, resolution and re-planning rate.
    :param body: HROM form of the re-plans; None follows the environment's ``body_mode``. A 3-D
        MPC needs a 3-D environment; the sagittal one runs on either (on a 3-D environment it
        re-plans from the measured sagittal state and ignores roll and yaw).
    """

    name = "mpc"

    def __init__(self, config: MPCConfig | None = None, body: str | None = None) -> None:
        if body is not None:
            check_choice("body", body, BODIES)
        self.config = config if config is not None else MPCConfig()
        self.body = body
        self.stats = MPCStats()
        self.plan: CollocationResult | None = None

    def reset(self, env: WairHuskyEnv) -> None:
        body = plan_body(env, self.body)
        self._measured_state = measured_com_state_3d if body == "3d" else measured_com_state
        self._period_s = (
            self.config.replan_period_3d_s if body == "3d" else self.config.replan_period_s
        )
        c = self.config
        margin = c.friction_margin if env.ground.yaw_deg == 0.0 else c.friction_margin_turned
        self._base = collocation_config_for(env, margin, body=body, edf_limits=c.edf_limits)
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
            hip_frontal_limits=c.hip_frontal_limits,
        )
        t0 = time.perf_counter()
        result = solve_collocation(
            cfg,
            warm_start=self.plan,
            initial_state=self._measured_state(env),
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
            self._next_replan_s += self._period_s
        assert self.plan is not None
        ts = self.plan.times_s
        w_world = self.plan.thrust_at(min(max(t + self._lookahead, float(ts[0])), float(ts[-1])))
        return planned_thrust_action(env, w_world)
