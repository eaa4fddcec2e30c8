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

from wair_gym._jit import kernel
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
        return np.array([getattr(self, f.name) for f in dataclasses.fields(self)], dtype=float)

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
        """The constants as the compiled terms read them (indices ``RP_*``)."""
        return np.array(
            [self.cone_margin, self.f_min_N, self.thrust_force_scale_N,
             self.thrust_moment_scale_Nm, self.w1, self.w2],
            dtype=float,
        )


RP_CONE_MARGIN, RP_F_MIN, RP_FORCE_SCALE, RP_MOMENT_SCALE, RP_W1, RP_W2 = range(6)
"""Positions in :meth:`RewardParams.as_array`."""


@kernel
def _block_sum(a: np.ndarray, lo: int, n: int) -> float:
    # NumPy's pairwise-sum leaf (n <= 128): sequential below 8, else 8 interleaved partial sums.
    if n <= 0:
        return 0.0
    if n < 8:
        r = a[lo]
        for i in range(1, n):
            r += a[lo + i]
        return r
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    whole = n - n % 8
    while i < whole:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@kernel
def pairwise_sum(a: np.ndarray, lo: int, n: int) -> float:
    """Sum of ``a[lo:lo + n]`` grouped exactly as NumPy's ``np.sum`` groups a contiguous float64
    array (leaves of at most 128, halved at multiples of 8 above), so that the compiled terms
    round like the NumPy expressions they replace."""
    if n <= 128:
        return _block_sum(a, lo, n)
    # NumPy recurses; a numba function that calls a recursive one cannot be loaded from the
    # cache, so walk the same binary tree with explicit stacks: a node is pushed once to split
    # it and popped again, after both halves, to add left + right.
    node_lo = np.empty(128, dtype=np.int64)
    node_n = np.empty(128, dtype=np.int64)
    split = np.zeros(128, dtype=np.bool_)
    sums = np.empty(128)
    top, n_sums = 0, 0
    node_lo[0], node_n[0] = lo, n
    while top >= 0:
        m = node_n[top]
        if m <= 128:
            sums[n_sums] = _block_sum(a, node_lo[top], m)
            n_sums += 1
            top -= 1
        elif split[top]:
            sums[n_sums - 2] = sums[n_sums - 2] + sums[n_sums - 1]
            n_sums -= 1
            top -= 1
        else:
            split[top] = True
            half = m // 2
            half -= half % 8
            start = node_lo[top]
            node_lo[top + 1], node_n[top + 1], split[top + 1] = start + half, m - half, False
            node_lo[top + 2], node_n[top + 2], split[top + 2] = start, half, False
            top += 2
    return sums[0]


@kernel
def _relu(x: float) -> float:
    # np.maximum(0, x): NaN stays NaN.
    return x if (x > 0.0 or x != x) else 0.0


@kernel
def progress_kernel(distance_before_m: float, distance_after_m: float) -> float:
    return distance_after_m - distance_before_m


@kernel
def posture_kernel(pitch_error_rad: float, roll_rad: float, dt_s: float) -> float:
    return (pitch_error_rad * pitch_error_rad + roll_rad * roll_rad) * dt_s


@kernel
def friction_cone_kernel(
    mu_eff: np.ndarray, stance: np.ndarray, mu: float, margin: float, dt_s: float
) -> float:
    n = mu_eff.shape[0]
    sq = np.empty(n)
    room = 1.0 - margin
    for i in range(n):
        e = _relu(mu_eff[i] / mu - margin) / room
        sq[i] = e * e if stance[i] else 0.0
    return pairwise_sum(sq, 0, n) * dt_s


@kernel
def foot_slip_kernel(slip_speed_mps: np.ndarray, stance: np.ndarray, dt_s: float) -> float:
    n = slip_speed_mps.shape[0]
    v = np.empty(n)
    for i in range(n):
        v[i] = slip_speed_mps[i] if stance[i] else 0.0
    return pairwise_sum(v, 0, n) * dt_s


@kernel
def normal_force_kernel(
    normal_force_N: np.ndarray, stance: np.ndarray, f_min_N: float, dt_s: float
) -> float:
    if f_min_N <= 0.0:
        return 0.0
    n = normal_force_N.shape[0]
    short = np.empty(n)
    for i in range(n):
        short[i] = _relu(f_min_N - normal_force_N[i]) / f_min_N if stance[i] else 0.0
    return pairwise_sum(short, 0, n) * dt_s


@kernel
def thrust_effort_kernel(
    thrust_force_N: np.ndarray,
    thrust_moment_Nm: np.ndarray,
    force_scale_N: float,
    moment_scale_Nm: float,
    w1: float,
    w2: float,
    dt_s: float,
) -> float:
    ff = 0.0
    for i in range(thrust_force_N.shape[0]):
        f = thrust_force_N[i] / force_scale_N
        ff += f * f
    mm = 0.0
    for i in range(thrust_moment_Nm.shape[0]):
        m = thrust_moment_Nm[i] / moment_scale_Nm
        mm += m * m
    return (0.5 * w1 * ff + 0.5 * w2 * mm) * dt_s


@kernel
def fall_kernel(fell: bool) -> float:
    return 1.0 if fell else 0.0


def _same_shape(*arrays: Any) -> list[np.ndarray]:
    # The terms broadcast their arguments as the NumPy expressions did; the kernels see 1-D.
    return [np.ascontiguousarray(a).ravel() for a in np.broadcast_arrays(*arrays)]


def progress_term(distance_before_m: float, distance_after_m: float) -> float:
    """Distance gained along the path in the step, in metres (negative when sliding back).

    The one term that is not a non-negative magnitude: losing ground is negative progress.
    """
    return float(progress_kernel(float(distance_before_m), float(distance_after_m)))


def posture_term(pitch_error_rad: float, roll_rad: float, dt_s: float) -> float:
    """(pitch error^2 + roll^2) * dt, with pitch measured against the slope-parallel reference."""
    return float(posture_kernel(float(pitch_error_rad), float(roll_rad), float(dt_s)))


def friction_cone_term(
    mu_eff: np.ndarray, stance: np.ndarray, mu: float, margin: float, dt_s: float
) -> float:
    """Sum over stance feet of max(0, mu_eff / mu - margin)^2 / (1 - margin)^2, times dt.

    Zero while every stance foot uses less than ``margin`` of its cone; 1 per foot-second at the
    cone's edge.
    """
    m, s = _same_shape(np.asarray(mu_eff, dtype=float), np.asarray(stance, dtype=bool))
    return float(friction_cone_kernel(m, s, float(mu), float(margin), float(dt_s)))


def foot_slip_term(slip_speed_mps: np.ndarray, stance: np.ndarray, dt_s: float) -> float:
    """Metres slid by stance feet in the step: sum of stance contact-point speeds times dt."""
    v, s = _same_shape(np.asarray(slip_speed_mps, dtype=float), np.asarray(stance, dtype=bool))
    return float(foot_slip_kernel(v, s, float(dt_s)))


def normal_force_term(
    normal_force_N: np.ndarray, stance: np.ndarray, f_min_N: float, dt_s: float
) -> float:
    """Sum over planned stance feet of max(0, f_min - f_n) / f_min, times dt: fires when a foot
    that should carry load is (nearly) unloaded, the paper's loss-of-contact failure."""
    f, s = _same_shape(np.asarray(normal_force_N, dtype=float), np.asarray(stance, dtype=bool))
    return float(normal_force_kernel(f, s, float(f_min_N), float(dt_s)))


def thrust_effort_term(
    thrust_force_N: np.ndarray, thrust_moment_Nm: np.ndarray, params: RewardParams, dt_s: float
) -> float:
    """The paper's J = 1/2 w1 |f_t|^2 + 1/2 w2 |m_t|^2 on the normalised applied wrench, times dt."""
    f = np.ascontiguousarray(thrust_force_N, dtype=float).ravel()
    m = np.ascontiguousarray(thrust_moment_Nm, dtype=float).ravel()
    return float(
        thrust_effort_kernel(
            f, m, float(params.thrust_force_scale_N), float(params.thrust_moment_scale_Nm),
            float(params.w1), float(params.w2), float(dt_s),
        )
    )


def fall_term(fell: bool) -> float:
    """1 on the step the robot falls, else 0."""
    return float(fall_kernel(bool(fell)))


REWARD_TERMS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RewardWeights))
"""Every term name, in the order they are reported."""

_RAW_TERMS_ORDER = (
    "progress", "posture", "friction_cone", "foot_slip", "normal_force", "thrust_effort", "fall"
)
if REWARD_TERMS != _RAW_TERMS_ORDER:  # raw_terms_kernel fills its output in this order
    raise RuntimeError(f"raw_terms_kernel must follow REWARD_TERMS {REWARD_TERMS}")


@kernel
def raw_terms_kernel(
    distance_before_m: float,
    distance_after_m: float,
    pitch_error_rad: float,
    roll_rad: float,
    mu_eff: np.ndarray,
    slip_speed_mps: np.ndarray,
    normal_force_N: np.ndarray,
    stance: np.ndarray,
    stance_plan: np.ndarray,
    fell: bool,
    thrust_wrench: np.ndarray,
    mu: float,
    params: np.ndarray,
    dt_s: float,
) -> np.ndarray:
    """(7,) every unweighted term of one step, in REWARD_TERMS order (what the environment
    evaluates); ``params`` is :meth:`RewardParams.as_array`, ``thrust_wrench`` the applied 6-D
    wrench."""
    raw = np.empty(7)
    raw[0] = progress_kernel(distance_before_m, distance_after_m)
    raw[1] = posture_kernel(pitch_error_rad, roll_rad, dt_s)
    raw[2] = friction_cone_kernel(mu_eff, stance, mu, params[RP_CONE_MARGIN], dt_s)
    raw[3] = foot_slip_kernel(slip_speed_mps, stance, dt_s)
    raw[4] = normal_force_kernel(normal_force_N, stance_plan, params[RP_F_MIN], dt_s)
    raw[5] = thrust_effort_kernel(
        thrust_wrench[:3], thrust_wrench[3:], params[RP_FORCE_SCALE], params[RP_MOMENT_SCALE],
        params[RP_W1], params[RP_W2], dt_s,
    )
    raw[6] = fall_kernel(fell)
    return raw
