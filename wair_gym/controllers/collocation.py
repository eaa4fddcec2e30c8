"""The paper's controller in MuJoCo: the collocation plan's optimal thrust wrench, open loop.

The plan is solved once per scenario on the HROM (``wair_gym.collocation``) for the environment's
nominal ramp, gait and robot; every control step the controller applies the planned world-frame
thrust for the current time, rotated into the measured body frame (the EDFs are fixed to the
torso), while the legs run the same scripted trot the plan assumed.

On a 3-D environment (``body_mode="3d"``, e.g. ``WairHusky3D-v0``) the plan is by default the 3-D
HROM's: its 6-D wrench, lateral force and roll and yaw moments included, rotated into the measured
torso frame (``body="sagittal"`` replays the sagittal plan there instead, for comparison).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

from wair_gym.collocation.body import BODIES
from wair_gym.collocation.config import CollocationConfig
from wair_gym.collocation.problem import solve_collocation
from wair_gym.collocation.result import CollocationResult
from wair_gym.controllers.base import thrust_action
from wair_gym.core.config_hash import config_hash
from wair_gym.core.validation import check_choice, check_range
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.hrom.dynamics import wrench_world_to_body
from wair_gym.model.thrusters import sagittal_to_wrench

PLAN_CACHE_SIZE = 64
"""How many plans a process keeps (a sweep over many scenarios would otherwise keep them all)."""
_PLAN_CACHE: OrderedDict[str, CollocationResult] = OrderedDict()
"""Plans by scenario hash, most recently used last: every episode of an evaluation reuses one
solve."""

PLAN_FRICTION_MARGIN = 0.2
"""Fraction of the ground's friction coefficient the open-loop plan leaves unused (it plans with
mu (1 - margin)). The minimum-thrust plan puts the ground forces on the edge of their cones, so
the trot in MuJoCo would have no friction left to correct its speed: every disturbance would
slow the body for good, and on a slope that needs thrust it slides back. The margin costs
thrust: what the plan leaves of the cones, the EDFs must give instead."""

PLAN_FRICTION_MARGIN_3D = 0.5
"""The same for a 3-D plan, larger than the sagittal one. Balanced on two diagonal point feet,
the 3-D trot spends friction across the walk too (``eval/friction_budget.py`` measures how much),
which the plan does not model, so the plan must leave more of each cone unused. A larger margin
costs more thrust; this is the smallest of the margins tried with which the open-loop plan
climbs the headline ramp reliably."""


def default_friction_margin(body: str) -> float:
    """The open-loop plan's friction margin for an HROM form ("sagittal" or "3d")."""
    check_choice("body", body, BODIES)
    return PLAN_FRICTION_MARGIN_3D if body == "3d" else PLAN_FRICTION_MARGIN


def collocation_config_for(
    env: WairHuskyEnv, friction_margin: float = 0.0, **overrides: Any
) -> CollocationConfig:
    """The collocation scenario that matches ``env``'s nominal ramp (turned as its ground is),
    gait and robot, planned with the friction coefficient ``env.ramp.mu * (1 - friction_margin)``
    on the HROM form of ``env.body_mode`` (``overrides`` may set another ``body``)."""
    check_range("friction_margin", friction_margin, 0.0, 1.0, high_inclusive=False)
    trot = env.gait.config
    if trot.start_path_length_m > 0.0 or trot.speed_mps <= 0.0:
        raise ValueError(
            "the collocation baseline plans a walk that starts on the flat: needs "
            f"trot.start_path_length_m <= 0 and speed_mps > 0, got {trot.start_path_length_m}, "
            f"{trot.speed_mps}"
        )
    flat_s = -trot.start_path_length_m / trot.speed_mps
    slope_s = trot.duration_s - flat_s
    cfg = CollocationConfig(
        body="3d" if env.body_mode == "3d" else "sagittal",
        slope_deg=env.ramp.slope_deg,
        ramp_yaw_deg=env.ground.yaw_deg,
        mu=env.ramp.mu * (1.0 - friction_margin),
        flat_duration_s=flat_s,
        slope_duration_s=slope_s,
        slope_distance_m=trot.speed_mps * slope_s,
        f_min_N=env.reward_params.f_min_N,
        thrust_to_weight=env.params.thrust_to_weight,
        cycle_period_s=trot.cycle_period_s,
        swing_height_m=trot.swing_height_m,
        foothold_spacing_m=trot.foothold_spacing_m,
    )
    cfg = cfg.replace(**overrides) if overrides else cfg
    planned = cfg.trot_config()
    differing = [
        f for f in ("stance_lean", "body_height_m", "velocity_gain_s")
        if getattr(planned, f) != getattr(trot, f)
    ]
    if differing:
        raise ValueError(
            f"the collocation plan cannot represent the environment's gait: TrotConfig fields "
            f"{differing} differ from the defaults the collocation scenario uses"
        )
    return cfg


def plan_for(env: WairHuskyEnv, config: CollocationConfig | None = None) -> CollocationResult:
    """Solve (or reuse) the collocation plan of ``env``'s scenario."""
    cfg = config if config is not None else collocation_config_for(env)
    key = config_hash({"collocation": cfg.to_dict(), "params": env.params.to_dict()})
    if key in _PLAN_CACHE:
        _PLAN_CACHE.move_to_end(key)
        return _PLAN_CACHE[key]
    result = solve_collocation(cfg, params=env.params)
    if not result.converged:
        raise RuntimeError(
            f"collocation plan did not converge ({result.return_status}): {result.message}"
        )
    _PLAN_CACHE[key] = result
    while len(_PLAN_CACHE) > PLAN_CACHE_SIZE:
        _PLAN_CACHE.popitem(last=False)
    return result


class CollocationController:
    """Open-loop optimal thrust of the collocation plan, through the environment's action.

    :param lookahead_s: how far ahead of the current time the plan is sampled. Default: half a
        control step (the action holds over the step) plus the EDF spool-up time constant, which
        the first-order lag would otherwise add as delay.
    :param friction_margin: fraction of the friction coefficient the plan leaves unused; 0 plans
        with the ground's own mu, as the paper does. None: :func:`default_friction_margin` of the
        plan's HROM form (:data:`PLAN_FRICTION_MARGIN`, :data:`PLAN_FRICTION_MARGIN_3D`).
    :param body: HROM form of the plan; None follows the environment's ``body_mode``. A 3-D
        plan needs a 3-D environment; a sagittal plan runs on either.
    :param edf_limits: plan with each EDF's thrust within its limit
        (:attr:`CollocationConfig.edf_limits`); off, the plan is the wrench environments' one.

    In the per-EDF action mode the planned wrench reaches the EDFs through
    :meth:`~wair_gym.model.thrusters.ThrustAllocator.allocate_within_limits`.
    """

    name = "collocation"

    def __init__(
        self,
        lookahead_s: float | None = None,
        friction_margin: float | None = None,
        body: str | None = None,
        edf_limits: bool = False,
    ) -> None:
        if friction_margin is not None:
            check_range("friction_margin", friction_margin, 0.0, 1.0, high_inclusive=False)
        if body is not None:
            check_choice("body", body, BODIES)
        self.lookahead_s = lookahead_s
        self.friction_margin = None if friction_margin is None else float(friction_margin)
        self.body = body
        self.edf_limits = bool(edf_limits)
        self.plan: CollocationResult | None = None

    def reset(self, env: WairHuskyEnv) -> None:
        body = plan_body(env, self.body)
        margin = (
            self.friction_margin if self.friction_margin is not None
            else default_friction_margin(body)
        )
        self.plan = plan_for(
            env, collocation_config_for(env, margin, body=body, edf_limits=self.edf_limits)
        )
        self._lookahead = (
            self.lookahead_s
            if self.lookahead_s is not None
            else 0.5 * env.dt + env.params.edf_time_constant_s
        )

    def planned_world_wrench(self, t_s: float) -> np.ndarray:
        """Plan's wrench (world axes) at ``t_s``: [f_x, f_z, m_y], or the 6-D wrench of a 3-D
        plan; inputs are linear between knots."""
        assert self.plan is not None
        ts = self.plan.times_s
        return self.plan.thrust_at(min(max(t_s, float(ts[0])), float(ts[-1])))

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        assert self.plan is not None
        return planned_thrust_action(env, self.planned_world_wrench(env.time_s + self._lookahead))


def plan_body(env: WairHuskyEnv, body: str | None) -> str:
    """The HROM form a planner uses on ``env``: ``body``, or (None) the one of the environment's
    ``body_mode``. A 3-D plan needs a 3-D environment; a sagittal plan runs on either."""
    chosen = body if body is not None else ("3d" if env.body_mode == "3d" else "sagittal")
    if chosen == "3d" and env.body_mode != "3d":
        raise ValueError(
            f"a 3-D plan needs an environment with body_mode '3d', got {env.body_mode!r}"
        )
    return chosen


def planned_thrust_action(env: WairHuskyEnv, w_world: np.ndarray) -> np.ndarray:
    """``env``'s action for a plan's world-frame thrust wrench: the sagittal [f_x, f_z, m_y]
    rotated by the measured body pitch, or a 3-D plan's 6-D wrench rotated into the measured
    torso frame (the EDFs turn with the torso)."""
    if w_world.shape[0] == 6:
        rot = np.asarray(env.data.xmat[env.index.torso_body], dtype=float).reshape(3, 3)
        return thrust_action(env, np.concatenate([rot.T @ w_world[:3], rot.T @ w_world[3:]]))
    pitch = env.body_pitch_rad()
    return thrust_action(env, sagittal_to_wrench(wrench_world_to_body(w_world, pitch)))
