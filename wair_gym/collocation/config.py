"""Configuration of the collocation scenario and solver (one frozen dataclass, saved as JSON)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from wair_gym.collocation.body import BODIES
from wair_gym.core.params import HuskyParams
from wair_gym.core.quantities import mu_rule, slope_deg_rule
from wair_gym.core.terrain import RampConfig, YawedRamp
from wair_gym.core.validation import check_choice, check_range
from wair_gym.gait.schedule import TrotConfig

# Extra incline and flat ground beyond what the body travels, so the leading feet always land on
# the ramp's own surfaces (the hips reach about 0.25 m ahead of the body centre).
_RAMP_MARGIN_M = 1.5


@dataclass(frozen=True)
class CollocationConfig:
    """The paper's WAIR scenario and the optimiser's settings. Defaults are the headline run:
    30 deg, mu 0.35, 2 s of trotting on the flat then 1.5 m along the slope in 4 s.

    Cost (all terms integrated over the horizon with Simpson's rule):

        J = int 1/2 w_force |f_t|^2 + 1/2 w_moment m_t^2
              + 1/2 w_track_pos |p_com - p_ref|^2 + 1/2 w_track_pitch (pitch - pitch_ref)^2
              + 1/2 w_track_vel |v - v_ref|^2 + 1/2 w_grf_rate (d s / dt)^2
              + 1/2 w_thrust_rate |d u_e / dt|^2  dt

    with s the internal force between the two stance feet (half their GRF difference along the
    line joining them; with other than two feet in stance the GRF rates themselves).
    """

    # --- scenario ---
    body: str = "sagittal"
    """HROM form: "sagittal" (the paper's results: x, z, pitch and the wrench f_x, f_z, m_y) or
    "3d" (x, y, z, roll, pitch, yaw, the 6-D wrench and 3-D GRFs in their cones)."""
    slope_deg: float = 30.0
    """Incline angle, degrees, in [0, 80]."""
    mu: float = 0.35
    """Ground friction coefficient (flat and incline), in (0, 2]."""
    ramp_yaw_deg: float = 0.0
    """Angle of the ramp's fall line from the walking direction, degrees, in [-45, 45] (positive:
    uphill to the left); not 0 only with body "3d", the form that has a cross-slope to plan for."""
    flat_duration_s: float = 2.0
    """Trotting time on the flat before the body centre reaches the foot of the incline, s."""
    slope_duration_s: float = 4.0
    """Trotting time on the incline, s."""
    slope_distance_m: float = 1.5
    """Body travel along the incline during ``slope_duration_s``, m (sets the constant speed)."""
    f_min_N: float = 5.0
    """Smallest admissible normal force of every stance foot, N."""
    lateral_foothold_range_m: float = 0.0
    """Body "3d": how far across the walk each stance may move its foot from the planned
    foothold (frontal-plane foot placement by the hip frontal joints), m, in [0, 0.1]; 0 keeps
    the gait's footholds."""
    thrust_to_weight: float | None = None
    """Total EDF thrust over weight; None keeps ``HuskyParams.thrust_to_weight``."""
    edf_limits: bool = False
    """Plan with the four EDFs' thrusts as decision variables, each within its limit, the wrench
    the one they make (off: only the total-thrust and moment bounds, the plan as published)."""
    cycle_period_s: float = 0.5
    """Full trot cycle, s (each diagonal pair is in stance for half of it)."""
    swing_height_m: float = 0.06
    """Swing apex height, m."""
    foothold_spacing_m: float = 0.05
    """Spacing of the predefined fixed footholds along the path, m."""

    # --- cost weights ---
    w_force: float = 1.0
    """Paper's w1 on |f_t|^2, 1/(N^2 s)."""
    w_moment: float = 1.0
    """Paper's w2 on m_t^2, 1/(N^2 m^2 s)."""
    w_track_pos: float = 1.0e5
    """Soft tracking of the COM reference path, 1/(m^2 s): keeps the body near the gait's
    reference so the pinned feet stay within leg reach (1 cm costs as much as 1 N of thrust)."""
    w_track_pitch: float = 1.0e3
    """Soft tracking of the pitch reference (body parallel to the ground), 1/(rad^2 s); in 3-D of
    roll, pitch and yaw alike."""
    w_track_vel: float = 1.0e4
    """Soft tracking of the COM-velocity and pitch-rate reference, 1/((m/s)^2 s). Without it the
    optimum lunges at the foot of the incline (it gains speed while a foot still has flat-ground
    traction, then coasts up the slope on less thrust); this keeps the speed near the gait's."""
    w_grf_rate: float = 1.0e-3
    """Penalty on the rate of the internal force between the two stance feet, s/N^2. The dynamics
    leave that force free (it is not unique); the penalty picks a smooth one and so rules out
    knot-to-knot oscillation, without pulling on the motion (the net GRF is not penalised)."""
    w_foothold_shift: float = 1.0e2
    """Body "3d" with lateral_foothold_range_m > 0: penalty on the feet's displacement across
    the walk from the planned footholds, 1/(m^2 s) (3 cm for 6 s of one foot cost 0.27): the
    feet move only where it saves thrust."""
    w_thrust_rate: float = 1.0e-2
    """Small penalty on thrust-wrench rates, s/N^2: the EDFs spool up in tens of milliseconds,
    so the plan should not switch the wrench knot to knot. 0 gives the paper's pure thrust cost."""

    # --- transcription ---
    n_intervals: int = 120
    """Target number of collocation intervals over the horizon (0.05 s each by default); knots are
    also placed on every contact switch, so the count may differ by a few."""
    free_final_time: bool = False
    """Make the horizon length a decision variable (the paper's optional free t_f): the motion is
    re-timed, so the walking speed becomes an output."""
    final_time_range: tuple[float, float] = (0.8, 1.25)
    """Bounds of a free horizon length as multiples of the nominal one."""
    start_time_s: float = 0.0
    """Horizon start on the scenario clock, s (an MPC starts later horizons here)."""
    horizon_s: float | None = None
    """Horizon length, s; None runs to the end of the scenario."""
    terminal_constraint: bool = True
    """Pin the final state to the body reference (position, pitch and velocities)."""
    reach_swing_legs: bool = True
    """Keep the planned swing feet within leg reach as well (stance feet always are)."""
    hip_frontal_limits: bool = True
    """Body "3d": keep the hip frontal joint angles of the real legs within
    ``HuskyParams.hip_frontal_range_deg`` at the knots (off: those rows are unbounded)."""

    # --- solver ---
    ipopt_max_iter: int = 500
    """IPOPT iteration limit."""
    ipopt_tol: float = 1.0e-8
    """IPOPT convergence tolerance (also its constraint-violation tolerance)."""
    print_level: int = 0
    """IPOPT print level, 0 (silent) to 12; 5 prints one line per iteration."""

    def __post_init__(self) -> None:
        check_choice("body", self.body, BODIES)
        slope_deg_rule("slope_deg", self.slope_deg)
        check_range("ramp_yaw_deg", self.ramp_yaw_deg, -45.0, 45.0)
        check_range("lateral_foothold_range_m", self.lateral_foothold_range_m, 0.0, 0.1)
        if self.lateral_foothold_range_m != 0.0 and self.body != "3d":
            raise ValueError(
                f"lateral_foothold_range_m must be 0 with body {self.body!r} (got "
                f"{self.lateral_foothold_range_m:g}); frontal-plane foot placement needs body '3d'"
            )
        if self.ramp_yaw_deg != 0.0 and self.body != "3d":
            raise ValueError(
                f"ramp_yaw_deg must be 0 with body {self.body!r} (got {self.ramp_yaw_deg:g}); "
                "a yawed ramp needs body '3d'"
            )
        mu_rule("mu", self.mu)
        check_range("flat_duration_s", self.flat_duration_s, 0.0, 60.0)
        check_range("slope_duration_s", self.slope_duration_s, 0.0, 60.0, low_inclusive=False)
        check_range("slope_distance_m", self.slope_distance_m, 0.0, 20.0, low_inclusive=False)
        check_range("f_min_N", self.f_min_N, 0.0, 1000.0)
        if self.thrust_to_weight is not None:
            check_range("thrust_to_weight", self.thrust_to_weight, 0.0, 10.0, low_inclusive=False)
        check_range("cycle_period_s", self.cycle_period_s, 0.05, 10.0)
        check_range("swing_height_m", self.swing_height_m, 0.0, 0.3)
        check_range("foothold_spacing_m", self.foothold_spacing_m, 0.001, 1.0)
        check_range("w_force", self.w_force, 0.0, 1e6, low_inclusive=False)
        for name in (
            "w_moment", "w_track_pos", "w_track_pitch", "w_track_vel", "w_grf_rate",
            "w_thrust_rate", "w_foothold_shift",
        ):
            check_range(name, getattr(self, name), 0.0, 1e9)
        check_range("n_intervals", self.n_intervals, 4, 5000)
        if int(self.n_intervals) != self.n_intervals:
            raise ValueError(f"n_intervals must be an integer, got {self.n_intervals!r}")
        lo, hi = self.final_time_range
        check_range("final_time_range[0]", lo, 0.1, 1.0)
        check_range("final_time_range[1]", hi, 1.0, 10.0)
        check_range("start_time_s", self.start_time_s, 0.0, self.duration_s, high_inclusive=False)
        if self.horizon_s is not None:
            check_range(
                "horizon_s", self.horizon_s, 0.0, self.duration_s - self.start_time_s,
                low_inclusive=False,
            )
        check_range("ipopt_max_iter", self.ipopt_max_iter, 1, 100000)
        check_range("ipopt_tol", self.ipopt_tol, 0.0, 1e-2, low_inclusive=False)
        check_range("print_level", self.print_level, 0, 12)

    # --- derived ---
    @property
    def duration_s(self) -> float:
        """Whole scenario length, s."""
        return self.flat_duration_s + self.slope_duration_s

    @property
    def speed_mps(self) -> float:
        """Reference body speed along the path, m/s."""
        return self.slope_distance_m / self.slope_duration_s

    @property
    def end_time_s(self) -> float:
        """Horizon end on the scenario clock (nominal, for a free final time), s."""
        if self.horizon_s is None:
            return self.duration_s
        return self.start_time_s + self.horizon_s

    def ramp_config(self) -> RampConfig:
        """The ramp: long enough on both sides for the whole walk."""
        return RampConfig(
            slope_deg=self.slope_deg,
            mu=self.mu,
            slope_length_m=max(3.0, self.slope_distance_m + _RAMP_MARGIN_M),
            flat_length_m=max(3.0, self.speed_mps * self.flat_duration_s + _RAMP_MARGIN_M),
        )

    def ground(self) -> YawedRamp:
        """The ground the body walks on: :meth:`ramp_config` turned by ``ramp_yaw_deg``."""
        return YawedRamp(self.ramp_config(), self.ramp_yaw_deg)

    def trot_config(self) -> TrotConfig:
        """The gait: the body centre reaches the foot of the incline after ``flat_duration_s``."""
        return TrotConfig(
            speed_mps=self.speed_mps,
            start_path_length_m=-self.speed_mps * self.flat_duration_s,
            cycle_period_s=self.cycle_period_s,
            swing_height_m=self.swing_height_m,
            foothold_spacing_m=self.foothold_spacing_m,
            duration_s=self.duration_s,
        )

    def husky_params(self, base: HuskyParams | None = None) -> HuskyParams:
        """``base`` (default HuskyParams()) with this config's thrust-to-weight, if set."""
        p = base if base is not None else HuskyParams()
        if self.thrust_to_weight is not None:
            p = p.replace(thrust_to_weight=self.thrust_to_weight)
        return p

    def replace(self, **changes: Any) -> CollocationConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["final_time_range"] = list(self.final_time_range)
        if self.hip_frontal_limits:
            # Recorded only off its default, so the settings hashes of the plans made before
            # the field existed (the same problems) stay as they were.
            del d["hip_frontal_limits"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CollocationConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(
                f"unknown CollocationConfig fields {sorted(unknown)}; allowed: {sorted(names)}"
            )
        conv = dict(d)
        if "final_time_range" in conv:
            conv["final_time_range"] = tuple(conv["final_time_range"])
        return cls(**conv)
