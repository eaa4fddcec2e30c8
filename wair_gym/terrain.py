"""The WAIR ramp: flat run-up, then a straight incline. One description for every model.

The MuJoCo scene builds its geometry from :class:`RampConfig`; the gait picks footholds on it; the
HROM and the collocation problem take the ground height and normal from it. The incline rises along
+x, starting at ``x = slope_start_m``; the world y axis runs across the slope.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wair_gym._validation import check_positive, check_range


@dataclass(frozen=True)
class RampConfig:
    """Ramp geometry and friction."""

    slope_deg: float = 30.0
    """Incline angle, in [0, 90) degrees. The paper's headline is 30."""
    mu: float = 0.35
    """Coulomb friction coefficient of the ground (flat part and incline), > 0. Paper: 0.35."""
    slope_start_m: float = 1.0
    """World x where the incline begins."""
    slope_length_m: float = 3.0
    """Length of the incline measured along its surface, > 0 (at least 2 m leaves room for 2 m of
    travel along the slope)."""
    flat_length_m: float = 3.0
    """Length of flat ground before the incline, > 0."""
    width_m: float = 2.0
    """Width of the ramp across the slope, > 0."""

    def __post_init__(self) -> None:
        check_range("slope_deg", self.slope_deg, 0.0, 90.0, high_inclusive=False)
        check_positive("mu", self.mu)
        check_range("slope_start_m", self.slope_start_m, -100.0, 100.0)
        check_positive("slope_length_m", self.slope_length_m)
        check_positive("flat_length_m", self.flat_length_m)
        check_positive("width_m", self.width_m)

    @property
    def slope_rad(self) -> float:
        return math.radians(self.slope_deg)

    @property
    def slope_tangent(self) -> np.ndarray:
        """Unit vector up the incline, world frame."""
        a = self.slope_rad
        return np.array([math.cos(a), 0.0, math.sin(a)])

    @property
    def slope_normal(self) -> np.ndarray:
        """Unit outward normal of the incline surface, world frame."""
        a = self.slope_rad
        return np.array([-math.sin(a), 0.0, math.cos(a)])

    @property
    def slope_end_x_m(self) -> float:
        return self.slope_start_m + self.slope_length_m * math.cos(self.slope_rad)

    @property
    def flat_start_x_m(self) -> float:
        return self.slope_start_m - self.flat_length_m

    def height_m(self, x: float | np.ndarray) -> float | np.ndarray:
        """Ground height under world x (the incline's top edge continues as a plateau)."""
        if isinstance(x, float | int):  # scalar fast path: this sits in per-step loops
            xs = min(max(float(x), self.slope_start_m), self.slope_end_x_m)
            return (xs - self.slope_start_m) * math.tan(self.slope_rad)
        xa = np.clip(np.asarray(x, dtype=float), self.slope_start_m, self.slope_end_x_m)
        h = (xa - self.slope_start_m) * math.tan(self.slope_rad)
        return float(h) if np.ndim(h) == 0 else h

    def on_incline(self, x: float | np.ndarray) -> bool | np.ndarray:
        """True where world x lies over the incline."""
        xa = np.asarray(x, dtype=float)
        r = (xa >= self.slope_start_m) & (xa <= self.slope_end_x_m)
        return bool(r) if np.ndim(r) == 0 else r

    def normal_at(self, x: float) -> np.ndarray:
        """Unit ground normal under world x (the incline's normal from its start on)."""
        return self.slope_normal if self.on_incline(x) else np.array([0.0, 0.0, 1.0])

    def surface_point(self, s_m: float) -> np.ndarray:
        """World point on the ground at path length ``s_m`` from the foot of the incline (negative
        on the flat part), at y = 0."""
        if s_m < 0.0:
            return np.array([self.slope_start_m + s_m, 0.0, 0.0])
        s = min(s_m, self.slope_length_m)
        p = np.array([self.slope_start_m, 0.0, 0.0]) + s * self.slope_tangent
        if s_m > self.slope_length_m:
            p[0] += s_m - self.slope_length_m
        return p

    def path_length_m(self, x: float) -> float:
        """Inverse of :meth:`surface_point` for a point above world x."""
        if x < self.slope_start_m:
            return x - self.slope_start_m
        if x <= self.slope_end_x_m:
            return (x - self.slope_start_m) / math.cos(self.slope_rad)
        return self.slope_length_m + (x - self.slope_end_x_m)

    def distance_along_slope_m(self, point: np.ndarray) -> float:
        """Signed distance of a world point from the foot of the incline, measured along the slope
        tangent (negative before the incline)."""
        # Compiled code, imported when first needed so that importing the package stays light.
        from wair_gym.gait_kernels import along_slope_m

        p = np.asarray(point, dtype=float)
        a = self.slope_rad
        return float(along_slope_m(self.slope_start_m, math.cos(a), math.sin(a), p[0], p[2]))

    def replace(self, **changes: Any) -> RampConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)
