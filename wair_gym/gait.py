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

from wair_gym._validation import check_positive, check_range
from wair_gym.params import TROT_PAIRS, HuskyParams
from wair_gym.rotations import rot_y
from wair_gym.terrain import RampConfig

_DIFF_STEP_S = 1e-4
# Lift of the middle Bezier control points that puts the curve's apex at swing_height: for
# control points (p0, p0, p0+c n, p1+c n, p1, p1) the apex height is c * 20/32.
_BEZIER_APEX_FACTOR = 32.0 / 20.0
_BINOMIAL_5 = np.array([1.0, 5.0, 10.0, 10.0, 5.0, 1.0])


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
    """The trot of the paper on a :class:`~wair_gym.terrain.RampConfig` ramp.

    :param params: robot parameters (hip positions, leg length, COM offset).
    :param ramp: the ramp the gait walks on.
    :param config: timing and geometry of the trot.
    """

    def __init__(
        self,
        params: HuskyParams | None = None,
        ramp: RampConfig | None = None,
        config: TrotConfig | None = None,
    ) -> None:
        self.params = params if params is not None else HuskyParams()
        self.ramp = ramp if ramp is not None else RampConfig()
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
        self._footholds = [
            np.array([self._ground_point(s, self._foot_y_m[leg]) for s in self._foothold_s_m])
            for leg in range(4)
        ]
        self._com_offset = np.asarray(p.com_offset_m, dtype=float)
        self._incline_x = (self.ramp.slope_start_m, self.ramp.slope_end_x_m)
        self._slope_normal = self.ramp.slope_normal
        self._up = np.array([0.0, 0.0, 1.0])
        self._build_centre_path()

    # --- contact schedule ---
    def phase(self, t_s: float) -> float:
        """Gait phase in [0, 1)."""
        return float((t_s / self.config.cycle_period_s) % 1.0)

    def stance(self, t_s: float) -> np.ndarray:
        """(4,) bool: which feet are in stance at ``t_s``."""
        first = self.phase(t_s) < 0.5
        return np.array([(self._pair_of_leg[leg] == 0) == first for leg in range(4)])

    def stance_interval(self, leg: int, t_s: float) -> tuple[bool, float, float]:
        """(in_stance, start_s, end_s) of the stance or swing interval of ``leg`` containing t_s."""
        half = self.config.stance_duration_s
        offset = 0.0 if self._pair_of_leg[leg] == 0 else half
        k = math.floor((t_s - offset) / half)
        start = offset + k * half
        in_stance = (k % 2) == 0
        return in_stance, start, start + half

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

    def _ground_point(self, s_m: float, y_m: float = 0.0) -> np.ndarray:
        p = self.ramp.surface_point(s_m)
        p[1] = y_m
        return p

    def _centre_at(self, s_m: float) -> tuple[np.ndarray, float]:
        x = float(np.interp(s_m, self._sigma, self._centre_x))
        z = float(np.interp(s_m, self._sigma, self._centre_z))
        incl = float(np.interp(s_m, self._sigma, self._incl))
        return np.array([x, 0.0, z]), -incl

    def body_reference(self, t_s: float) -> BodyReference:
        """Reference body pose and velocity at ``t_s`` (velocities by central differences)."""
        dt = _DIFF_STEP_S * 10.0
        c0, p0 = self._centre_at(self.body_path_length_m(t_s))
        cm, pm = self._centre_at(self.body_path_length_m(t_s - dt))
        cp, pp = self._centre_at(self.body_path_length_m(t_s + dt))
        com = c0 + rot_y(p0) @ self._com_offset
        com_m = cm + rot_y(pm) @ self._com_offset
        com_p = cp + rot_y(pp) @ self._com_offset
        return BodyReference(
            centre_m=c0,
            com_m=com,
            vel_mps=(cp - cm) / (2.0 * dt),
            com_vel_mps=(com_p - com_m) / (2.0 * dt),
            pitch_rad=p0,
            pitch_rate_radps=(pp - pm) / (2.0 * dt),
        )

    def ground_path_length_below_m(self, point: np.ndarray, pitch_rad: float) -> float:
        """Ground path length of the point where the body's down axis through ``point`` meets the
        ground (the footprint of a hip)."""
        down = -rot_y(pitch_rad)[:, 2]
        px, pz = float(point[0]), float(point[2])
        dx, dz = float(down[0]), float(down[2])
        r = self.ramp
        x0, xe = r.slope_start_m, r.slope_end_x_m
        m = math.tan(r.slope_rad)
        # The ground is three lines z = slope * x + offset over x-ranges; the footprint is the
        # nearest crossing of the ray p + lam * down (lam >= 0) inside its line's range.
        best = math.inf
        for slope, offset, lo, hi in (
            (0.0, 0.0, -math.inf, x0),
            (m, -m * x0, x0, xe),
            (0.0, float(r.height_m(xe)), xe, math.inf),
        ):
            den = dz - slope * dx
            if abs(den) < 1e-12:
                continue
            lam = (slope * px + offset - pz) / den
            x = px + lam * dx
            if lam >= 0.0 and lo - 1e-12 <= x <= hi + 1e-12:
                best = min(best, lam)
        if not math.isfinite(best):  # the point is under the ground: use the point itself
            return r.path_length_m(px)
        return r.path_length_m(px + best * dx)

    def hip_path_length_m(self, leg: int, t_s: float) -> float:
        """Reference ground path length below a leg's hip-sagittal joint at ``t_s``."""
        c, pitch = self._centre_at(self.body_path_length_m(t_s))
        hip = c + rot_y(pitch) @ self._sagittal_hips[leg]
        return self.ground_path_length_below_m(hip, pitch)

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
        v_ref = self._reference_speed_mps(t_touchdown_s)
        target = (
            hip_path_length_m
            + 0.5 * body_speed_mps * self.config.stance_duration_s
            + self.config.velocity_gain_s * (body_speed_mps - v_ref)
            + self.lean_shift_m(leg, t_touchdown_s + 0.5 * self.config.stance_duration_s)
        )
        k = int(np.argmin(np.abs(self._foothold_s_m - target)))
        return self._footholds[leg][k].copy()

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
        c, pitch = self._centre_at(self.body_path_length_m(t_s))
        hip = c + rot_y(pitch) @ self._sagittal_hips[leg]
        s_axis = self.ground_path_length_below_m(hip, pitch)
        s_lean = self.ground_path_length_below_m(hip, (1.0 - self.config.stance_lean) * pitch)
        return s_lean - s_axis

    def _reference_speed_mps(self, t_s: float) -> float:
        del t_s  # the reference speed is constant along the path in this gait
        return self.config.speed_mps

    def ground_normal_at(self, point: np.ndarray) -> np.ndarray:
        """Ground normal under a world point (``RampConfig.normal_at``, for plain floats: the
        swing curve asks for it several times per leg and control step)."""
        x = float(point[0])
        on_incline = self._incline_x[0] <= x <= self._incline_x[1]
        return (self._slope_normal if on_incline else self._up).copy()

    def body_acceleration(self, t_s: float) -> tuple[np.ndarray, float]:
        """(COM acceleration (3,) in m/s^2, pitch acceleration in rad/s^2) of the reference at
        ``t_s``, by second differences (zero on the straight parts, where it moves uniformly)."""
        dt = _DIFF_STEP_S * 100.0
        out = []
        for t in (t_s - dt, t_s, t_s + dt):
            c, p = self._centre_at(self.body_path_length_m(t))
            out.append((c + rot_y(p) @ self._com_offset, p))
        (c_m, p_m), (c_0, p_0), (c_p, p_p) = out
        return (c_p - 2.0 * c_0 + c_m) / (dt * dt), (p_p - 2.0 * p_0 + p_m) / (dt * dt)

    # --- swing ---
    def swing_point(self, p_liftoff: np.ndarray, p_target: np.ndarray, u: float) -> np.ndarray:
        """Point of the quintic Bezier swing from ``p_liftoff`` to ``p_target`` at swing fraction
        ``u`` in [0, 1]; zero velocity at both ends, apex ``swing_height_m`` above the chord along
        the mean ground normal."""
        u = min(max(float(u), 0.0), 1.0)
        p0 = np.asarray(p_liftoff, dtype=float)
        p1 = np.asarray(p_target, dtype=float)
        n = self.ground_normal_at(p0) + self.ground_normal_at(p1)
        n = n / np.linalg.norm(n)
        lift = _BEZIER_APEX_FACTOR * self.config.swing_height_m * n
        ctrl = np.array([p0, p0, p0 + lift, p1 + lift, p1, p1])
        k = np.arange(6)
        basis = _BINOMIAL_5 * u**k * (1.0 - u) ** (5 - k)
        return basis @ ctrl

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
