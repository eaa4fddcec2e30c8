"""Analytic forward and inverse kinematics of Husky Carbon's 3-joint legs.

Each leg is a chain hip frontal (HF, about body x, mirrored so positive is abduction), hip sagittal
(HS, about body y, at ``sagittal_hip_offset_m`` from HF with y outward) and knee (K, about y,
``femur_length_m`` below HS); the foot centre is ``tibia_length_m`` below the knee. All angles are
zero with the leg straight down (see the conventions in :mod:`wair_gym.params`). Positions are foot
centres in the body-centre frame, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wair_gym._validation import check_range
from wair_gym.params import LEG_NAMES, LEG_SIGN_Y, HuskyParams
from wair_gym.rotations import rot_x, rot_y


@dataclass(frozen=True)
class IKSolution:
    """Joint angles for one foot target."""

    angles_rad: np.ndarray
    """(3,) HF, HS, K. When the target is unreachable: the nearest admissible angles."""
    reachable: bool
    """False if the target lies outside the workspace or needs angles beyond the joint limits."""
    reason: str
    """Why the target is unreachable ('' when reachable)."""


class LegKinematics:
    """Forward and inverse kinematics of the four legs for one parameter set."""

    def __init__(self, params: HuskyParams) -> None:
        self.params = params
        self.hip_m = params.hip_positions_m()
        ox, oy, oz = params.sagittal_hip_offset_m
        self.sign_y = np.array(LEG_SIGN_Y, dtype=float)
        self.hs_offset_m = np.array([[ox, sy * oy, oz] for sy in LEG_SIGN_Y])
        self.femur_m = params.femur_length_m
        self.tibia_m = params.tibia_length_m
        self.limits_rad = np.radians(
            np.array(
                [params.hip_frontal_range_deg, params.hip_sagittal_range_deg, params.knee_range_deg]
            )
        )
        self.min_length_m = params.min_leg_length_m
        self.max_length_m = params.max_leg_length_m
        self._hip_xyz = [tuple(float(v) for v in row) for row in self.hip_m]
        self._hs_offset_xyz = [tuple(float(v) for v in row) for row in self.hs_offset_m]
        self._sign_y = [float(v) for v in self.sign_y]
        self._limits = [tuple(float(v) for v in row) for row in self.limits_rad]

    @staticmethod
    def _check_leg(leg: int) -> int:
        if not 0 <= int(leg) < len(LEG_NAMES):
            raise ValueError(f"leg must be in [0, {len(LEG_NAMES) - 1}], got {leg!r}")
        return int(leg)

    def foot_position(self, leg: int, angles_rad: np.ndarray) -> np.ndarray:
        """Foot-centre position, body frame, for joint angles (HF, HS, K)."""
        leg = self._check_leg(leg)
        hf, hs, k = (float(a) for a in angles_rad)
        r_hf = rot_x(self.sign_y[leg] * hf)
        planar = rot_y(hs) @ (
            np.array([0.0, 0.0, -self.femur_m]) + rot_y(k) @ np.array([0.0, 0.0, -self.tibia_m])
        )
        return self.hip_m[leg] + r_hf @ (self.hs_offset_m[leg] + planar)

    def forward(self, angles_rad: np.ndarray) -> np.ndarray:
        """Foot-centre positions of all legs, (4, 3), from joint angles (4, 3)."""
        q = np.asarray(angles_rad, dtype=float).reshape(len(LEG_NAMES), 3)
        return np.array([self.foot_position(i, q[i]) for i in range(len(LEG_NAMES))])

    def inverse(self, leg: int, foot_m: np.ndarray, *, strict: bool = False) -> IKSolution:
        """Joint angles placing the foot centre of ``leg`` at ``foot_m`` (body frame).

        The knee-forward branch (K > 0) is the only one the knee limits allow. An unreachable
        target gives the nearest admissible angles with ``reachable=False``; ``strict=True`` raises
        ValueError instead.
        """
        leg = self._check_leg(leg)
        p = np.asarray(foot_m, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"foot_m must be a finite 3-vector, got {foot_m!r}")
        # Plain floats throughout: the trot calls this several times per leg and control step.
        a, b = self.femur_m, self.tibia_m
        hip = self._hip_xyz[leg]
        dx, dy, dz = float(p[0]) - hip[0], float(p[1]) - hip[1], float(p[2]) - hip[2]
        ox, oy, oz = self._hs_offset_xyz[leg]
        sign = self._sign_y[leg]
        (hf_lo, hf_hi), (hs_lo, hs_hi), (k_lo, k_hi) = self._limits
        reasons: list[str] = []

        # HF: the HS-plane (which holds the whole femur-tibia chain) must pass through the foot,
        # i.e. the foot's lateral coordinate in the HF-rotated frame equals the HS offset.
        r = math.hypot(dy, dz)
        if r <= abs(oy):
            reasons.append(f"foot within {abs(oy):.3f} m of the HF axis")
            ratio = math.copysign(1.0, oy)
        else:
            ratio = oy / r
        # Two HF angles put that plane through the foot; take one inside the joint range, and of
        # those the smaller abduction (the other folds the leg far out to the side).
        psi, spread = math.atan2(dz, dy), math.acos(ratio)
        candidates = []
        for theta_c in (psi + spread, psi - spread):
            theta_c = math.atan2(math.sin(theta_c), math.cos(theta_c))
            hf_c = sign * theta_c
            in_range = hf_lo - 1e-9 <= hf_c <= hf_hi + 1e-9
            candidates.append((not in_range, abs(hf_c), theta_c))
        theta = min(candidates)[2]
        hf = sign * theta
        if not hf_lo - 1e-9 <= hf <= hf_hi + 1e-9:
            reasons.append(f"HF {math.degrees(hf):.1f} deg outside the joint range")
            hf = min(max(hf, hf_lo), hf_hi)
            theta = sign * hf

        # The foot relative to the HS joint, in the HF-rotated frame (x and z; y is ~0).
        ct, st = math.cos(theta), math.sin(theta)
        vx = dx - ox
        vz = -st * dy + ct * dz - oz
        length = math.hypot(vx, vz)
        if not self.min_length_m - 1e-9 <= length <= self.max_length_m + 1e-9:
            reasons.append(
                f"leg length {length:.4f} m outside [{self.min_length_m:.4f}, "
                f"{self.max_length_m:.4f}] m"
            )
            clamped = min(max(length, self.min_length_m), self.max_length_m)
            if length > 0.0:
                vx, vz = vx * clamped / length, vz * clamped / length
            else:
                vx, vz = 0.0, -clamped
            length = clamped
        cos_k = (length * length - a * a - b * b) / (2.0 * a * b)
        k = math.acos(min(max(cos_k, -1.0), 1.0))
        hs = math.atan2(-vx, -vz) - math.atan2(b * math.sin(k), a + b * math.cos(k))
        hs = math.atan2(math.sin(hs), math.cos(hs))

        if not hs_lo - 1e-9 <= hs <= hs_hi + 1e-9:
            reasons.append(f"HS {math.degrees(hs):.1f} deg outside the joint range")
            hs = min(max(hs, hs_lo), hs_hi)
        if not k_lo - 1e-9 <= k <= k_hi + 1e-9:
            reasons.append(f"K {math.degrees(k):.1f} deg outside the joint range")
            k = min(max(k, k_lo), k_hi)
        reason = "; ".join(reasons)
        if strict and reason:
            raise ValueError(f"foot target {p.tolist()} of leg {LEG_NAMES[leg]} unreachable: {reason}")
        return IKSolution(np.array([hf, hs, k]), not reasons, reason)

    def inverse_all(self, feet_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """IK of all legs: joint angles (4, 3) and a reachable flag (4,) from foot targets (4, 3)."""
        f = np.asarray(feet_m, dtype=float).reshape(len(LEG_NAMES), 3)
        sols = [self.inverse(i, f[i]) for i in range(len(LEG_NAMES))]
        return np.array([s.angles_rad for s in sols]), np.array([s.reachable for s in sols])

    def standing_feet_m(self, leg_length_m: float | None = None) -> np.ndarray:
        """Foot centres (4, 3) of the symmetric standing pose: every foot straight below its hip
        sagittal joint, ``leg_length_m`` (default ``params.nominal_leg_length_m``) below it."""
        length = self.params.nominal_leg_length_m if leg_length_m is None else leg_length_m
        check_range("leg_length_m", length, self.min_length_m, self.max_length_m)
        return self.hip_m + self.hs_offset_m + np.array([0.0, 0.0, -length])

    def standing_angles_rad(self, leg_length_m: float | None = None) -> np.ndarray:
        """Joint angles (4, 3) of :meth:`standing_feet_m` (HF = 0)."""
        q, ok = self.inverse_all(self.standing_feet_m(leg_length_m))
        if not np.all(ok):
            raise ValueError(
                f"standing pose with leg_length_m={leg_length_m!r} violates the joint limits"
            )
        return q
