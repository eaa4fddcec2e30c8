"""Weights and constants of the reward terms (:mod:`wair_gym.envs.rewards`), kept out of the
compiled module so that changing a default compiles nothing."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from wair_gym.core.validation import check_finite, check_range, dataclass_from_mapping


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
    def from_mapping(
        cls, weights: dict[str, Any] | RewardWeights | None, version: str = "v0"
    ) -> RewardWeights:
        """The weights of reward ``version`` (:data:`REWARD_VERSIONS`) with the entries of a
        partial mapping replaced (an instance is taken as it is); an unknown term name is a
        ValueError (no silent typo)."""
        if version not in REWARD_VERSIONS:
            raise ValueError(
                f"reward_version {version!r} is not one of {', '.join(REWARD_VERSIONS)}"
            )
        if isinstance(weights, RewardWeights):
            return weights
        changes = dataclasses.asdict(dataclass_from_mapping(cls, weights, "reward_weights"))
        given = set(weights or {})
        return dataclasses.replace(
            REWARD_VERSIONS[version], **{k: v for k, v in changes.items() if k in given}
        )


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

    def as_record(self) -> np.ndarray:
        """The constants as one :data:`REWARD_PARAMS` record (what the compiled terms read)."""
        record = np.zeros((), dtype=REWARD_PARAMS)
        for f in dataclasses.fields(self):
            record[f.name] = getattr(self, f.name)
        return record


REWARD_PARAMS = np.dtype([(f.name, np.float64) for f in dataclasses.fields(RewardParams)])
"""One robot's :class:`RewardParams` as a record, by field name."""


REWARD_VERSIONS: dict[str, RewardWeights] = {
    "v0": RewardWeights(),
    "v1": RewardWeights(thrust_effort=-20.0),
}
"""The weights of every env version (``WairHusky-v0`` / ``-v1`` and their variants).

- v0: the first release. Its thrust-effort weight is so small (an efficient climb's effort
  costs about 0.1 % of its progress reward) that PPO fine-tuning trades efficiency for anything.
- v1: the paper's efficiency. The effort term (its J) weighs so that the collocation plan's
  thrust costs about a sixth of the progress reward of the climb: PPO then keeps the thrust near
  the optimum instead of raising it (measured in the README's Results).
"""
