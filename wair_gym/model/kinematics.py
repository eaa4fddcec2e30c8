"""Analytic forward and inverse kinematics of Husky Carbon's 3-joint legs.

Each leg is a chain hip frontal (HF, about body x, mirrored so positive is abduction), hip sagittal
(HS, about body y, at ``sagittal_hip_offset_m`` from HF with y outward) and knee (K, about y,
``femur_length_m`` below HS); the foot centre is ``tibia_length_m`` below the knee. All angles are
zero with the leg straight down (see the conventions in :mod:`wair_gym.core.params`). Positions are foot
centres in the body-centre frame, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym.core.params import LEG_NAMES, LEG_SIGN_Y, HuskyParams
from wair_gym.core.validation import check_range

IK_NEAR_AXIS = 1
""":func:`ik_leg` flag: the foot lies within the lateral HS offset of the HF axis."""
IK_HF_RANGE = 2
""":func:`ik_leg` flag: the hip frontal angle was clamped to its joint range."""
IK_LENGTH = 4
""":func:`ik_leg` flag: the HS-to-foot distance was clamped to the leg's length range."""
IK_HS_RANGE = 8
""":func:`ik_leg` flag: the hip sagittal angle was clamped to its joint range."""
IK_K_RANGE = 16
""":func:`ik_leg` flag: the knee angle was clamped to its joint range."""

_LIMIT_TOL = 1e-9
"""Slack of the joint-range and length checks, so that targets computed from angles on a limit
(forward kinematics, the standing pose) count as reachable despite round-off."""


@kernel
def fk_leg(
    hip_m: np.ndarray,
    hs_offset_m: np.ndarray,
    sign_y: float,
    femur_m: float,
    tibia_m: float,
    angles: np.ndarray,
) -> np.ndarray:
    """Foot-centre position (3,), body frame, of one leg for joint angles (HF, HS, K)."""
    hf, hs, k = angles[0], angles[1], angles[2]
    # Femur-plus-tibia chain in the HS plane: rot_y(hs) (femur + rot_y(k) tibia), both links
    # along -z when straight.
    ux = -tibia_m * math.sin(k)
    uz = -femur_m - tibia_m * math.cos(k)
    ch, sh = math.cos(hs), math.sin(hs)
    wx = hs_offset_m[0] + (ch * ux + sh * uz)
    wy = hs_offset_m[1]
    wz = hs_offset_m[2] + (-sh * ux + ch * uz)
    # The HF rotation about x, mirrored on the two sides.
    c, s = math.cos(sign_y * hf), math.sin(sign_y * hf)
    out = np.empty(3)
    out[0] = hip_m[0] + wx
    out[1] = hip_m[1] + (c * wy - s * wz)
    out[2] = hip_m[2] + (s * wy + c * wz)
    return out


@kernel
def ik_leg_xyz(
    hip_m: np.ndarray,
    hs_offset_m: np.ndarray,
    sign_y: float,
    femur_m: float,
    tibia_m: float,
    limits_rad: np.ndarray,
    min_length_m: float,
    max_length_m: float,
    foot_x: float,
    foot_y: float,
    foot_z: float,
) -> tuple[float, float, float, int, float, float, float, float]:
    """Joint angles (HF, HS, K) placing one foot centre at (``foot_x``, ``foot_y``, ``foot_z``)
    (body frame), the knee-forward branch, clamped to the joint and length limits.

    The foot target is given as scalars and the result returned as scalars: (HF, HS, K,
    flags, then HF, leg length, HS and K before their clamping); :func:`ik_leg` packs them into
    arrays. The trot solves its bisections with this form, without allocating.
    """
    a, b = femur_m, tibia_m
    tol = _LIMIT_TOL
    dx = foot_x - hip_m[0]
    dy = foot_y - hip_m[1]
    dz = foot_z - hip_m[2]
    ox, oy, oz = hs_offset_m[0], hs_offset_m[1], hs_offset_m[2]
    hf_lo, hf_hi = limits_rad[0, 0], limits_rad[0, 1]
    hs_lo, hs_hi = limits_rad[1, 0], limits_rad[1, 1]
    k_lo, k_hi = limits_rad[2, 0], limits_rad[2, 1]
    flags = 0

    # HF: the HS-plane (which holds the whole femur-tibia chain) must pass through the foot,
    # i.e. the foot's lateral coordinate in the HF-rotated frame equals the HS offset.
    r = math.hypot(dy, dz)
    if r <= abs(oy):
        flags |= IK_NEAR_AXIS
        ratio = math.copysign(1.0, oy)
    else:
        ratio = oy / r
    # Two HF angles put that plane through the foot; take one inside the joint range, and of
    # those the smaller abduction (the other folds the leg far out to the side); ties keep the
    # first.
    psi, spread = math.atan2(dz, dy), math.acos(ratio)
    theta1 = psi + spread
    theta1 = math.atan2(math.sin(theta1), math.cos(theta1))
    hf1 = sign_y * theta1
    out1 = not (hf_lo - tol <= hf1 <= hf_hi + tol)
    theta2 = psi - spread
    theta2 = math.atan2(math.sin(theta2), math.cos(theta2))
    hf2 = sign_y * theta2
    out2 = not (hf_lo - tol <= hf2 <= hf_hi + tol)
    theta = theta1
    if out1 != out2:
        if out1:
            theta = theta2
    elif abs(hf2) != abs(hf1):
        if abs(hf2) < abs(hf1):
            theta = theta2
    elif theta2 < theta1:
        theta = theta2
    hf = sign_y * theta
    raw_hf = hf
    if not hf_lo - tol <= hf <= hf_hi + tol:
        flags |= IK_HF_RANGE
        hf = min(max(hf, hf_lo), hf_hi)
        theta = sign_y * hf

    # The foot relative to the HS joint, in the HF-rotated frame (x and z; y is ~0).
    ct, st = math.cos(theta), math.sin(theta)
    vx = dx - ox
    vz = -st * dy + ct * dz - oz
    length = math.hypot(vx, vz)
    raw_length = length
    if not min_length_m - tol <= length <= max_length_m + tol:
        flags |= IK_LENGTH
        clamped = min(max(length, min_length_m), max_length_m)
        if length > 0.0:
            vx, vz = vx * clamped / length, vz * clamped / length
        else:
            vx, vz = 0.0, -clamped
        length = clamped
    cos_k = (length * length - a * a - b * b) / (2.0 * a * b)
    k = math.acos(min(max(cos_k, -1.0), 1.0))
    hs = math.atan2(-vx, -vz) - math.atan2(b * math.sin(k), a + b * math.cos(k))
    hs = math.atan2(math.sin(hs), math.cos(hs))
    raw_hs, raw_k = hs, k

    if not hs_lo - tol <= hs <= hs_hi + tol:
        flags |= IK_HS_RANGE
        hs = min(max(hs, hs_lo), hs_hi)
    if not k_lo - tol <= k <= k_hi + tol:
        flags |= IK_K_RANGE
        k = min(max(k, k_lo), k_hi)
    return hf, hs, k, flags, raw_hf, raw_length, raw_hs, raw_k


@kernel
def ik_leg(
    hip_m: np.ndarray,
    hs_offset_m: np.ndarray,
    sign_y: float,
    femur_m: float,
    tibia_m: float,
    limits_rad: np.ndarray,
    min_length_m: float,
    max_length_m: float,
    foot_m: np.ndarray,
) -> tuple[np.ndarray, int, np.ndarray]:
    """Joint angles (HF, HS, K) placing one foot centre at ``foot_m`` (body frame), the knee-forward
    branch, clamped to the joint and length limits (:func:`ik_leg_xyz` on arrays).

    Returns ``(angles (3,), flags, diag (4,))``: ``flags`` ORs the ``IK_*`` bits of every limit
    the target violates (0: reachable), ``diag`` holds HF, the leg length, HS and K before their
    clamping, for the messages of :meth:`LegKinematics.inverse`.
    """
    hf, hs, k, flags, raw_hf, raw_length, raw_hs, raw_k = ik_leg_xyz(
        hip_m, hs_offset_m, sign_y, femur_m, tibia_m, limits_rad, min_length_m, max_length_m,
        foot_m[0], foot_m[1], foot_m[2],
    )
    angles = np.empty(3)
    angles[0] = hf
    angles[1] = hs
    angles[2] = k
    diag = np.empty(4)
    diag[0] = raw_hf
    diag[1] = raw_length
    diag[2] = raw_hs
    diag[3] = raw_k
    return angles, flags, diag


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
    """Forward and inverse kinematics of the four legs for one parameter set.

    The arithmetic is in the kernels :func:`fk_leg` and :func:`ik_leg`, which take the
    attributes set here (row ``leg`` of the per-leg ones).
    """

    def __init__(self, params: HuskyParams) -> None:
        self.params = params
        self.hip_m = params.hip_positions_m()
        ox, oy, oz = params.sagittal_hip_offset_m
        self.sign_y = np.array(LEG_SIGN_Y, dtype=float)
        self.hs_offset_m = np.array([[ox, sy * oy, oz] for sy in LEG_SIGN_Y], dtype=float)
        self.femur_m = float(params.femur_length_m)
        self.tibia_m = float(params.tibia_length_m)
        self.limits_rad = np.radians(
            np.array(
                [params.hip_frontal_range_deg, params.hip_sagittal_range_deg, params.knee_range_deg],
                dtype=float,
            )
        )
        self.min_length_m = float(params.min_leg_length_m)
        self.max_length_m = float(params.max_leg_length_m)
        # Row views and plain floats made once: the trot calls inverse several times per leg and
        # control step, and slicing or converting per call costs more than the kernel.
        self._hip_rows = tuple(self.hip_m[i] for i in range(len(LEG_NAMES)))
        self._hs_offset_rows = tuple(self.hs_offset_m[i] for i in range(len(LEG_NAMES)))
        self._sign_y = tuple(float(v) for v in self.sign_y)

    @staticmethod
    def _check_leg(leg: int) -> int:
        if not 0 <= int(leg) < len(LEG_NAMES):
            raise ValueError(f"leg must be in [0, {len(LEG_NAMES) - 1}], got {leg!r}")
        return int(leg)

    def foot_position(self, leg: int, angles_rad: np.ndarray) -> np.ndarray:
        """Foot-centre position, body frame, for joint angles (HF, HS, K)."""
        leg = self._check_leg(leg)
        q = np.asarray(angles_rad, dtype=float)
        if q.shape != (3,):
            raise ValueError(f"angles_rad must be a 3-vector, got shape {q.shape}")
        return fk_leg(
            self._hip_rows[leg], self._hs_offset_rows[leg], self._sign_y[leg], self.femur_m,
            self.tibia_m, q,
        )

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
        # Scalar checks: a fraction of the cost of np.isfinite(p).all() on a 3-vector.
        if p.shape != (3,) or not (
            math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])
        ):
            raise ValueError(f"foot_m must be a finite 3-vector, got {foot_m!r}")
        angles, flags, diag = ik_leg(
            self._hip_rows[leg], self._hs_offset_rows[leg], self._sign_y[leg], self.femur_m,
            self.tibia_m, self.limits_rad, self.min_length_m, self.max_length_m, p,
        )
        if not flags:
            return IKSolution(angles, True, "")
        reason = self._reason(leg, flags, diag)
        if strict:
            raise ValueError(f"foot target {p.tolist()} of leg {LEG_NAMES[leg]} unreachable: {reason}")
        return IKSolution(angles, False, reason)

    def _reason(self, leg: int, flags: int, diag: np.ndarray) -> str:
        """The message of an unreachable target from :func:`ik_leg`'s flags and diagnostics."""
        reasons: list[str] = []
        if flags & IK_NEAR_AXIS:
            reasons.append(f"foot within {abs(float(self.hs_offset_m[leg, 1])):.3f} m of the HF axis")
        if flags & IK_HF_RANGE:
            reasons.append(f"HF {math.degrees(diag[0]):.1f} deg outside the joint range")
        if flags & IK_LENGTH:
            reasons.append(
                f"leg length {diag[1]:.4f} m outside [{self.min_length_m:.4f}, "
                f"{self.max_length_m:.4f}] m"
            )
        if flags & IK_HS_RANGE:
            reasons.append(f"HS {math.degrees(diag[2]):.1f} deg outside the joint range")
        if flags & IK_K_RANGE:
            reasons.append(f"K {math.degrees(diag[3]):.1f} deg outside the joint range")
        return "; ".join(reasons)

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
