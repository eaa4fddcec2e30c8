"""The single source of Husky Carbon's numbers.

Every physical number of the robot that the MuJoCo model, the reduced-order model (HROM) and the
controllers use lives in :class:`HuskyParams`. Each field says where its default comes from:

* ``[HROM]``: the lab's public reduced-order-model code and 2020 URDF of Husky (facts).
* ``[paper]``: the seed paper "Thruster-Assisted Incline Walking".
* ``[estimate]``: not published; our choice, explained in the field's comment.

Conventions used everywhere in the package:

* World frame: x forward (up the ramp), y left, z up. Gravity is -z.
* Body frame: origin at the "body centre" of the lab's code (the plane of the hip joints), x forward,
  y left, z up. The centre of mass sits at ``com_offset_m`` from it.
* Legs are ordered as the paper's set F = {FR, HR, FL, HL}.
* Joint angles are zero with the leg straight down. Hip frontal (HF) is positive for abduction
  (foot moves away from the body midline), hip sagittal (HS) positive moves the foot backward, knee
  (K) positive bends the tibia backward relative to the femur (knee points forward).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wair_gym.core.validation import check_positive, check_range

GRAVITY_MPS2 = 9.81

LEG_NAMES: tuple[str, ...] = ("FR", "HR", "FL", "HL")
"""The paper's leg set F = {FR, HR, FL, HL}; every per-leg array uses this order."""

LEG_SIGN_X: tuple[int, ...] = (1, -1, 1, -1)
"""+1 for front legs, -1 for hind legs."""

LEG_SIGN_Y: tuple[int, ...] = (-1, -1, 1, 1)
"""+1 for left legs, -1 for right legs."""

TROT_PAIRS: tuple[tuple[int, int], tuple[int, int]] = ((0, 3), (2, 1))
"""Diagonal pairs that move in phase: (FR, HL) and (FL, HR), as indices into LEG_NAMES."""

EDF_NAMES: tuple[str, ...] = ("EDF_FR", "EDF_HR", "EDF_FL", "EDF_HL")


@dataclass(frozen=True)
class HuskyParams:
    """Husky Carbon's physical parameters. Frozen: make variants with :meth:`replace`."""

    # --- torso (HROM rigid body) ---
    body_mass_kg: float = 4.4
    """[HROM] mass of the rigid body; the HROM's legs are massless."""
    body_inertia_kgm2: tuple[float, float, float] = (0.0030709, 0.0046624, 0.0035462)
    """[HROM] diagonal inertia about the COM, body axes."""
    com_offset_m: tuple[float, float, float] = (0.021107, 0.0, -0.041523)
    """[HROM] COM position relative to the body centre."""
    hip_x_m: float = 0.19745
    """[HROM] |x| of the hip frontal joints from the body centre (hips span 0.395 m)."""
    hip_y_m: float = 0.045
    """[HROM] |y| of the hip frontal joints from the body centre (hips span 0.09 m)."""
    torso_height_m: float = 0.08
    """[estimate] height of the torso cuboid (geometry only); its lower face holds the hips."""

    # --- legs ---
    sagittal_hip_offset_m: tuple[float, float, float] = (-0.007, 0.053, 0.0)
    """[HROM] hip sagittal joint from the hip frontal joint; y is outward (mirrored per side)."""
    femur_length_m: float = 0.158
    """[HROM] hip sagittal joint to knee."""
    tibia_length_m: float = 0.333
    """[HROM] knee to foot centre (the URDF's 0.12 m tarsus linkage is folded into it)."""
    foot_radius_m: float = 0.02
    """[estimate] sphere foot radius."""
    hip_link_mass_kg: float = 0.10
    """[estimate] mass between hip frontal and hip sagittal joints (motor housing)."""
    femur_mass_kg: float = 0.12
    """[estimate] femur mass; legs are light (printed housings) so the body carries most mass."""
    tibia_mass_kg: float = 0.06
    """[estimate] tibia plus foot mass."""
    hip_frontal_range_deg: tuple[float, float] = (-3.2, 79.0)
    """[HROM] HF limits, abduction positive (the lab's range about its 90 deg offset)."""
    hip_sagittal_range_deg: tuple[float, float] = (-71.5, 49.5)
    """[HROM] HS limits."""
    knee_range_deg: tuple[float, float] = (63.5, 140.0)
    """[HROM] knee limits: the lab's [-28, 48.5] deg about its 91.48 deg offset. The knee never
    straightens, so the longest hip-to-foot distance is about 0.427 m."""
    joint_torque_limit_Nm: float = 8.5
    """[estimate] peak joint torque: the sister robot's Antigravity 4006 with a 30:1 harmonic drive."""
    joint_kp_Nm_per_rad: float = 40.0
    """[estimate] PD position gain of every joint actuator."""
    joint_kd_Nms_per_rad: float = 0.8
    """[estimate] PD damping of every joint actuator."""
    nominal_leg_length_m: float = 0.38
    """[estimate] hip-sagittal-joint to foot-centre distance while standing (lab gait: 0.3-0.5 m)."""

    # --- thrusters ---
    edf_positions_m: tuple[tuple[float, float, float], ...] = (
        (0.12, -0.07, 0.06),
        (-0.12, -0.07, 0.06),
        (0.12, 0.07, 0.06),
        (-0.12, 0.07, 0.06),
    )
    """[estimate] EDF positions on the torso top, body-centre frame, in EDF_NAMES order."""
    thrust_to_weight: float = 1.0
    """[estimate] total maximum thrust over total weight (a later Husky reached about 2)."""
    edf_time_constant_s: float = 0.04
    """[estimate] first-order spool-up lag of each EDF (tens of milliseconds)."""

    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    """Free-form notes carried into saved configs; ignored by the physics."""

    def __post_init__(self) -> None:
        for name in (
            "body_mass_kg",
            "hip_x_m",
            "hip_y_m",
            "torso_height_m",
            "femur_length_m",
            "tibia_length_m",
            "foot_radius_m",
            "joint_torque_limit_Nm",
            "joint_kp_Nm_per_rad",
            "nominal_leg_length_m",
            "thrust_to_weight",
            "edf_time_constant_s",
        ):
            check_positive(name, getattr(self, name))
        for name in ("hip_link_mass_kg", "femur_mass_kg", "tibia_mass_kg", "joint_kd_Nms_per_rad"):
            check_range(name, getattr(self, name), 0.0, None)
        for i, v in enumerate(self.body_inertia_kgm2):
            check_positive(f"body_inertia_kgm2[{i}]", v)
        for name in ("hip_frontal_range_deg", "hip_sagittal_range_deg", "knee_range_deg"):
            lo, hi = getattr(self, name)
            check_range(f"{name}[0]", lo, -180.0, 180.0)
            check_range(f"{name}[1]", hi, lo, 180.0, low_inclusive=False)
        if len(self.edf_positions_m) != 4:
            raise ValueError(f"edf_positions_m must hold 4 positions, got {len(self.edf_positions_m)}")
        check_range(
            "nominal_leg_length_m", self.nominal_leg_length_m, 0.0, self.max_leg_length_m,
            low_inclusive=False,
        )

    # --- derived quantities ---
    @property
    def leg_mass_kg(self) -> float:
        """Mass of one MuJoCo leg."""
        return self.hip_link_mass_kg + self.femur_mass_kg + self.tibia_mass_kg

    @property
    def total_mass_kg(self) -> float:
        """Mass of the whole MuJoCo robot (body plus four legs)."""
        return self.body_mass_kg + 4.0 * self.leg_mass_kg

    @property
    def hrom_mass_kg(self) -> float:
        """Mass of the HROM's rigid body: the whole robot, legs lumped in, so that the HROM's
        statics match the MuJoCo robot it plans for."""
        return self.total_mass_kg

    @property
    def weight_N(self) -> float:
        return self.total_mass_kg * GRAVITY_MPS2

    @property
    def max_thrust_per_edf_N(self) -> float:
        """Largest thrust-vector norm one EDF produces."""
        return self.thrust_to_weight * self.weight_N / 4.0

    @property
    def max_total_thrust_N(self) -> float:
        return 4.0 * self.max_thrust_per_edf_N

    @property
    def max_leg_length_m(self) -> float:
        """Longest hip-sagittal-joint to foot distance the knee limit allows."""
        a, b = self.femur_length_m, self.tibia_length_m
        k = math.radians(self.knee_range_deg[0])
        return math.sqrt(a * a + b * b + 2.0 * a * b * math.cos(k))

    @property
    def min_leg_length_m(self) -> float:
        """Shortest hip-sagittal-joint to foot distance the knee limit allows."""
        a, b = self.femur_length_m, self.tibia_length_m
        k = math.radians(self.knee_range_deg[1])
        return math.sqrt(a * a + b * b + 2.0 * a * b * math.cos(k))

    def hip_positions_m(self) -> np.ndarray:
        """Hip frontal joint positions in the body-centre frame, shape (4, 3), LEG_NAMES order."""
        return np.array(
            [[sx * self.hip_x_m, sy * self.hip_y_m, 0.0] for sx, sy in zip(LEG_SIGN_X, LEG_SIGN_Y, strict=True)]
        )

    def sagittal_hip_positions_m(self) -> np.ndarray:
        """Hip sagittal joint positions (HF at zero) in the body-centre frame, shape (4, 3)."""
        ox, oy, oz = self.sagittal_hip_offset_m
        return self.hip_positions_m() + np.array([[ox, sy * oy, oz] for sy in LEG_SIGN_Y])

    def hip_positions_from_com_m(self) -> np.ndarray:
        """Hip frontal joint positions relative to the COM, body axes, shape (4, 3)."""
        return self.hip_positions_m() - np.asarray(self.com_offset_m)

    def edf_positions_from_com_m(self) -> np.ndarray:
        """EDF positions relative to the COM, body axes, shape (4, 3)."""
        return np.asarray(self.edf_positions_m, dtype=float) - np.asarray(self.com_offset_m)

    def replace(self, **changes: Any) -> HuskyParams:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form, for saving beside results."""
        d = dataclasses.asdict(self)
        d["derived"] = {
            "total_mass_kg": self.total_mass_kg,
            "max_thrust_per_edf_N": self.max_thrust_per_edf_N,
            "max_leg_length_m": self.max_leg_length_m,
        }
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> HuskyParams:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        d = {k: v for k, v in d.items() if k != "derived"}
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown HuskyParams fields {sorted(unknown)}; allowed: {sorted(names)}")
        conv: dict[str, Any] = {}
        for k, v in d.items():
            if isinstance(v, list):
                v = tuple(tuple(x) if isinstance(x, list) else x for x in v)
            conv[k] = v
        return cls(**conv)
