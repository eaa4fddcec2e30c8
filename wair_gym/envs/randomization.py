"""Domain randomisation of the WairHusky environments, and the named tasks built from it.

A :class:`DomainRandomization` holds the ranges the environment samples at every reset (and, for
pushes and sensor noise, every step) from its own seeded ``np_random``: the same seed gives the
same ground, robot, pushes and noise whatever the controller does, so every controller of an
evaluation meets the same episodes. The controllers are told none of it: the model-based ones
plan for the nominal robot and the commanded ramp, and the observation has no friction entry.

:data:`TASKS` names the randomisations a user trains and evaluates on (``"nominal"``: none;
``"robust"``: the ranges below); ``gym.make(id, domain_randomization="robust")`` takes a name.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from wair_gym.core.validation import check_range, dataclass_from_mapping


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges sampled at every reset (all off by default). A range (lo, hi) is uniform; None is off."""

    friction_mu: tuple[float, float] | None = None
    """Ground friction coefficient (the controllers plan with the nominal ``mu``)."""
    body_mass_scale: tuple[float, float] | None = None
    """Multiplier on the torso mass."""
    thrust_gain_scale: tuple[float, float] | None = None
    """Multiplier on every EDF's thrust (an unmodelled loss or gain)."""
    edf_time_constant_s: tuple[float, float] | None = None
    """EDF spool-up time constant."""
    slope_deg: tuple[float, float] | None = None
    """Incline angle, degrees (the scene's ground is moved when it changes; the slope is
    commanded, so controllers and the observation know it)."""
    ramp_yaw_deg: tuple[float, float] | None = None
    """Angle of the ramp's fall line from the walking direction, degrees, at most 45 (3-D body
    only; the scene's ground is moved when it changes). Like the slope it is commanded: the
    model-based controllers plan on the turned ramp; the observation does not carry it."""
    push_force_N: tuple[float, float] | None = None
    """Magnitude of random horizontal pushes on the torso."""
    push_direction_deg: tuple[float, float] | None = None
    """Direction of a push in the horizontal plane, degrees from the walking direction +x
    towards +y (90: sideways, to the robot's left), drawn per push; None: the whole circle."""
    push_probability: float = 0.0
    """Chance per control step that a push starts (it lasts push_duration_s)."""
    push_duration_s: float = 0.1
    observation_noise_scale: float = 0.0
    """Multiplier on every observation group's declared ``noise_std``
    (:data:`~wair_gym.envs.step_kernels.OBSERVATION`): zero-mean Gaussian noise added to the sensed
    entries of every observation (0 = exact readings)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            bad_pair = isinstance(v, tuple) and (
                len(v) != 2 or not (np.isfinite(v).all() and 0.0 <= v[0] <= v[1])
            )
            if bad_pair:
                raise ValueError(
                    f"domain_randomization.{f.name} must be a (low, high) pair with "
                    f"0 <= low <= high, got {v!r}"
                )
        if self.push_direction_deg is not None and self.push_direction_deg[1] > 360.0:
            raise ValueError(
                "domain_randomization.push_direction_deg must lie in [0, 360], got "
                f"{self.push_direction_deg!r}"
            )
        if self.ramp_yaw_deg is not None and self.ramp_yaw_deg[1] > 45.0:
            raise ValueError(
                f"domain_randomization.ramp_yaw_deg must lie in [0, 45], got {self.ramp_yaw_deg!r}"
            )
        check_range("push_probability", self.push_probability, 0.0, 1.0)
        check_range("push_duration_s", self.push_duration_s, 0.0, 10.0)
        check_range("observation_noise_scale", self.observation_noise_scale, 0.0, 10.0)

    @classmethod
    def from_mapping(
        cls, value: str | dict[str, Any] | DomainRandomization | None
    ) -> DomainRandomization:
        """From a task name of :data:`TASKS`, a partial mapping of the fields, an instance or None."""
        if isinstance(value, str):
            if value not in TASKS:
                raise ValueError(
                    f"domain_randomization {value!r} is not a task name; allowed: {', '.join(TASKS)}"
                )
            return TASKS[value]
        return dataclass_from_mapping(cls, value, "domain_randomization")

    def as_dict(self) -> dict[str, Any]:
        """Every field by name; those of :data:`RECORDED_WHEN_SET` only when set, so that the
        settings (and config hashes) of the tasks that came before them stay what they were."""
        out = dataclasses.asdict(self)
        for name in RECORDED_WHEN_SET:
            if out[name] is None:
                del out[name]
        return out


RECORDED_WHEN_SET: tuple[str, ...] = ("ramp_yaw_deg", "push_direction_deg")
"""Fields that came after the first tasks, in their settings only when set."""


ROBUST = DomainRandomization(
    friction_mu=(0.25, 0.45),
    body_mass_scale=(0.85, 1.15),
    thrust_gain_scale=(0.85, 1.15),
    edf_time_constant_s=(0.02, 0.08),
    slope_deg=(0.0, 35.0),
    push_force_N=(10.0, 30.0),
    push_probability=0.01,
    push_duration_s=0.1,
    observation_noise_scale=1.0,
)
"""The robust task: ground friction the controllers are not told (0.25-0.45 against the nominal
0.35), slopes from flat to 35 deg, torso mass and thrust gain +-15 %, EDF lag from half to twice
the nominal 0.04 s, horizontal pushes of 10-30 N for 0.1 s (starting with probability 0.01 per
control step: about three per episode) and sensor noise at the declared ``noise_std`` of each observation group."""

ROBUST_3D = dataclasses.replace(ROBUST, ramp_yaw_deg=(0.0, 30.0))
"""The 3-D robust task: the robust task's ranges on a ramp turned 0-30 deg from the walk, drawn
per episode (the pushes' direction is drawn over the whole circle, so they push sideways and
along the walk). A 3-D body only."""

TASKS: dict[str, DomainRandomization] = {
    "nominal": DomainRandomization(), "robust": ROBUST, "robust3d": ROBUST_3D,
}
"""Named randomisations (``domain_randomization=<name>``)."""
