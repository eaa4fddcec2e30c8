"""The WAIR ramp: flat run-up, then a straight incline. One description for every model.

The MuJoCo scene builds its geometry from :class:`RampConfig`; the gait picks footholds on it; the
HROM and the collocation problem take the ground height and normal from it. The incline rises along
+x, starting at ``x = slope_start_m``; the world y axis runs across the slope.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wair_gym.core.quantities import mu_rule, slope_deg_rule
from wair_gym.core.validation import check_positive, check_range


@dataclass(frozen=True)
class RampConfig:
    """Ramp geometry and friction."""

    slope_deg: float = 30.0
    """Incline angle, in SLOPE_RANGE_DEG ([0, 80] degrees). The paper's headline is 30."""
    mu: float = 0.35
    """Coulomb friction coefficient of the ground (flat part and incline), in MU_RANGE ((0, 2]).
    Paper: 0.35."""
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
        # The same rules as every command's and config's (one rule per quantity).
        slope_deg_rule("slope_deg", self.slope_deg)
        mu_rule("mu", self.mu)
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

    @functools.cached_property
    def ground_params(self) -> np.ndarray:
        """The ground's parameter vector (:mod:`wair_gym.core.ground`): what the compiled ground
        functions read, here and (as the first entries of the gait's vector) in the step."""
        # Compiled code, imported when first needed so that importing the package stays light.
        from wair_gym.core import ground as gk

        gp = np.zeros(gk.GROUND_SIZE)
        a = self.slope_rad
        gp[gk.GP_SLOPE_X0] = self.slope_start_m
        gp[gk.GP_SLOPE_X1] = self.slope_end_x_m
        gp[gk.GP_SLOPE_RAD] = a
        gp[gk.GP_TAN] = math.tan(a)
        gp[gk.GP_SLOPE_LENGTH] = self.slope_length_m
        gp[gk.GP_SIN] = math.sin(a)
        gp[gk.GP_COS] = math.cos(a)
        # The surface: this ramp unturned (YawedRamp turns it).
        gp[gk.GP_YAW_COS], gp[gk.GP_YAW_SIN] = 1.0, 0.0
        gp[gk.GP_FALL_TAN] = gp[gk.GP_TAN]
        gp[gk.GP_FALL_RUN] = gp[gk.GP_SLOPE_X1] - gp[gk.GP_SLOPE_X0]
        gp[gk.GP_NORMAL_X], gp[gk.GP_NORMAL_Y], gp[gk.GP_NORMAL_Z] = -gp[gk.GP_SIN], 0.0, gp[gk.GP_COS]
        return gp

    def _ground(self, fn_name: str, x: float | np.ndarray, y: float | None = 0.0) -> Any:
        """A compiled ground function at world x on the walking line y = 0 (``y`` None: a
        function of x alone)."""
        return _ground_function(self.ground_params, fn_name, x, y)

    def height_m(self, x: float | np.ndarray) -> float | np.ndarray:
        """Ground height under world x (the incline's top edge continues as a plateau)."""
        h = self._ground("height_m", x)
        return float(h) if np.ndim(h) == 0 else h

    def on_incline(self, x: float | np.ndarray) -> bool | np.ndarray:
        """True where world x lies over the incline."""
        r = self._ground("on_incline", x)
        return bool(r) if np.ndim(r) == 0 else r.astype(bool)

    def normal_at(self, x: float) -> np.ndarray:
        """Unit ground normal under world x (the incline's normal from its start on)."""
        return self._ground("normal_at", float(x))

    def surface_point(self, s_m: float) -> np.ndarray:
        """World point on the ground at path length ``s_m`` from the foot of the incline (negative
        on the flat part), at y = 0."""
        return self.surface_points(np.array([float(s_m)]))[0]

    def surface_points(self, s_m: np.ndarray) -> np.ndarray:
        """(N, 3) :meth:`surface_point` of each of the N path lengths ``s_m`` (the gait's
        foothold grid takes hundreds at once)."""
        s_m = np.asarray(s_m, dtype=float)
        start = np.array([self.slope_start_m, 0.0, 0.0])
        length = self.slope_length_m
        p = start + np.minimum(s_m, length)[:, None] * self.slope_tangent
        # Past the incline, on along the plateau; before it, on the flat.
        p[:, 0] = np.where(s_m > length, p[:, 0] + (s_m - length), p[:, 0])
        flat = s_m < 0.0
        p[flat] = 0.0
        p[flat, 0] = self.slope_start_m + s_m[flat]
        return p

    def path_length_m(self, x: float) -> float:
        """Inverse of :meth:`surface_point` for a point above world x."""
        return float(self._ground("path_length_m", float(x), None))

    def distance_along_slope_m(self, point: np.ndarray) -> float:
        """Signed distance of a world point from the foot of the incline, measured along the slope
        tangent (negative before the incline)."""
        from wair_gym.core.ground import distance_along_slope_m

        p = np.asarray(point, dtype=float)
        return float(distance_along_slope_m(self.ground_params, p[0], p[2]))

    def replace(self, **changes: Any) -> RampConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _ground_function(
    gp: np.ndarray, fn_name: str, x: float | np.ndarray, y: float | np.ndarray | None
) -> Any:
    """A compiled ground function of the world point (x, y) (:mod:`wair_gym.core.ground`; ``y``
    None: of x alone), for numbers or elementwise for arrays (broadcast)."""
    from wair_gym.core import ground as gk

    fn = getattr(gk, fn_name)
    coords = (x,) if y is None else (x, y)
    if all(np.ndim(c) == 0 for c in coords):
        return fn(gp, *(float(c) for c in coords))
    arrays = np.broadcast_arrays(*(np.asarray(c, dtype=float) for c in coords))
    values = [fn(gp, *(float(c) for c in point)) for point in zip(*(a.ravel() for a in arrays), strict=True)]
    return np.array(values).reshape(arrays[0].shape)


def check_ramp_yaw(name: str, yaw_deg: float, body_mode: str) -> float:
    """``yaw_deg`` if a ramp turned by it is allowed for ``body_mode`` (in [-45, 45], and 0 for
    the sagittal body, which cannot move across the slope); else a one-line ValueError naming
    ``name``. The constructor's yaw and a reset's are checked by this one rule."""
    check_range(name, yaw_deg, -45.0, 45.0)
    if yaw_deg != 0.0 and body_mode != "3d":
        raise ValueError(
            f"{name} must be 0 with body_mode {body_mode!r} (got {yaw_deg:g}): a ramp turned "
            "from the walk needs body_mode '3d'"
        )
    return float(yaw_deg)


@dataclass(frozen=True)
class YawedRamp:
    """The ramp of ``ramp`` turned about the vertical through its foot point (slope_start_m, 0, 0)
    by ``yaw_deg``: its fall line (uphill) points ``yaw_deg`` from the walking direction +x,
    towards +y for a positive yaw, so a walk along +x climbs with a cross-slope component.

    With u = (x - slope_start_m) cos(yaw) + y sin(yaw), the horizontal distance along the fall
    line from the foot line, the ground is three planes: flat (z = 0) for u < 0, the incline
    z = u tan(a) up to u = slope_length_m cos(a), and a plateau above it. Along the walking line
    y = 0 the incline rises at the path slope atan(tan(a) cos(yaw)); across it at the cross
    slope atan(tan(a) sin(yaw)). ``yaw_deg`` 0 is ``ramp`` itself, and every method then gives
    exactly what the RampConfig gives.

    The 3-D collocation plans on it, the MuJoCo scene of a 3-D environment built with
    ``ramp_yaw_deg`` is it, and the trot walks the profile of :meth:`path_ramp` with its feet on
    the turned surface.
    """

    ramp: RampConfig
    """The ramp: slope_deg is the inclination of its fall line."""
    yaw_deg: float = 0.0
    """Angle of the fall line from the walking direction, degrees, in [-45, 45]."""

    def __post_init__(self) -> None:
        check_range("ramp_yaw_deg", self.yaw_deg, -45.0, 45.0)

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)

    @property
    def fall_tangent(self) -> np.ndarray:
        """Unit vector up the incline along its fall line, world frame."""
        a, y = self.ramp.slope_rad, self.yaw_rad
        return np.array([math.cos(a) * math.cos(y), math.cos(a) * math.sin(y), math.sin(a)])

    @property
    def slope_normal(self) -> np.ndarray:
        """Unit outward normal of the incline surface, world frame."""
        a, y = self.ramp.slope_rad, self.yaw_rad
        return np.array([-math.sin(a) * math.cos(y), -math.sin(a) * math.sin(y), math.cos(a)])

    @property
    def path_slope_deg(self) -> float:
        """Inclination of the incline along the walking direction +x."""
        return math.degrees(math.atan(math.tan(self.ramp.slope_rad) * math.cos(self.yaw_rad)))

    @property
    def cross_slope_deg(self) -> float:
        """Inclination of the incline along +y (positive: rising to the left)."""
        return math.degrees(math.atan(math.tan(self.ramp.slope_rad) * math.sin(self.yaw_rad)))

    @property
    def body_roll_rad(self) -> float:
        """Roll of a body heading along +x whose z axis is the incline normal (Z-Y-X angles:
        R_y(pitch) R_x(roll) e_z = n gives sin(roll) = sin(a) sin(yaw))."""
        return math.asin(math.sin(self.ramp.slope_rad) * math.sin(self.yaw_rad))

    def path_ramp(self) -> RampConfig:
        """The unturned ramp with the profile of this one along y = 0 (the walking line): the
        gait plans its body path and footholds on it."""
        if self.yaw_deg == 0.0:
            return self.ramp
        run_m = self.ramp.slope_length_m * math.cos(self.ramp.slope_rad) / math.cos(self.yaw_rad)
        a_path = math.radians(self.path_slope_deg)
        return self.ramp.replace(
            slope_deg=self.path_slope_deg, slope_length_m=run_m / math.cos(a_path)
        )

    @functools.cached_property
    def ground_params(self) -> np.ndarray:
        """The ground's parameter vector (:mod:`wair_gym.core.ground`): the profile of
        :meth:`path_ramp` along the walking line and this turned surface."""
        from wair_gym.core import ground as gk

        gp = self.path_ramp().ground_params.copy()
        if self.yaw_deg == 0.0:
            return gp
        a, yaw = self.ramp.slope_rad, self.yaw_rad
        gp[gk.GP_YAW_COS], gp[gk.GP_YAW_SIN] = math.cos(yaw), math.sin(yaw)
        gp[gk.GP_FALL_TAN] = math.tan(a)
        gp[gk.GP_FALL_RUN] = self.ramp.slope_length_m * math.cos(a)
        gp[gk.GP_NORMAL_X], gp[gk.GP_NORMAL_Y], gp[gk.GP_NORMAL_Z] = self.slope_normal
        return gp

    def height_m(self, x: float | np.ndarray, y: float | np.ndarray) -> float | np.ndarray:
        """Ground height under the world point (x, y)."""
        h = _ground_function(self.ground_params, "height_m", x, y)
        return float(h) if np.ndim(h) == 0 else h

    def on_incline(self, x: float, y: float) -> bool:
        """True where the world point (x, y) lies over the incline."""
        return bool(_ground_function(self.ground_params, "on_incline", float(x), float(y)))

    def normal_at(self, x: float, y: float) -> np.ndarray:
        """Unit ground normal under the world point (x, y)."""
        return _ground_function(self.ground_params, "normal_at", float(x), float(y))

    def to_dict(self) -> dict[str, Any]:
        return {"ramp": self.ramp.to_dict(), "yaw_deg": self.yaw_deg}
