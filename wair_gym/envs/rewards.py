"""Reward terms of the WairHusky environments.

Each term is a small named function returning a non-negative magnitude for one control step; the
sign and size live in :class:`RewardWeights` (progress is rewarded, everything else costs). The
environment reports ``weight * term`` for every term in ``info["reward_terms"]`` and the reward is
exactly their sum: there is no other transform, no clipping and no hidden scaling by the step.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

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


def progress_term(distance_before_m: float, distance_after_m: float) -> float:
    """Distance gained along the path in the step, in metres (negative when sliding back).

    The one term that is not a non-negative magnitude: losing ground is negative progress.
    """
    return float(distance_after_m - distance_before_m)


def posture_term(pitch_error_rad: float, roll_rad: float, dt_s: float) -> float:
    """(pitch error^2 + roll^2) * dt, with pitch measured against the slope-parallel reference."""
    return float((pitch_error_rad**2 + roll_rad**2) * dt_s)


def friction_cone_term(
    mu_eff: np.ndarray, stance: np.ndarray, mu: float, margin: float, dt_s: float
) -> float:
    """Sum over stance feet of max(0, mu_eff / mu - margin)^2 / (1 - margin)^2, times dt.

    Zero while every stance foot uses less than ``margin`` of its cone; 1 per foot-second at the
    cone's edge.
    """
    util = np.asarray(mu_eff, dtype=float) / mu
    excess = np.maximum(0.0, util - margin) / (1.0 - margin)
    return float(np.sum(np.where(stance, excess**2, 0.0)) * dt_s)


def foot_slip_term(slip_speed_mps: np.ndarray, stance: np.ndarray, dt_s: float) -> float:
    """Metres slid by stance feet in the step: sum of stance contact-point speeds times dt."""
    return float(np.sum(np.where(stance, slip_speed_mps, 0.0)) * dt_s)


def normal_force_term(
    normal_force_N: np.ndarray, stance: np.ndarray, f_min_N: float, dt_s: float
) -> float:
    """Sum over planned stance feet of max(0, f_min - f_n) / f_min, times dt: fires when a foot
    that should carry load is (nearly) unloaded, the paper's loss-of-contact failure."""
    if f_min_N <= 0.0:
        return 0.0
    short = np.maximum(0.0, f_min_N - np.asarray(normal_force_N, dtype=float)) / f_min_N
    return float(np.sum(np.where(stance, short, 0.0)) * dt_s)


def thrust_effort_term(
    thrust_force_N: np.ndarray, thrust_moment_Nm: np.ndarray, params: RewardParams, dt_s: float
) -> float:
    """The paper's J = 1/2 w1 |f_t|^2 + 1/2 w2 |m_t|^2 on the normalised applied wrench, times dt."""
    f = np.asarray(thrust_force_N, dtype=float) / params.thrust_force_scale_N
    m = np.asarray(thrust_moment_Nm, dtype=float) / params.thrust_moment_scale_Nm
    return float((0.5 * params.w1 * (f @ f) + 0.5 * params.w2 * (m @ m)) * dt_s)


def fall_term(fell: bool) -> float:
    """1 on the step the robot falls, else 0."""
    return 1.0 if fell else 0.0


REWARD_TERMS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RewardWeights))
"""Every term name, in the order they are reported."""
