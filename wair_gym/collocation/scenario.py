"""The numbers of one solve that come from the gait: the knot grid and the gait plan sampled on it.

The knots sit on every contact switch (:func:`build_time_grid`), so the stance pattern is constant
inside each interval; the gait plan sampled at the knots and interval midpoints gives the body
reference, the footholds, the ground normals under them and the planned foot centres
(:class:`ScenarioData`). The NLP takes all of these as parameters, so scenarios with the same
contact pattern share one built NLP (:mod:`.transcription`).

On a ramp yawed from the walk (``ramp_yaw_deg``, 3-D only) the gait plans on the ramp's profile
along the walking line and the plan is carried over to the yawed ground (:func:`_on_ground`). A
receding-horizon controller pins the feet that stand at the horizon start where they really are
(:func:`with_current_contacts`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from wair_gym.collocation.body import SAGITTAL, BodyForm
from wair_gym.core import ground as gd
from wair_gym.core.terrain import YawedRamp
from wair_gym.gait.schedule import GaitPlan, TrotGait
from wair_gym.hrom.dynamics import N_LEGS
from wair_gym.hrom.kinematics import rotation_matrix

_SWITCH_EPS_S = 1e-9


@dataclass(frozen=True)
class TimeGrid:
    """Knot times and the stance pattern of every interval."""

    times_s: np.ndarray
    """(N + 1,) knot times on the scenario clock."""
    interval_stance: np.ndarray
    """(N, 4) bool: feet in stance over each interval (constant inside an interval)."""

    @property
    def n_intervals(self) -> int:
        return int(self.interval_stance.shape[0])

    @property
    def h_s(self) -> np.ndarray:
        return np.diff(self.times_s)

    @property
    def mid_times_s(self) -> np.ndarray:
        return 0.5 * (self.times_s[1:] + self.times_s[:-1])


def contact_switch_times(gait: TrotGait, t0_s: float, t1_s: float) -> np.ndarray:
    """Times strictly inside (t0, t1) where any foot touches down or lifts off."""
    switches: set[float] = set()
    for leg in range(N_LEGS):
        t = t0_s
        while True:
            _, _, end = gait.stance_interval(leg, t)
            if end >= t1_s - _SWITCH_EPS_S:
                break
            if end > t0_s + _SWITCH_EPS_S:
                switches.add(round(end, 12))
            t = end + 1e-7
    return np.array(sorted(switches))


def build_time_grid(gait: TrotGait, t0_s: float, t1_s: float, n_intervals: int) -> TimeGrid:
    """Knots on every contact switch, and each contact phase split into equal intervals so that the
    whole horizon has about ``n_intervals`` of them."""
    breaks = np.concatenate([[t0_s], contact_switch_times(gait, t0_s, t1_s), [t1_s]])
    total = t1_s - t0_s
    times: list[float] = [t0_s]
    stance: list[np.ndarray] = []
    for a, b in itertools.pairwise(breaks):
        n = max(1, round(n_intervals * (b - a) / total))
        pattern = gait.stance(0.5 * (a + b))
        # The schedule must not change inside a phase: check a few interior points.
        for frac in (0.05, 0.95):
            if not np.array_equal(gait.stance(a + frac * (b - a)), pattern):
                raise RuntimeError("contact schedule changes inside a phase; switch search failed")
        for i in range(1, n + 1):
            times.append(a + (b - a) * i / n)
            stance.append(pattern.copy())
    return TimeGrid(np.array(times), np.array(stance, dtype=bool))


@dataclass(frozen=True)
class ScenarioData:
    """Numbers of one solve: grid, references and footholds (all from the gait plan)."""

    grid: TimeGrid
    plan_knots: GaitPlan
    """Gait plan at the knot times."""
    plan_mids: GaitPlan
    """Gait plan at the interval midpoints."""
    ref_knots: np.ndarray
    """(N + 1, nx) body reference as COM state of the body form."""
    ref_mids: np.ndarray
    """(N, nx)."""
    contact_m: np.ndarray
    """(N, 4, 3) contact point of each foot over each interval (stance: its foothold)."""
    normal: np.ndarray
    """(N, 4, 3) ground normal under each foot's foothold over each interval."""
    foot_centre_knots_m: np.ndarray
    """(N + 1, 4, 3) planned foot-centre positions at the knots (for reach)."""
    foot_centre_mids_m: np.ndarray
    """(N, 4, 3)."""


def _on_ground(
    plan: GaitPlan, ground: YawedRamp, gait: TrotGait
) -> tuple[GaitPlan, np.ndarray, np.ndarray]:
    """A plan made on ``ground.path_ramp()`` carried over to the yawed ground, with the roll
    reference (and its rate) that keeps the body parallel to it.

    The feet keep their planned x and y and are lifted by the cross-slope height there (stance
    feet then stand on the yawed surface); normals are the yawed ground's. Each foothold also moves
    across the walk, by the body height times tan(roll) of the roll reference in the middle of its
    stance, to about where the rolled body's down axis through the hip meets the ground: hanging
    plumb from a rolled body the uphill legs would need some 10 deg of hip adduction, beyond the
    hip frontal joint's 3.2 deg.

    The body centre path on y = 0 has the same profile on both grounds; roll follows the pitch
    reference's blend between flat and incline, and the COM reference is the centre plus the
    rolled COM offset.
    """
    n = plan.times_s.size
    if ground.yaw_deg == 0.0:
        return plan, np.zeros(n), np.zeros(n)
    gp = ground.ground_params
    feet = plan.foot_pos_m.copy()
    normals = np.zeros_like(feet)
    pitch_full = -math.radians(ground.path_slope_deg)
    half = gait.config.stance_duration_s
    for i, t in enumerate(plan.times_s):
        for leg in range(N_LEGS):
            # The stance this foot stands in, or (swinging) the one it lands in.
            in_stance, start, end = gait.stance_interval(leg, float(t))
            t_mid = 0.5 * (start + end) if in_stance else end + 0.5 * half
            roll = ground.body_roll_rad * gait.body_reference(t_mid).pitch_rad / pitch_full
            x = float(feet[i, leg, 0])
            y = float(feet[i, leg, 1]) + gait.body_height_m * math.tan(roll)
            # A stance foot on the surface there, a swing foot as high above it as planned.
            feet[i, leg, 1] = y
            feet[i, leg, 2] += gd.cross_slope_lift_m(gp, x, 0.0, y)
            normals[i, leg] = ground.normal_at(x, y)
    blend = plan.pitch_rad / pitch_full if pitch_full != 0.0 else np.zeros(n)
    blend_rate = plan.pitch_rate_radps / pitch_full if pitch_full != 0.0 else np.zeros(n)
    roll = ground.body_roll_rad * blend
    roll_rate = ground.body_roll_rad * blend_rate
    off = np.asarray(gait.params.com_offset_m, float)
    com = np.zeros((n, 3))
    com_vel = np.zeros((n, 3))
    eps = 1e-6
    for i in range(n):
        com[i] = plan.centre_m[i] + rotation_matrix([roll[i], plan.pitch_rad[i], 0.0]) @ off
        ahead = rotation_matrix([roll[i] + eps * roll_rate[i],
                                 plan.pitch_rad[i] + eps * plan.pitch_rate_radps[i], 0.0])
        behind = rotation_matrix([roll[i] - eps * roll_rate[i],
                                  plan.pitch_rad[i] - eps * plan.pitch_rate_radps[i], 0.0])
        com_vel[i] = plan.vel_mps[i] + (ahead - behind) @ off / (2.0 * eps)
    moved = dataclasses.replace(
        plan, foot_pos_m=feet, foot_normal=normals, com_m=com, com_vel_mps=com_vel
    )
    return moved, roll, roll_rate


def scenario_data(
    gait: TrotGait,
    grid: TimeGrid,
    body: BodyForm = SAGITTAL,
    ground: YawedRamp | None = None,
) -> ScenarioData:
    """Sample the gait plan on the grid (made on ``ground.path_ramp()`` for a yawed ground)."""
    r = gait.params.foot_radius_m
    g = ground if ground is not None else YawedRamp(gait.ramp)
    pk, roll_k, roll_rate_k = _on_ground(gait.plan(grid.times_s), g, gait)
    pm, roll_m, roll_rate_m = _on_ground(gait.plan(grid.mid_times_s), g, gait)
    # Stance feet stay on their foothold over the whole interval, so the midpoint sample holds it.
    return ScenarioData(
        grid=grid,
        plan_knots=pk,
        plan_mids=pm,
        ref_knots=body.ref_state(pk, roll_k, roll_rate_k),
        ref_mids=body.ref_state(pm, roll_m, roll_rate_m),
        contact_m=pm.foot_pos_m.copy(),
        normal=pm.foot_normal.copy(),
        foot_centre_knots_m=pk.foot_pos_m + r * pk.foot_normal,
        foot_centre_mids_m=pm.foot_pos_m + r * pm.foot_normal,
    )


def with_current_contacts(data: ScenarioData, contacts_m: np.ndarray) -> ScenarioData:
    """``data`` with the feet that stand at the horizon start pinned where they really are.

    A receding-horizon controller starts from a measured state whose stance feet stand where the
    closed-loop trot put them, not on the open-loop plan's footholds. ``contacts_m`` (4, 3) holds
    measured contact points (NaN rows: keep the plan); each finite row replaces that leg's foothold
    over its first stance block of the horizon.
    """
    c = np.asarray(contacts_m, dtype=float)
    if c.shape != (N_LEGS, 3):
        raise ValueError(f"current contacts must have shape ({N_LEGS}, 3), got {c.shape}")
    stance = data.grid.interval_stance
    contact = data.contact_m.copy()
    knots = data.foot_centre_knots_m.copy()
    mids = data.foot_centre_mids_m.copy()
    for leg in range(N_LEGS):
        if not np.all(np.isfinite(c[leg])) or not stance[0, leg]:
            continue
        end = int(np.argmin(stance[:, leg])) if not stance[:, leg].all() else stance.shape[0]
        offset = data.foot_centre_mids_m[0, leg] - data.contact_m[0, leg]  # foot radius x normal
        contact[:end, leg] = c[leg]
        mids[:end, leg] = c[leg] + offset
        knots[: end + 1, leg] = c[leg] + offset
    return dataclasses.replace(
        data, contact_m=contact, foot_centre_knots_m=knots, foot_centre_mids_m=mids
    )
