"""The paper's trot: contact schedule, predefined footholds, the velocity heuristic, Bezier swings
and the body reference. Shared by the MuJoCo trot controller and the collocation optimiser.

The gait is a trot: the diagonal pairs (FR, HL) and (FL, HR) alternate, each in stance for half of
``cycle_period_s``, so exactly two feet are in contact at any time (the paper's "at most two").
The pair (FR, HL) is in stance for phase in [0, 0.5).

Footholds are chosen, at touchdown, from a fixed set laid along the path every
``foothold_spacing_m`` (the paper's "predefined fixed footholds"): the one nearest to where the hip
will be at touchdown plus half the distance the body covers during stance, corrected by the body's
speed error (a Raibert-style heuristic on body velocity) and, on the incline, moved downhill so
the legs lean towards the vertical (posture manipulation, ``TrotConfig.stance_lean``). Swing feet
follow a quintic Bezier curve with zero velocity at both ends. The body reference keeps the body
parallel to the ground (pitch = -slope on the incline, since pitch is a rotation about +y and the
incline rises along +x), blended smoothly over the body length at the foot and the top of the
incline, and a little lower on the incline, where the legs lean.

Footholds and planned foot positions are ground contact points; a sphere foot's centre lies
``foot_radius_m`` above them along the ground normal.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wair_gym.core import ground as gd
from wair_gym.core.params import TROT_PAIRS, HuskyParams
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.core.validation import check_positive, check_range
from wair_gym.gait import kernels as gk


@dataclass(frozen=True)
class TrotConfig:
    """Timing and geometry of the trot. Defaults reproduce the paper's headline scenario:
    2 s of flat walking, then 1.5 m along the slope in the remaining 4 s."""

    speed_mps: float = 0.375
    """Body speed along the path (paper: 1.5 m in 4 s on the slope)."""
    start_path_length_m: float = -0.75
    """Body-centre path length at t = 0 from the foot of the incline (negative: on the flat)."""
    cycle_period_s: float = 0.5
    """Full trot cycle; each diagonal pair is in stance for half of it (lab code: 0.25 s steps)."""
    swing_height_m: float = 0.06
    """Swing apex above the straight line between footholds, along the ground normal."""
    foothold_spacing_m: float = 0.05
    """Spacing of the predefined fixed footholds along the path."""
    body_height_m: float | None = None
    """Body centre (hip plane) above the ground along its normal; None means
    ``params.nominal_leg_length_m + params.foot_radius_m``."""
    velocity_gain_s: float = 0.05
    """Foothold shift per unit of speed error (m per m/s): the velocity part of the heuristic."""
    stance_lean: float = 0.5
    """Posture on inclined ground: the footholds move downhill so that the line from a hip to its
    foothold leans from the ground normal towards the vertical by this fraction of the ground's
    inclination (0: legs perpendicular to the ground, 1: vertical legs; see
    :meth:`TrotGait.lean_shift_m`). The ground force is close to vertical (or, at the friction
    limit, at the friction angle from the normal), so legs standing perpendicular to a steep
    slope hold it on a long lever about their hips. On the incline the body rides lower, by
    the amount that keeps a leaning leg as long as a leg standing on the flat."""
    duration_s: float = 6.0
    """Length of the scenario (paper: 6 s)."""

    def __post_init__(self) -> None:
        check_range("speed_mps", self.speed_mps, 0.0, 5.0)
        check_range("start_path_length_m", self.start_path_length_m, -100.0, 100.0)
        check_range("cycle_period_s", self.cycle_period_s, 0.05, 10.0)
        check_range("swing_height_m", self.swing_height_m, 0.0, 0.3)
        check_range("foothold_spacing_m", self.foothold_spacing_m, 0.001, 1.0)
        if self.body_height_m is not None:
            check_positive("body_height_m", self.body_height_m)
        check_range("velocity_gain_s", self.velocity_gain_s, 0.0, 1.0)
        check_range("stance_lean", self.stance_lean, 0.0, 1.0)
        check_positive("duration_s", self.duration_s)

    @property
    def stance_duration_s(self) -> float:
        return 0.5 * self.cycle_period_s

    def replace(self, **changes: Any) -> TrotConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class BodyReference:
    """Reference pose and velocity of the body at one instant, world frame."""

    centre_m: np.ndarray
    """(3,) body-centre (hip plane) position."""
    com_m: np.ndarray
    """(3,) COM position: centre + R_y(pitch) @ com_offset."""
    vel_mps: np.ndarray
    """(3,) body-centre velocity."""
    com_vel_mps: np.ndarray
    """(3,) COM velocity."""
    pitch_rad: float
    """Rotation about world +y; nose-up on the incline is negative (pitch = -slope)."""
    pitch_rate_radps: float


@dataclass(frozen=True)
class GaitPlan:
    """The open-loop gait sampled at ``times_s``: contact schedule, footholds and body reference."""

    times_s: np.ndarray
    """(N,) sample times."""
    stance: np.ndarray
    """(N, 4) bool, LEG_NAMES order; exactly one diagonal pair is in stance."""
    foot_pos_m: np.ndarray
    """(N, 4, 3) planned foot contact points; stance feet sit at their foothold."""
    foot_normal: np.ndarray
    """(N, 4, 3) ground normal under each foot's current (stance) or target (swing) foothold."""
    centre_m: np.ndarray
    """(N, 3) body-centre reference."""
    com_m: np.ndarray
    """(N, 3) COM reference."""
    vel_mps: np.ndarray
    """(N, 3) body-centre reference velocity."""
    com_vel_mps: np.ndarray
    """(N, 3) COM reference velocity."""
    pitch_rad: np.ndarray
    """(N,) pitch reference (rotation about +y)."""
    pitch_rate_radps: np.ndarray
    """(N,) pitch-rate reference."""

    def to_npz_dict(self, prefix: str = "gait_") -> dict[str, np.ndarray]:
        """Arrays keyed for ``np.savez``."""
        fields = dataclasses.fields(self)
        return {prefix + f.name: np.asarray(getattr(self, f.name)) for f in fields}


def _smoothstep5(x: np.ndarray) -> np.ndarray:
    """Quintic smoothstep: 0 below 0, 1 above 1, zero first and second derivatives at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


class TrotGait:
    """The trot of the paper on a :class:`~wair_gym.core.terrain.RampConfig` ramp.

    :param params: robot parameters (hip positions, leg length, COM offset).
    :param ramp: the ramp the gait walks on. On a :class:`~wair_gym.core.terrain.YawedRamp` the
        body path and the footholds are planned on its profile along the walking line
        (``ramp.path_ramp()``, then :attr:`ramp`) and the compiled trot puts each foot on the
        turned surface where it lands (:attr:`ground`).
    :param config: timing and geometry of the trot.
    """

    def __init__(
        self,
        params: HuskyParams | None = None,
        ramp: RampConfig | YawedRamp | None = None,
        config: TrotConfig | None = None,
    ) -> None:
        self.params = params if params is not None else HuskyParams()
        if isinstance(ramp, YawedRamp):
            self.ground = ramp
        else:
            self.ground = YawedRamp(ramp if ramp is not None else RampConfig())
        self.ramp = self.ground.path_ramp()
        self.config = config if config is not None else TrotConfig()
        p = self.params
        self.body_height_m = (
            self.config.body_height_m
            if self.config.body_height_m is not None
            else p.nominal_leg_length_m + p.foot_radius_m
        )
        sag = p.sagittal_hip_positions_m()
        self._sagittal_hips = sag
        self._foot_y_m = sag[:, 1]
        self._half_span_m = float(p.hip_x_m)
        self._pair_of_leg = np.zeros(4, dtype=int)
        for k, pair in enumerate(TROT_PAIRS):
            for leg in pair:
                self._pair_of_leg[leg] = k
        # Predefined fixed footholds: path lengths on a fixed grid covering the whole ramp.
        sp = self.config.foothold_spacing_m
        lo = math.floor(-self.ramp.flat_length_m / sp)
        hi = math.ceil((self.ramp.slope_length_m + 2.0) / sp)
        self._foothold_s_m = np.arange(lo, hi + 1) * sp
        # The legs' footholds differ only in y: the ground points are computed once.
        ground = self.ramp.surface_points(self._foothold_s_m)
        self._footholds = []
        for leg in range(4):
            footholds = ground.copy()
            footholds[:, 1] = self._foot_y_m[leg]
            self._footholds.append(footholds)
        self._build_centre_path()
        gp = np.zeros(gk.GP_SIZE)
        gp[: gd.GROUND_SIZE] = self.ground.ground_params  # the ground's entries come first
        c = self.config
        gp[gk.GP_START_S] = c.start_path_length_m
        gp[gk.GP_SPEED] = c.speed_mps
        gp[gk.GP_CYCLE] = c.cycle_period_s
        gp[gk.GP_HALF] = c.stance_duration_s
        gp[gk.GP_SWING_HEIGHT] = c.swing_height_m
        gp[gk.GP_VELOCITY_GAIN] = c.velocity_gain_s
        gp[gk.GP_LEAN] = c.stance_lean
        self.arrays = gk.GaitArrays(
            gp=gp,
            sigma=self._sigma,
            centre_x=self._centre_x,
            centre_z=self._centre_z,
            incl=self._incl,
            com_offset=np.asarray(p.com_offset_m, dtype=float).copy(),
            sagittal_hips=np.ascontiguousarray(sag, dtype=float),
            pair_of_leg=self._pair_of_leg.astype(np.int64),
            foothold_s=self._foothold_s_m.astype(float),
            footholds=np.ascontiguousarray(np.array(self._footholds, dtype=float)),
        )
        """The gait as the compiled kernels of :mod:`wair_gym.gait.kernels` see it."""

    # --- contact schedule ---
    def phase(self, t_s: float) -> float:
        """Gait phase in [0, 1)."""
        return float(gk.phase(self.arrays.gp, float(t_s)))

    def stance(self, t_s: float) -> np.ndarray:
        """(4,) bool: which feet are in stance at ``t_s`` (the schedule of :meth:`stance_interval`)."""
        return np.array([self.stance_interval(leg, t_s)[0] for leg in range(4)])

    def stance_interval(self, leg: int, t_s: float) -> tuple[bool, float, float]:
        """(in_stance, start_s, end_s) of the stance or swing interval of ``leg`` containing t_s."""
        in_stance, start, end = gk.stance_interval(self.arrays, int(leg), float(t_s))
        return bool(in_stance), float(start), float(end)

    # --- body reference ---
    def body_path_length_m(self, t_s: float) -> float:
        """Reference path length of the body centre at ``t_s`` (along its own offset path)."""
        return self.config.start_path_length_m + self.config.speed_mps * t_s

    def _build_centre_path(self) -> None:
        """Tabulate the body-centre path: the curve at body_height above the ground, with its
        corners at the foot and the top of the incline rounded by a quintic blend of its direction
        over the body length, lowered on the incline where the legs lean. The body moves along
        it at constant speed."""
        a = self.ramp.slope_rad
        w = self._half_span_m
        h = self.body_height_m
        # The offset lines of a concave corner meet h * tan(a/2) before it; the rounded path keeps
        # those lines as asymptotes so that away from the corners it is exactly h above ground.
        corner_flat = -h * math.tan(0.5 * a)
        top = self.ramp.slope_length_m - 2.0 * h * math.tan(0.5 * a)
        sig = np.arange(-self.ramp.flat_length_m - 2.0, self.ramp.slope_length_m + 4.0, 1e-3)
        up = _smoothstep5((sig - corner_flat + w) / (2.0 * w))
        down = _smoothstep5((sig - corner_flat - top + w) / (2.0 * w))
        theta = a * (up - down)
        dx, dz = np.cos(theta), np.sin(theta)
        step = np.diff(sig)
        x = np.concatenate([[0.0], np.cumsum(0.5 * (dx[1:] + dx[:-1]) * step)])
        z = np.concatenate([[0.0], np.cumsum(0.5 * (dz[1:] + dz[:-1]) * step)])
        # Shift so the flat asymptote is z = h and the asymptotes meet where the offset lines do.
        i_after = int(np.searchsorted(sig, corner_flat + w + 1e-6))
        z = z - z[0] + h
        if a > 0.0:
            # Intersection of the after-corner asymptote with z = h.
            x_meet = x[i_after] - (z[i_after] - h) / math.tan(a)
        else:
            x_meet = float(np.interp(corner_flat, sig, x))
        x = x - x_meet + self.ramp.slope_start_m + corner_flat
        if a > 0.0:
            # Lower the body where the legs lean (see TrotConfig.stance_lean) so that a leg
            # leaning by stance_lean * alpha keeps the length it has standing on the flat; the
            # drop follows the same blend as the pitch.
            leg_m = h + float(self._sagittal_hips[0, 2]) - self.params.foot_radius_m
            drop = leg_m * (1.0 - math.cos(self.config.stance_lean * a)) * (theta / a)
            x = x + drop * np.sin(theta)
            z = z - drop * np.cos(theta)
            # The lowered curve is no longer parametrised by its arc length where the drop
            # changes; re-tabulate it by arc length so the body keeps a constant speed.
            seg = np.hypot(np.diff(x), np.diff(z))
            sig = sig[0] + np.concatenate([[0.0], np.cumsum(seg)])
        self._sigma = sig
        self._centre_x = x
        self._centre_z = z
        self._incl = theta

    def _centre_at(self, s_m: float) -> tuple[np.ndarray, float]:
        x, z, pitch = gk.centre_at(self.arrays, float(s_m))
        return np.array([x, 0.0, z]), pitch

    def body_reference(self, t_s: float) -> BodyReference:
        """Reference body pose and velocity at ``t_s`` (velocities by central differences)."""
        r = gk.body_reference(self.arrays, float(t_s))
        return BodyReference(
            centre_m=r[0:3],
            com_m=r[3:6],
            vel_mps=r[6:9],
            com_vel_mps=r[9:12],
            pitch_rad=float(r[12]),
            pitch_rate_radps=float(r[13]),
        )

    def ground_path_length_below_m(self, point: np.ndarray, pitch_rad: float) -> float:
        """Ground path length of the point where the body's down axis through ``point`` meets the
        ground (the footprint of a hip)."""
        return gd.ground_path_length_below_m(
            self.arrays.gp, float(point[0]), float(point[2]), float(pitch_rad)
        )

    def hip_path_length_m(self, leg: int, t_s: float) -> float:
        """Reference ground path length below a leg's hip-sagittal joint at ``t_s``."""
        return gk.hip_path_length_m(self.arrays, int(leg), float(t_s))

    # --- footholds ---
    def footholds(self, leg: int) -> np.ndarray:
        """(K, 3) the predefined fixed footholds of ``leg`` (ground contact points)."""
        return self._footholds[leg].copy()

    def select_foothold(
        self, leg: int, t_touchdown_s: float, hip_path_length_m: float, body_speed_mps: float
    ) -> np.ndarray:
        """The paper's velocity heuristic: the predefined foothold nearest to
        ``hip_path_length_m + v T_stance / 2 + k_v (v - v_ref) + lean_shift``, with v the body
        speed along the path, v_ref the reference speed at touchdown, k_v ``velocity_gain_s`` and
        lean_shift the posture term of :meth:`lean_shift_m` for the coming stance.

        :param leg: index into LEG_NAMES.
        :param t_touchdown_s: time of the coming touchdown (sets the reference speed).
        :param hip_path_length_m: path length of the hip at touchdown (measured or predicted).
        :param body_speed_mps: body speed along the path (measured in closed loop).
        """
        return gk.select_foothold(
            self.arrays, int(leg), float(t_touchdown_s), float(hip_path_length_m),
            float(body_speed_mps),
        )

    def lean_shift_m(self, leg: int, t_s: float) -> float:
        """Posture term of the foothold heuristic: the shift along the path (m; negative is
        downhill) from the footprint of ``leg``'s hip along the body's down axis to the footprint
        along the leaning line of :attr:`TrotConfig.stance_lean`, for the reference body at
        ``t_s`` (the middle of the coming stance).

        The body is parallel to the ground, so its down axis is the ground normal; the leaning
        line turns from it towards the vertical by ``stance_lean`` times the body's pitch. It
        follows the body rather than the ground under the foot so that at the foot of the
        incline, where the body is still pitching up, a leading foot is not sent further ahead
        of its hip than the hip's joint range can reach.
        """
        return gk.lean_shift_m(self.arrays, int(leg), float(t_s))

    def ground_normal_at(self, point: np.ndarray) -> np.ndarray:
        """Ground normal under a world point (of :attr:`ground`, for plain floats: the
        swing curve asks for it several times per leg and control step)."""
        return gd.normal_at(self.arrays.gp, float(point[0]), float(point[1]))

    def body_acceleration(self, t_s: float) -> tuple[np.ndarray, float]:
        """(COM acceleration (3,) in m/s^2, pitch acceleration in rad/s^2) of the reference at
        ``t_s``, by second differences (zero on the straight parts, where it moves uniformly)."""
        a = gk.body_acceleration(self.arrays, float(t_s))
        return a[:3], float(a[3])

    # --- swing ---
    def swing_point(self, p_liftoff: np.ndarray, p_target: np.ndarray, u: float) -> np.ndarray:
        """Point of the quintic Bezier swing from ``p_liftoff`` to ``p_target`` at swing fraction
        ``u`` in [0, 1]; zero velocity at both ends, apex ``swing_height_m`` above the chord along
        the mean ground normal."""
        p0 = np.asarray(p_liftoff, dtype=float).reshape(3)
        p1 = np.asarray(p_target, dtype=float).reshape(3)
        return gk.swing_point(self.arrays, p0, p1, float(u))

    # --- the open-loop plan ---
    def planned_foothold(self, leg: int, t_touchdown_s: float) -> np.ndarray:
        """The foothold the open-loop plan picks for the stance starting at ``t_touchdown_s``."""
        return self.select_foothold(
            leg, t_touchdown_s, self.hip_path_length_m(leg, t_touchdown_s), self.config.speed_mps
        )

    def planned_foot(self, leg: int, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(contact point, ground normal) of ``leg`` at ``t_s`` in the open-loop plan."""
        in_stance, start, end = self.stance_interval(leg, t_s)
        if in_stance:
            p = self.planned_foothold(leg, start)
            return p, self.ground_normal_at(p)
        half = self.config.stance_duration_s
        p_lo = self.planned_foothold(leg, start - half)
        p_td = self.planned_foothold(leg, end)
        u = (t_s - start) / (end - start)
        return self.swing_point(p_lo, p_td, u), self.ground_normal_at(p_td)

    def plan(self, times_s: np.ndarray) -> GaitPlan:
        """The open-loop gait at ``times_s``, at the reference speed."""
        ts = np.asarray(times_s, dtype=float).ravel()
        n = ts.size
        stance = np.zeros((n, 4), dtype=bool)
        foot = np.zeros((n, 4, 3))
        normal = np.zeros((n, 4, 3))
        centre = np.zeros((n, 3))
        com = np.zeros((n, 3))
        vel = np.zeros((n, 3))
        com_vel = np.zeros((n, 3))
        pitch = np.zeros(n)
        pitch_rate = np.zeros(n)
        for i, t in enumerate(ts):
            stance[i] = self.stance(t)
            for leg in range(4):
                foot[i, leg], normal[i, leg] = self.planned_foot(leg, t)
            ref = self.body_reference(t)
            centre[i], com[i], vel[i], com_vel[i] = (
                ref.centre_m, ref.com_m, ref.vel_mps, ref.com_vel_mps
            )
            pitch[i], pitch_rate[i] = ref.pitch_rad, ref.pitch_rate_radps
        return GaitPlan(ts, stance, foot, normal, centre, com, vel, com_vel, pitch, pitch_rate)
