"""Constants of the reward terms (:mod:`wair_gym.envs.rewards`) and what each reward version
changes, kept out of the compiled module so that changing them compiles nothing."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from wair_gym.core.validation import check_range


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
    edf_margin: float = dataclasses.field(default=0.9, metadata={"term": "edf_limit"})
    """EDF command fraction (commanded thrust over the fan's limit) above which the EDF-limit
    term fires."""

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
        check_range("edf_margin", self.edf_margin, 0.0, 1.0, low_inclusive=False,
                    high_inclusive=False)

    def as_dict(self, weighted: tuple[str, ...] | None = None) -> dict[str, float]:
        """Every constant by name; with ``weighted`` (the terms a reward has), only those of
        its terms: a constant declared for one term (its field's ``term`` metadata) is left out
        when that term is not in the reward, so a reward's settings (and config hash) stay
        what they were before the term existed."""
        return {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self)
            if weighted is None or f.metadata.get("term", None) in (None, *weighted)
        }

    def as_record(self) -> np.ndarray:
        """The constants as one :data:`REWARD_PARAMS` record (what the compiled terms read)."""
        record = np.zeros((), dtype=REWARD_PARAMS)
        for f in dataclasses.fields(self):
            record[f.name] = getattr(self, f.name)
        return record


REWARD_PARAMS = np.dtype([(f.name, np.float64) for f in dataclasses.fields(RewardParams)])
"""One robot's :class:`RewardParams` as a record, by field name."""


REWARD_VERSION_CHANGES: dict[str, dict[str, float]] = {
    "v0": {},
    "v1": {"thrust_effort": -20.0},
    "v2": {},
    "v3": {},
}
"""The reward versions, oldest first, and the weights each one changes from the one before it
(a version also has every term introduced in it or before it, at the weight its declaration
gives: ``reward_term(since=...)`` in :mod:`wair_gym.envs.rewards`).

- v0: the first release. Its thrust-effort weight is so small (an efficient climb's effort
  costs a negligible part of its progress reward) that PPO fine-tuning trades efficiency for
  anything.
- v1: the paper's efficiency. The effort term (its J) weighs so that the collocation plan's
  thrust costs a sizeable part of the progress reward of the climb: PPO then keeps the thrust
  near the optimum instead of raising it.
- v2: v1 and the terms a robot on a ramp turned from its walk needs: sideways drift of the body
  (``lateral_slip``) and its yaw rate (``yaw_rate``).
- v3: v2 and what the 3-D robust task needs: more weight on the body's roll (``roll``), which a
  cross-slope causes, and fans kept inside their limits (``edf_limit``).
"""
REWARD_VERSION_NAMES: tuple[str, ...] = tuple(REWARD_VERSION_CHANGES)
