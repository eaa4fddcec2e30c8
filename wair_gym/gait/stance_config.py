"""Settings of the stance-force fit (:mod:`wair_gym.gait.stance`), kept out of the compiled
module so that changing a default compiles nothing."""

from __future__ import annotations

from dataclasses import dataclass

from wair_gym.core.validation import check_range


@dataclass(frozen=True)
class StanceForceConfig:
    """Weights and limits of the stance-force fit."""

    cone_margin: float = 0.05
    """Fraction of the Coulomb cone kept in reserve: the forces stay in |f_t| <= (1 - margin) mu
    f_n, since the servos realise them only approximately."""
    f_min_N: float = 3.0
    """Smallest normal force of every stance foot (the paper's f_min): a foot that stops pressing
    loses its grip on the next disturbance."""
    moment_weight_per_m: float = 5.0
    """Weight of the moment rows against the force rows, 1/m: a moment error of 1 N m counts as a
    force error of this many N (about one over the half span of the hips)."""
    regularization: float = 1e-4
    """Weight of the squared foot forces (beyond their minimum normal force): among forces that
    fit equally well, the smallest, which for two feet are as parallel as the wrench allows, so
    that they use similar fractions of their cones."""

    def __post_init__(self) -> None:
        check_range("cone_margin", self.cone_margin, 0.0, 1.0, high_inclusive=False)
        check_range("f_min_N", self.f_min_N, 0.0, 1000.0)
        check_range("moment_weight_per_m", self.moment_weight_per_m, 0.0, 1e3)
        check_range("regularization", self.regularization, 0.0, 1.0)
