"""Reward terms of the WairHusky environments, computed for a batch of robots at once.

Each term is a small named function of one control step's :class:`StepQuantities` (arrays with
a leading robot axis, written by the compiled step) and the :class:`RewardParams` of every robot,
returning one non-negative magnitude per robot; the sign and size live in :class:`RewardWeights`
(progress is rewarded, everything else costs). The environment reports ``weight * term`` for
every term in ``info["reward_terms"]`` and the reward is exactly their sum: there is no other
transform, no clipping and no hidden scaling by the step.

Adding a term is one function here, one weight in :class:`RewardWeights` and one line in
``REWARD_FUNCTIONS``; the terms are plain NumPy over robots, so changing them compiles nothing.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from wair_gym._validation import check_finite, check_range, dataclass_from_mapping


@dataclass(frozen=True)
class RewardWeights:
    """Weight of every reward term (reward = sum of weight * term)."""

    progress: float = 10.0
    """Per metre gained along the path (distance along the slope on the incline)."""
    posture: float = -0.5
    """Per rad^2 of body attitude error (pitch against slope-parallel, and roll), per second."""
    friction_cone: float = -2.0
    """Per unit of squared cone utilisation above the margin, summed over stance feet, per second."""
    foot_slip: float = -5.0
    """Per metre of stance-foot slip in the step."""
    normal_force: float = -1.0
    """Per unit of normal-force shortfall below f_min (as a fraction of f_min), per second."""
    thrust_effort: float = -0.2
    """Per unit of the paper's J = 1/2 w1 |f_t|^2 + 1/2 w2 |m_t|^2 (normalised), per second."""
    fall: float = -10.0
    """Once, on the step the robot falls."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_finite(f"reward weight {f.name}", getattr(self, f.name))

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    def as_array(self) -> np.ndarray:
        """The weights in REWARD_TERMS order."""
        return np.array([getattr(self, name) for name in REWARD_TERMS], dtype=float)

    @classmethod
    def from_mapping(cls, weights: dict[str, Any] | RewardWeights | None) -> RewardWeights:
        """Build from a partial mapping; an unknown term name is a ValueError (no silent typo)."""
        return dataclass_from_mapping(cls, weights, "reward_weights")


@dataclass(frozen=True)
class RewardParams:
    """Constants the terms need (not weights)."""

    cone_margin: float = 0.8
    """Cone utilisation |f_t| / (mu f_n) above which the friction-cone term fires. MuJoCo clamps
    the friction force to the cone and slips instead of violating it, so the term must fire before
    utilisation reaches 1."""
    f_min_N: float = 5.0
    """Minimum stance normal force (the paper's f_min; the collocation baseline's default)."""
    thrust_force_scale_N: float = 50.0
    """Normalises |f_t| in the effort term (about the robot's weight)."""
    thrust_moment_scale_Nm: float = 5.0
    """Normalises |m_t| in the effort term."""
    w1: float = 1.0
    """The paper's force weight w1 in J (applied to the normalised force)."""
    w2: float = 1.0
    """The paper's moment weight w2 in J (applied to the normalised moment)."""

    def __post_init__(self) -> None:
        check_range("cone_margin", self.cone_margin, 0.0, 1.0, low_inclusive=False,
                    high_inclusive=False)
        check_range("f_min_N", self.f_min_N, 0.0, None)
        check_range("thrust_force_scale_N", self.thrust_force_scale_N, 0.0, None,
                    low_inclusive=False)
        check_range("thrust_moment_scale_Nm", self.thrust_moment_scale_Nm, 0.0, None,
                    low_inclusive=False)
        check_range("w1", self.w1, 0.0, None)
        check_range("w2", self.w2, 0.0, None)

    def as_array(self) -> np.ndarray:
        """The constants in field order (a robot's row of the batch's :class:`ParamColumns`)."""
        return np.array([getattr(self, f.name) for f in dataclasses.fields(self)], dtype=float)


_PARAM_NAMES = tuple(f.name for f in dataclasses.fields(RewardParams))


class ParamColumns:
    """Every robot's :class:`RewardParams` as columns: ``p.cone_margin`` is an (n,) array."""

    def __init__(self, rows: np.ndarray) -> None:
        for k, name in enumerate(_PARAM_NAMES):
            setattr(self, name, rows[:, k])


class StepQuantities(NamedTuple):
    """What one control step gives the reward terms, one row per robot (see the environment's
    manual for each quantity)."""

    distance_before_m: np.ndarray
    """(n,) distance of the COM along the slope before the step."""
    distance_after_m: np.ndarray
    """(n,) and after it."""
    pitch_error_rad: np.ndarray
    """(n,) body pitch minus the slope-parallel reference pitch."""
    roll_rad: np.ndarray
    """(n,)"""
    mu_eff: np.ndarray
    """(n, 4) |f_t| / f_n of every foot (0 off the ground)."""
    slip_speed_mps: np.ndarray
    """(n, 4) tangential speed of every foot's contact point."""
    normal_force_N: np.ndarray
    """(n, 4)"""
    stance: np.ndarray
    """(n, 4) bool: planned stance feet that touch the ground."""
    stance_plan: np.ndarray
    """(n, 4) bool: the gait's stance feet over the step."""
    fell: np.ndarray
    """(n,) bool: the robot fell in the step."""
    thrust_wrench: np.ndarray
    """(n, 6) applied thrust wrench, body frame (N, N m)."""
    mu: np.ndarray
    """(n,) ground friction of the episode."""
    dt_s: np.ndarray
    """(n,) control period."""


def stance_slip_m(q: StepQuantities) -> np.ndarray:
    """Metres slid by stance feet in the step: sum of stance contact-point speeds times dt."""
    return np.where(q.stance, q.slip_speed_mps, 0.0).sum(axis=1) * q.dt_s


def progress(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """Distance gained along the path in the step, in metres (negative when sliding back): the
    one term that is not a non-negative magnitude."""
    return q.distance_after_m - q.distance_before_m


def posture(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """(pitch error^2 + roll^2) * dt, with pitch measured against the slope-parallel reference."""
    return (q.pitch_error_rad**2 + q.roll_rad**2) * q.dt_s


def friction_cone(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """Sum over stance feet of max(0, mu_eff / mu - margin)^2 / (1 - margin)^2, times dt: zero
    while every stance foot uses less than ``cone_margin`` of its cone, 1 per foot-second at the
    cone's edge."""
    margin = p.cone_margin[:, None]
    excess = np.maximum(q.mu_eff / q.mu[:, None] - margin, 0.0) / (1.0 - margin)
    return np.where(q.stance, excess * excess, 0.0).sum(axis=1) * q.dt_s


def foot_slip(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """Metres slid by stance feet in the step."""
    return stance_slip_m(q)


def normal_force(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """Sum over planned stance feet of max(0, f_min - f_n) / f_min, times dt: fires when a foot
    that should carry load is (nearly) unloaded, the paper's loss-of-contact failure (0 when
    f_min is 0)."""
    f_min = p.f_min_N[:, None]
    short = np.maximum(f_min - q.normal_force_N, 0.0) / np.where(f_min > 0.0, f_min, 1.0)
    return np.where(q.stance_plan & (f_min > 0.0), short, 0.0).sum(axis=1) * q.dt_s


def thrust_effort(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """The paper's J = 1/2 w1 |f_t|^2 + 1/2 w2 |m_t|^2 on the normalised applied wrench, times dt."""
    f = q.thrust_wrench[:, :3] / p.thrust_force_scale_N[:, None]
    m = q.thrust_wrench[:, 3:] / p.thrust_moment_scale_Nm[:, None]
    return (0.5 * p.w1 * (f * f).sum(axis=1) + 0.5 * p.w2 * (m * m).sum(axis=1)) * q.dt_s


def fall(q: StepQuantities, p: ParamColumns) -> np.ndarray:
    """1 on the step the robot falls, else 0."""
    return q.fell.astype(float)


RewardFunction = Callable[[StepQuantities, ParamColumns], np.ndarray]

REWARD_FUNCTIONS: dict[str, RewardFunction] = {
    "progress": progress,
    "posture": posture,
    "friction_cone": friction_cone,
    "foot_slip": foot_slip,
    "normal_force": normal_force,
    "thrust_effort": thrust_effort,
    "fall": fall,
}
"""Every term, in the order they are reported."""

REWARD_TERMS: tuple[str, ...] = tuple(REWARD_FUNCTIONS)
"""Every term name, in the order they are reported."""

if set(REWARD_TERMS) != {f.name for f in dataclasses.fields(RewardWeights)}:
    raise RuntimeError(
        f"RewardWeights must have one weight per reward function: {sorted(REWARD_TERMS)}"
    )


def raw_terms(q: StepQuantities, params: np.ndarray) -> np.ndarray:
    """(n, n_terms) every unweighted term of every robot's step, in REWARD_TERMS order;
    ``params`` is (n, n_params), each row a :meth:`RewardParams.as_array`."""
    p = ParamColumns(params)
    out = np.empty((params.shape[0], len(REWARD_FUNCTIONS)))
    for k, fn in enumerate(REWARD_FUNCTIONS.values()):
        out[:, k] = fn(q, p)
    return out


def weighted_terms(q: StepQuantities, params: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(n, n_terms) ``weight * term``; ``weights`` (n, n_terms), rows of
    :meth:`RewardWeights.as_array`."""
    return raw_terms(q, params) * weights
