"""The compiled arithmetic of one :class:`~wair_gym.envs.wair_husky.WairHuskyEnv` step.

A step makes two calls: before the physics, :func:`pre_step_kernel` turns the action into EDF
commands (:func:`thrust_command_kernel`), runs the trot controller and writes its servo targets
plus residuals (:func:`leg_command_kernel`); after it, :func:`post_step_kernel` reads MuJoCo's
warnings, the foot contacts, the applied thrust, the attitude and fall checks, what the reward
terms need (:mod:`wair_gym.envs.rewards` computes them, in NumPy, for the whole batch) and the
observation. The environment class holds the arrays these kernels read and documents
what each quantity means; it hands them over as two view tables
(:class:`~wair_gym._compiled.views.ViewTable`, laid out by :func:`pre_step_views` and
:func:`post_step_views`), since about a hundred separate arguments cost more to pass than the
arithmetic done with them. Where MuJoCo's C step can be called from compiled code
(:mod:`wair_gym._compiled.mjnative`), :func:`batch_step_kernel` makes the two calls and the physics
between them in one, otherwise the environment calls ``mujoco.mj_step`` between them.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import mujoco
import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym._compiled.mjnative import (
    native_contact_geoms,
    native_contacts,
    native_efc_force,
    native_mj_step,
    native_warning_numbers,
)
from wair_gym._compiled.views import ViewTable, b1_1, f4_1, f8_1, f8_2, i4_1, i8_1, i8_2
from wair_gym.core import ground as gd
from wair_gym.envs.contacts import (
    CONTACTS_OK,
    foot_contacts_kernel,
    touching_kernel,
)
from wair_gym.gait import kernels as gk
from wair_gym.gait import trot_kernel as tk
from wair_gym.gait import trot_tables as tt
from wair_gym.model.thrusters import allocate_kernel, applied_wrench_kernel

# MuJoCo warnings that mean the simulation is no longer trustworthy (it auto-resets on BADQACC).
PHYSICS_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
PHYSICS_WARNING_IDS = np.array([int(w) for w in PHYSICS_WARNINGS], dtype=np.int64)
N_WARNINGS = int(PHYSICS_WARNING_IDS.max()) + 1
"""How many of MjData's warning counters the step reads (up to the last of PHYSICS_WARNINGS)."""

_MJ_MINVAL = 1e-15  # MuJoCo's mjMINVAL


@kernel
def body_rpy_kernel(xmat: np.ndarray, body: int) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rotations about x, y, z; Z-Y-X order) of a body's rotation matrix
    (MjData ``xmat`` row), through the unit quaternion that ``mju_mat2Quat`` makes of it."""
    m = xmat[body]
    # mju_mat2Quat: from the largest quaternion component, then normalised.
    if m[0] + m[4] + m[8] > 0.0:
        w = 0.5 * math.sqrt(1.0 + m[0] + m[4] + m[8])
        x = 0.25 * (m[7] - m[5]) / w
        y = 0.25 * (m[2] - m[6]) / w
        z = 0.25 * (m[3] - m[1]) / w
    elif m[0] > m[4] and m[0] > m[8]:
        x = 0.5 * math.sqrt(1.0 + m[0] - m[4] - m[8])
        w = 0.25 * (m[7] - m[5]) / x
        y = 0.25 * (m[1] + m[3]) / x
        z = 0.25 * (m[2] + m[6]) / x
    elif m[4] > m[8]:
        y = 0.5 * math.sqrt(1.0 - m[0] + m[4] - m[8])
        w = 0.25 * (m[2] - m[6]) / y
        x = 0.25 * (m[1] + m[3]) / y
        z = 0.25 * (m[5] + m[7]) / y
    else:
        z = 0.5 * math.sqrt(1.0 - m[0] - m[4] + m[8])
        w = 0.25 * (m[3] - m[1]) / z
        x = 0.25 * (m[2] + m[6]) / z
        y = 0.25 * (m[5] + m[7]) / z
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if norm < _MJ_MINVAL:
        w, x, y, z = 1.0, 0.0, 0.0, 0.0
    elif abs(norm - 1.0) > _MJ_MINVAL:
        inv = 1.0 / norm
        w, x, y, z = w * inv, x * inv, y * inv, z * inv
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


THRUST_OK = 0
THRUST_SATURATED = 1
THRUST_NOT_FINITE = 2
"""Status of :func:`thrust_command_kernel`."""


@kernel
def thrust_command_kernel(
    action: np.ndarray,
    n_thrust: int,
    edf_mode: bool,
    sagittal: bool,
    force_limit_N: float,
    moment_limit_Nm: float,
    max_thrust_per_edf_N: float,
    pseudo_inverse: np.ndarray,
    ctrl: np.ndarray,
    thrust_ctrl: np.ndarray,
    edf_command_fraction: np.ndarray,
) -> tuple[np.ndarray, int]:
    """Clip an action to [-1, 1] and write its EDF commands into ``ctrl`` at ``thrust_ctrl``
    ((n_edf * 3,) actuator ids) and each EDF's commanded thrust norm over its limit into
    ``edf_command_fraction`` (n_edf,); returns (clipped action, status). A non-finite action
    writes nothing and returns THRUST_NOT_FINITE."""
    n = action.shape[0]
    for i in range(n):
        if not math.isfinite(action[i]):
            return action.copy(), THRUST_NOT_FINITE
    a = np.empty(n)
    for i in range(n):
        a[i] = min(max(action[i], -1.0), 1.0)
    saturated = False
    if edf_mode:
        # Each EDF's vector, scaled by its maximum and clipped to that norm.
        n_edf = n_thrust // 3
        edf = np.empty((n_edf, 3))
        for e in range(n_edf):
            for j in range(3):
                edf[e, j] = a[3 * e + j] * max_thrust_per_edf_N
            norm = math.sqrt(edf[e, 0] * edf[e, 0] + edf[e, 1] * edf[e, 1] + edf[e, 2] * edf[e, 2])
            if norm > max_thrust_per_edf_N * (1.0 + 1e-9):
                saturated = True
            scale = min(1.0, max_thrust_per_edf_N / max(norm, 1e-12))
            for j in range(3):
                edf[e, j] = edf[e, j] * scale
    else:
        wrench = np.zeros(6)
        if sagittal:
            wrench[0] = a[0] * force_limit_N
            wrench[2] = a[1] * force_limit_N
            wrench[4] = a[2] * moment_limit_Nm
        else:
            for i in range(3):
                wrench[i] = a[i] * force_limit_N
                wrench[3 + i] = a[3 + i] * moment_limit_Nm
        edf, sat = allocate_kernel(pseudo_inverse, wrench, max_thrust_per_edf_N)
        saturated = bool(np.any(sat))
    for e in range(edf.shape[0]):
        for j in range(3):
            ctrl[thrust_ctrl[3 * e + j]] = edf[e, j]
        norm_sq = edf[e, 0] * edf[e, 0] + edf[e, 1] * edf[e, 1] + edf[e, 2] * edf[e, 2]
        edf_command_fraction[e] = math.sqrt(norm_sq) / max_thrust_per_edf_N
    return a, THRUST_SATURATED if saturated else THRUST_OK


@kernel
def leg_command_kernel(
    targets: np.ndarray,
    action: np.ndarray,
    n_thrust: int,
    residual_joints: np.ndarray,
    residual_limit_rad: float,
    ctrl: np.ndarray,
    leg_ctrl: np.ndarray,
) -> None:
    """Write the (n_legs, 3) joint targets into ``ctrl`` at ``leg_ctrl`` ((n_legs * 3,) actuator
    ids), plus the action's residuals on ``residual_joints`` ((n_legs, k) joint kinds)."""
    n_legs = targets.shape[0]
    res = np.zeros((n_legs, 3))
    k = residual_joints.shape[1]
    for leg in range(n_legs):
        for r in range(k):
            res[leg, residual_joints[leg, r]] = action[n_thrust + leg * k + r] * residual_limit_rad
    for leg in range(n_legs):
        for j in range(3):
            v = targets[leg, j]
            if k > 0:
                v = v + res[leg, j]
            ctrl[leg_ctrl[3 * leg + j]] = v


class ObsTerm(NamedTuple):
    """One entry group of the observation (see :data:`OBSERVATION`)."""

    name: str
    size: int | str
    """Entries; a string is a dimension: ``joints`` (12), ``legs`` (4), ``action`` (its size)."""
    low: float
    high: float
    unit: str
    noise_std: float
    """Standard deviation of the sensor noise at ``observation_noise_scale`` 1 (0: known
    exactly)."""
    doc: str


OBS_MAX_ANGULAR_VELOCITY_RADPS = 50.0
OBS_MAX_LINEAR_VELOCITY_MPS = 20.0
OBS_MAX_JOINT_VELOCITY_RADPS = 100.0
"""Observation bounds of the velocity entries; larger readings are clipped (a robot moving this
fast has already failed)."""

OBSERVATION: tuple[ObsTerm, ...] = (
    ObsTerm("gravity_direction", 3, -1.0, 1.0, "-", 0.02,
            "gravity direction in the body frame (unit vector; an IMU's estimate)"),
    ObsTerm("angular_velocity_radps", 3, -OBS_MAX_ANGULAR_VELOCITY_RADPS,
            OBS_MAX_ANGULAR_VELOCITY_RADPS, "rad/s", 0.05, "body angular velocity, body frame (gyro)"),
    ObsTerm("linear_velocity_mps", 3, -OBS_MAX_LINEAR_VELOCITY_MPS, OBS_MAX_LINEAR_VELOCITY_MPS,
            "m/s", 0.05, "body linear velocity, body frame (a velocity estimate)"),
    ObsTerm("joint_position_rad", "joints", -math.pi, math.pi, "rad", 0.005,
            "joint positions, HF, HS, K per leg (FR, HR, FL, HL; encoders)"),
    ObsTerm("joint_velocity_radps", "joints", -OBS_MAX_JOINT_VELOCITY_RADPS,
            OBS_MAX_JOINT_VELOCITY_RADPS, "rad/s", 0.2, "joint velocities, same order"),
    ObsTerm("gait_phase", 2, -1.0, 1.0, "-", 0.0, "gait phase as sin, cos"),
    ObsTerm("foot_contact", "legs", 0.0, 1.0, "0/1", 0.0, "foot contact flags (FR, HR, FL, HL)"),
    ObsTerm("prev_action", "action", -1.0, 1.0, "-", 0.0, "previous action"),
    ObsTerm("slope_rad", 1, 0.0, 0.5 * math.pi, "rad", 0.0, "commanded slope"),
)
"""The observation, in order: every entry's group, bounds, unit and sensor noise, declared once.
The bounds, the noise and the manual's table follow it, and :func:`observation_kernel` writes
each group at its :data:`Obs` offset."""
OBS_DIMS_FIXED = {"joints": 12, "legs": 4}
"""The observation's dimensions that every variant shares (the action's size differs)."""


def observation_layout(n_action: int) -> dict[str, slice]:
    """Where each group of :data:`OBSERVATION` sits for an action of ``n_action`` entries."""
    dims = {**OBS_DIMS_FIXED, "action": n_action}
    out, k = {}, 0
    for term in OBSERVATION:
        size = dims[term.size] if isinstance(term.size, str) else term.size
        out[term.name] = slice(k, k + size)
        k += size
    return out


def observation_bounds(n_action: int) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 bounds of every entry."""
    layout = observation_layout(n_action)
    size = max(sl.stop for sl in layout.values())
    low, high = np.empty(size, dtype=np.float32), np.empty(size, dtype=np.float32)
    for term in OBSERVATION:
        low[layout[term.name]], high[layout[term.name]] = term.low, term.high
    return low, high


def observation_noise_std(n_action: int, scale: float) -> np.ndarray:
    """Sensor-noise standard deviation of every entry at ``observation_noise_scale`` ``scale``."""
    layout = observation_layout(n_action)
    std = np.zeros(max(sl.stop for sl in layout.values()))
    for term in OBSERVATION:
        std[layout[term.name]] = scale * term.noise_std
    return std


Obs = IntEnum("Obs", [
    (name.upper(), sl.start) for name, sl in observation_layout(0).items() if name != "slope_rad"
])
"""Offset of each group before ``slope_rad`` (whose offset follows the action's size)."""


@kernel
def observation_kernel(
    xmat: np.ndarray,
    torso_body: int,
    sensordata: np.ndarray,
    gyro_adr: int,
    linvel_adr: int,
    qpos: np.ndarray,
    qvel: np.ndarray,
    leg_qpos_adr: np.ndarray,
    leg_dof_adr: np.ndarray,
    phase_rad: float,
    in_contact: np.ndarray,
    prev_action: np.ndarray,
    slope_rad: float,
    obs_low: np.ndarray,
    obs_high: np.ndarray,
) -> np.ndarray:
    """The float32 observation (:data:`OBSERVATION`), each entry clipped to the float64 copies of
    the observation space's bounds."""
    obs = np.empty(obs_low.shape[0])
    m = xmat[torso_body]
    for i in range(3):
        # Gravity direction (0, 0, -1) in body axes: the transpose of the rotation applied to it.
        obs[Obs.GRAVITY_DIRECTION + i] = -m[6 + i]
        obs[Obs.ANGULAR_VELOCITY_RADPS + i] = sensordata[gyro_adr + i]
        obs[Obs.LINEAR_VELOCITY_MPS + i] = sensordata[linvel_adr + i]
    for j in range(leg_qpos_adr.shape[0]):
        obs[Obs.JOINT_POSITION_RAD + j] = qpos[leg_qpos_adr[j]]
        obs[Obs.JOINT_VELOCITY_RADPS + j] = qvel[leg_dof_adr[j]]
    obs[Obs.GAIT_PHASE] = math.sin(phase_rad)
    obs[Obs.GAIT_PHASE + 1] = math.cos(phase_rad)
    for leg in range(in_contact.shape[0]):
        obs[Obs.FOOT_CONTACT + leg] = 1.0 if in_contact[leg] else 0.0
    for i in range(prev_action.shape[0]):
        obs[Obs.PREV_ACTION + i] = prev_action[i]
    obs[Obs.PREV_ACTION + prev_action.shape[0]] = slope_rad
    out = np.empty(obs.shape[0], dtype=np.float32)
    for i in range(obs.shape[0]):
        v = obs[i]
        if v < obs_low[i]:
            v = obs_low[i]
        if v > obs_high[i]:
            v = obs_high[i]
        out[i] = v
    return out


STEP_OK = 0
STEP_PHYSICS_ERROR = 1
STEP_BAD_CONDIM = 2
STEP_FELL = 4
STEP_SUCCESS = 8
"""Status bits of :func:`post_step_kernel`."""

STEP_CONSTANTS = np.dtype(
    [
        ("frame_skip", np.int64),  # physics steps per control step
        ("n_thrust", np.int64),  # action entries that command thrust (the rest are residuals)
        ("edf_mode", np.bool_),  # actions are per-EDF vectors, not a wrench
        ("sagittal", np.bool_),  # sagittal body (3-entry wrench)
        ("force_limit_N", np.float64),  # wrench action scale of the forces
        ("moment_limit_Nm", np.float64),  # wrench action scale of the moments
        ("max_thrust_per_edf_N", np.float64),
        ("residual_limit_rad", np.float64),  # leg residual action scale
        ("slope_rad", np.float64),  # the observation's commanded slope
        ("mu", np.float64),  # ground friction of this episode
        ("dt_s", np.float64),  # control period
        ("min_body_height_m", np.float64),  # fall and success thresholds
        ("max_tilt_rad", np.float64),
        ("success_distance_m", np.float64),
        ("torso_body", np.int64),  # model ids the step reads
        ("gyro_adr", np.int64),
        ("linvel_adr", np.int64),
    ],
    align=True,
)
"""The per-episode constants of one robot's step, by name (a record of this dtype is what the
step kernels take; the environment fills one per robot at every reset)."""


class StateArray(NamedTuple):
    """One array of a robot's step state (see :data:`ROBOT_STATE`)."""

    name: str
    """Its name: the key of the robot's ``_state``, the batch's array and the view-table row."""
    shape: tuple[int | str, ...]
    """Its shape per robot; a string is a dimension of :func:`allocate_state` (``()``: a scalar,
    stored as one entry since compiled code reads it through a view table)."""
    dtype: type
    unit: str
    kernels: frozenset[str]
    """Which compiled calls see it: ``pre`` (:func:`pre_step_kernel`), ``post``
    (:func:`post_step_kernel`) and ``rewards`` (the reward terms' :class:`StepQuantities`)."""
    doc: str


def _state(name: str, shape: tuple[int | str, ...], dtype: type, unit: str, kernels: str,
           doc: str) -> StateArray:
    return StateArray(name, shape, dtype, unit, frozenset(kernels.split()), doc)


ROBOT_STATE: tuple[StateArray, ...] = (
    _state("prev_action", ("action",), np.float32, "-", "pre post",
           "the last action, clipped to [-1, 1] (the pre-step writes it, the observation shows it)"),
    _state("thrust_wrench", (6,), np.float64, "N, N m", "pre post rewards",
           "the thrust wrench MuJoCo applies, body frame (the trot's input; the post-step "
           "updates it)"),
    _state("edf_command_fraction", ("edfs",), np.float64, "-", "pre rewards",
           "each EDF's commanded thrust norm over its limit"),
    _state("warnings_seen", ("warnings",), np.int64, "count", "post",
           "MuJoCo's counts of PHYSICS_WARNINGS at the previous step"),
    _state("in_contact", ("legs",), np.bool_, "-", "post",
           "the foot touches the ground with a positive normal force"),
    _state("normal_force_N", ("legs",), np.float64, "N", "post rewards",
           "normal force, summed over the foot's ground contacts"),
    _state("tangential_force_N", ("legs", 3), np.float64, "N", "post",
           "friction force, world frame"),
    _state("mu_eff", ("legs",), np.float64, "-", "post rewards",
           "|f_t| / f_n of every foot (0 off the ground)"),
    _state("slip_speed_mps", ("legs",), np.float64, "m/s", "post rewards",
           "tangential speed of every foot's contact point"),
    _state("grf_world_N", ("legs", 3), np.float64, "N", "post",
           "total ground reaction force on each foot, world frame"),
    _state("stance", ("legs",), np.bool_, "-", "post rewards",
           "planned stance feet that touch the ground"),
    _state("stance_plan", ("legs",), np.bool_, "-", "post rewards",
           "the gait's stance feet over the step"),
    _state("roll_rad", (), np.float64, "rad", "post rewards", "body roll after the step"),
    _state("pitch_error_rad", (), np.float64, "rad", "post rewards",
           "body pitch minus the slope-parallel reference pitch after the step"),
    _state("lateral_speed_mps", (), np.float64, "m/s", "post rewards",
           "the robot's COM velocity across the walking direction (world y)"),
    _state("yaw_rate_radps", (), np.float64, "rad/s", "post rewards",
           "the torso's angular velocity about the world vertical"),
)
"""Every array a robot's compiled step reads and writes besides MuJoCo's, declared once. The
robot's ``_state`` (:func:`allocate_state`), the batch's stacked rows
(:mod:`wair_gym.envs.batch`), the view tables' named rows (:data:`PRE_FIELDS`,
:data:`POST_FIELDS`) and the reward terms' :class:`StepQuantities` all follow it."""
STATE = {a.name: a for a in ROBOT_STATE}


def state_shape(array: StateArray, dims: dict[str, int]) -> tuple[int, ...]:
    """The stored shape of ``array`` for the dimensions ``dims`` (a scalar is one entry)."""
    try:
        shape = tuple(dims[d] if isinstance(d, str) else d for d in array.shape)
    except KeyError as exc:
        raise ValueError(f"state array {array.name} needs the dimension {exc.args[0]!r}; "
                         f"given: {sorted(dims)}") from None
    return shape or (1,)


def allocate_state(dims: dict[str, int]) -> dict[str, np.ndarray]:
    """Zeroed arrays of every :data:`ROBOT_STATE` entry, by name."""
    return {a.name: np.zeros(state_shape(a, dims), dtype=a.dtype) for a in ROBOT_STATE}


def _state_names(kernel: str) -> tuple[str, ...]:
    return tuple(a.name for a in ROBOT_STATE if kernel in a.kernels)


BATCH_QUANTITIES: tuple[str, ...] = ("distance_before_m", "distance_after_m", "fell", "mu", "dt_s")
"""What the reward terms see besides the state: the distance of the COM along the slope before
and after the step (m), whether the robot fell in it, the episode's ground friction and the
control period (s), one entry per robot."""
StepQuantities = NamedTuple(  # type: ignore[misc]
    "StepQuantities",
    [(name, np.ndarray) for name in (*BATCH_QUANTITIES, *_state_names("rewards"))],
)
StepQuantities.__doc__ = """What one control step gives the reward terms, one row per robot: the
:data:`BATCH_QUANTITIES` and the :data:`ROBOT_STATE` arrays marked ``rewards`` (a scalar as an
(n,) array)."""


# The pre-step view table: the gait, the trot's arrays and memory, the MjModel and MjData arrays
# the trot reads (TrotController.mj_views, in that order), then these.
PRE_GAIT = 0
PRE_TROT = PRE_GAIT + gk.GAIT_ARRAYS_LEN
PRE_STATE = PRE_TROT + tt.TROT_ARRAYS_LEN
PRE_MJ = PRE_STATE + tt.TROT_STATE_LEN
PRE_MJ_LEN = tt.TROT_MJ_LEN
PRE_FIELDS: tuple[str, ...] = (
    "pseudo_inverse", "ctrl", "thrust_ctrl", "residual_joints", "leg_ctrl", *_state_names("pre"),
)
"""The pre-step table's rows after the trot's MuJoCo arrays, by name: the thrust allocator's
pseudo-inverse, MjData's ctrl, the thrust actuators' ids, the joint kinds the residuals act on,
the leg actuators' ids, then the :data:`ROBOT_STATE` arrays the pre-step sees."""
Pre = IntEnum("Pre", [(name.upper(), PRE_MJ + PRE_MJ_LEN + k) for k, name in enumerate(PRE_FIELDS)])
"""Row of each of PRE_FIELDS in the pre-step table (``Pre.CTRL``)."""


def pre_step_views(
    gait: gk.GaitArrays,
    trot_arrays: tt.TrotArrays,
    trot_state: tt.TrotState,
    trot_mj_views: tt.TrotMj,
    **arrays: np.ndarray,
) -> ViewTable:
    """The view table of :func:`pre_step_kernel`: the gait's, the trot's and its memory's
    arrays, the trot's MuJoCo arrays, then ``arrays``, which must name every field of
    PRE_FIELDS (the robot's ``_state`` holds those of :data:`ROBOT_STATE`)."""
    if not isinstance(trot_mj_views, tt.TrotMj):
        raise ValueError(f"trot_mj_views must be a TrotMj, got {type(trot_mj_views).__name__}")
    if set(arrays) != set(PRE_FIELDS):
        raise ValueError(
            f"pre_step_views needs the arrays {sorted(set(PRE_FIELDS) - set(arrays))}; "
            f"unknown: {sorted(set(arrays) - set(PRE_FIELDS))}"
        )
    return ViewTable([
        *gait, *trot_arrays, *trot_state, *trot_mj_views, *(arrays[n] for n in PRE_FIELDS)
    ])


@kernel(inline=True)
def pre_step_kernel(
    pre: np.ndarray,
    action: np.ndarray,
    time_s: float,
    contact_geoms: np.ndarray,
    c: np.void,
) -> int:
    """Everything before the physics of a step: the action clipped into the table's
    ``prev_action``, its EDF commands and the trot's servo targets (plus residuals) written into
    ``ctrl``. ``pre`` is :func:`pre_step_views`'s table, ``contact_geoms`` MjData's
    ``contact.geom[:ncon]`` and ``c`` the robot's :data:`STEP_CONSTANTS` record. Returns the
    thrust status (``THRUST_*``); a non-finite action writes nothing."""
    ctrl = f8_1(pre, Pre.CTRL)
    a, status = thrust_command_kernel(
        action, c.n_thrust, c.edf_mode, c.sagittal, c.force_limit_N, c.moment_limit_Nm,
        c.max_thrust_per_edf_N, f8_2(pre, Pre.PSEUDO_INVERSE), ctrl, i8_1(pre, Pre.THRUST_CTRL),
        f8_1(pre, Pre.EDF_COMMAND_FRACTION),
    )
    if status == THRUST_NOT_FINITE:
        return status
    targets = tk.trot_targets(
        gk.gait_arrays_at(pre, PRE_GAIT), tt.trot_arrays_at(pre, PRE_TROT),
        tt.trot_state_at(pre, PRE_STATE), time_s, tt.trot_mj_at(pre, PRE_MJ), contact_geoms,
        f8_1(pre, Pre.THRUST_WRENCH),
    )
    leg_command_kernel(
        targets, a, c.n_thrust, i8_2(pre, Pre.RESIDUAL_JOINTS), c.residual_limit_rad, ctrl,
        i8_1(pre, Pre.LEG_CTRL),
    )
    prev = f4_1(pre, Pre.PREV_ACTION)
    for i in range(a.shape[0]):
        prev[i] = a[i]
    return status


# The post-step view table: the gait's arrays, then one row per name of POST_FIELDS.
POST_GAIT = 0
POST_MJ = POST_GAIT + gk.GAIT_ARRAYS_LEN
POST_MJDATA_FIELDS: tuple[str, ...] = (
    "qpos", "qvel", "cvel", "subtree_com", "geom_xpos", "actuator_force", "site_xmat",
    "site_xpos", "xipos", "xmat", "sensordata",
)
"""The MjData arrays the post-step reads: :func:`post_step_views` fetches them by these names."""
POST_MJMODEL_FIELDS: tuple[str, ...] = ("actuator_gear",)
"""The MjModel arrays, fetched by name likewise."""
POST_FIELDS: tuple[str, ...] = (
    *POST_MJDATA_FIELDS,
    *POST_MJMODEL_FIELDS,
    # Fixed per scene: per geom the leg of a foot geom (or -1), the ground and torso flags; the
    # foot geoms, geom_bodyid, body_rootid, the thrust actuators (n_edf, 3), the EDF sites, the
    # leg joints' qpos and dof addresses, the observation bounds (float64).
    "leg_of_geom", "is_ground", "is_torso", "foot_geoms", "geom_bodyid", "body_rootid",
    "thrust_actuators", "edf_sites", "leg_qpos_adr", "leg_dof_adr", "obs_low", "obs_high",
    *_state_names("post"),
)
"""Every other row of the post-step table, by name: the scene's fixed arrays, then the
:data:`ROBOT_STATE` arrays the post-step sees (the rows, the kernel's accessors and the binding
all follow it)."""
Post = IntEnum("Post", [(name.upper(), POST_MJ + k) for k, name in enumerate(POST_FIELDS)])
"""Row of each of POST_FIELDS in the post-step table (``Post.XIPOS``)."""


def post_step_views(
    gait: gk.GaitArrays, model: mujoco.MjModel, data: mujoco.MjData, **arrays: np.ndarray
) -> ViewTable:
    """The view table of :func:`post_step_kernel`: the gait's arrays, ``model``'s and ``data``'s
    arrays of POST_MJMODEL_FIELDS and POST_MJDATA_FIELDS (by name), and ``arrays``, which must
    name every other field of POST_FIELDS."""
    named = {name: getattr(data, name) for name in POST_MJDATA_FIELDS}
    named.update({name: getattr(model, name) for name in POST_MJMODEL_FIELDS})
    want = set(POST_FIELDS) - set(named)
    if set(arrays) != want:
        raise ValueError(
            f"post_step_views needs the arrays {sorted(want - set(arrays))}; "
            f"unknown: {sorted(set(arrays) - want)}"
        )
    named.update(arrays)
    return ViewTable([*gait, *(named[name] for name in POST_FIELDS)])


@kernel(inline=True)
def post_step_kernel(
    post: np.ndarray,
    warning_number: np.ndarray,
    geom1: np.ndarray,
    geom2: np.ndarray,
    efc_address: np.ndarray,
    dim: np.ndarray,
    frame: np.ndarray,
    pos: np.ndarray,
    efc_force: np.ndarray,
    time_s: float,
    distance_before_m: float,
    c: np.void,
) -> tuple[int, np.ndarray, float]:
    """Everything the environment reads after the physics of a step: (status bits,
    observation, distance along the slope after the step); the applied thrust wrench, the foot
    contacts, the stance feet, the planned stance feet and the attitude (what the reward terms
    need) are written into the table's arrays (a fresh array per output would cost more to
    return than to compute).

    ``post`` is :func:`post_step_views`'s table; then MjData's ``warning.number`` and its
    contact fields (length ``ncon``) and ``efc_force``; the step's time, the distance along the
    slope before it (RampConfig.distance_along_slope_m of the torso COM) and the robot's
    :data:`STEP_CONSTANTS` record.
    The table's warning counts (of PHYSICS_WARNING_IDS at the previous step) are updated in
    place. On a physics error (a new warning among those or a non-finite state) nothing else is
    computed or written and the observation is empty.
    """
    warnings_seen = i8_1(post, Post.WARNINGS_SEEN)
    qpos, qvel = f8_1(post, Post.QPOS), f8_1(post, Post.QVEL)
    cvel, subtree_com = f8_2(post, Post.CVEL), f8_2(post, Post.SUBTREE_COM)
    xipos, xmat = f8_2(post, Post.XIPOS), f8_2(post, Post.XMAT)
    leg_of_geom, is_ground = i8_1(post, Post.LEG_OF_GEOM), b1_1(post, Post.IS_GROUND)
    foot_geoms = i8_1(post, Post.FOOT_GEOMS)
    torso_body, dt_s, max_tilt_rad = c.torso_body, c.dt_s, c.max_tilt_rad
    gait = gk.gait_arrays_at(post, POST_GAIT)
    p = xipos[torso_body]
    distance_after_m = gd.distance_along_slope_m(gait.gp, p[0], p[2])
    status = STEP_OK
    for k in range(PHYSICS_WARNING_IDS.shape[0]):
        count = warning_number[PHYSICS_WARNING_IDS[k]]
        if count > warnings_seen[k]:
            status = STEP_PHYSICS_ERROR
        warnings_seen[k] = count
    for i in range(qpos.shape[0]):
        if not math.isfinite(qpos[i]):
            status = STEP_PHYSICS_ERROR
    for i in range(qvel.shape[0]):
        if not math.isfinite(qvel[i]):
            status = STEP_PHYSICS_ERROR
    if status != STEP_OK:
        return status, np.zeros(0, dtype=np.float32), distance_after_m
    geom_xpos = f8_2(post, Post.GEOM_XPOS)
    geom_bodyid, body_rootid = i4_1(post, Post.GEOM_BODYID), i4_1(post, Post.BODY_ROOTID)
    c_status, in_contact, normal, tangential, mu_eff, slip, grf = foot_contacts_kernel(
        geom1, geom2, efc_address, dim, frame, pos, efc_force, leg_of_geom, is_ground,
        foot_geoms, geom_bodyid, body_rootid, cvel, subtree_com, geom_xpos,
    )
    if c_status != CONTACTS_OK:
        return STEP_BAD_CONDIM, np.zeros(0, dtype=np.float32), distance_after_m
    n_legs = foot_geoms.shape[0]
    # The planned contacts over the step: the gait's schedule (the one the trot follows, and
    # TrotGait.stance) at the middle of the step.
    stance_plan = np.empty(n_legs, dtype=np.bool_)
    stance = np.empty(n_legs, dtype=np.bool_)
    for leg in range(n_legs):
        stance_plan[leg] = gk.stance_interval(gait, leg, time_s - 0.5 * dt_s)[0]
        stance[leg] = stance_plan[leg] and in_contact[leg]
    wrench = applied_wrench_kernel(
        f8_1(post, Post.ACTUATOR_FORCE), f8_2(post, Post.ACTUATOR_GEAR),
        i8_2(post, Post.THRUST_ACTUATORS), f8_2(post, Post.SITE_XMAT),
        f8_2(post, Post.SITE_XPOS), i8_1(post, Post.EDF_SITES), xipos, xmat, torso_body,
    )
    applied = f8_1(post, Post.THRUST_WRENCH)
    for k in range(6):
        applied[k] = wrench[k]
    roll, pitch, _ = body_rpy_kernel(xmat, torso_body)
    pitch_ref = gk.centre_at(gait, gk.body_path_length_m(gait.gp, time_s))[2]
    pitch_err = pitch - pitch_ref
    height = xipos[torso_body, 2] - gd.height_m(gait.gp, xipos[torso_body, 0], xipos[torso_body, 1])
    torso_touch = touching_kernel(geom1, geom2, b1_1(post, Post.IS_TORSO), is_ground)
    fell = (
        height < c.min_body_height_m
        or abs(roll) > max_tilt_rad
        or abs(pitch_err) > max_tilt_rad
        or torso_touch
    )
    if fell:
        status |= STEP_FELL
    elif distance_after_m >= c.success_distance_m:
        status |= STEP_SUCCESS
    f8_1(post, Post.ROLL_RAD)[0] = roll
    f8_1(post, Post.PITCH_ERROR_RAD)[0] = pitch_err
    # cvel is (angular, linear) velocity in world axes at the robot's COM.
    f8_1(post, Post.LATERAL_SPEED_MPS)[0] = cvel[torso_body, 4]
    f8_1(post, Post.YAW_RATE_RADPS)[0] = cvel[torso_body, 2]
    phase_rad = 2.0 * math.pi * gk.phase(gait.gp, time_s)
    obs = observation_kernel(
        xmat, torso_body, f8_1(post, Post.SENSORDATA), c.gyro_adr, c.linvel_adr, qpos, qvel,
        i4_1(post, Post.LEG_QPOS_ADR), i4_1(post, Post.LEG_DOF_ADR), phase_rad, in_contact,
        f4_1(post, Post.PREV_ACTION), c.slope_rad, f8_1(post, Post.OBS_LOW),
        f8_1(post, Post.OBS_HIGH),
    )
    stance_out, plan_out = b1_1(post, Post.STANCE), b1_1(post, Post.STANCE_PLAN)
    out_in_contact, out_normal = b1_1(post, Post.IN_CONTACT), f8_1(post, Post.NORMAL_FORCE_N)
    out_tangential, out_mu_eff = f8_2(post, Post.TANGENTIAL_FORCE_N), f8_1(post, Post.MU_EFF)
    out_slip, out_grf = f8_1(post, Post.SLIP_SPEED_MPS), f8_2(post, Post.GRF_WORLD_N)
    for leg in range(n_legs):
        stance_out[leg] = stance[leg]
        plan_out[leg] = stance_plan[leg]
        out_in_contact[leg] = in_contact[leg]
        out_normal[leg] = normal[leg]
        out_mu_eff[leg] = mu_eff[leg]
        out_slip[leg] = slip[leg]
        for i in range(3):
            out_tangential[leg, i] = tangential[leg, i]
            out_grf[leg, i] = grf[leg, i]
    return status, obs, distance_after_m


@kernel
def batch_step_kernel(
    pre: np.ndarray,
    post: np.ndarray,
    layout: np.ndarray,
    action: np.ndarray,
    time_s: np.ndarray,
    distance_m: np.ndarray,
    constants: np.ndarray,
    active: np.ndarray,
    lo: int,
    hi: int,
    thrust_status: np.ndarray,
    status: np.ndarray,
    obs: np.ndarray,
    distance_after_m: np.ndarray,
) -> None:
    """A whole step of the active robots among rows ``lo`` to ``hi - 1`` of a batch:
    :func:`pre_step_kernel`, ``frame_skip`` MuJoCo steps through the C library
    (:mod:`wair_gym._compiled.mjnative`) and :func:`post_step_kernel`. The layers are one
    function, not three, because numba optimises and generates a callee's code again inside
    every caller, so a separate whole-step layer would lengthen the first compile. The inputs
    are stacked per robot (view tables (N, rows, ROW_SIZE), layout vectors
    (N, LAYOUT_SIZE), actions (N, n), times, distances, :data:`STEP_CONSTANTS` records), the
    outputs are written into their rows (status codes, observation, distance). The
    kernel holds no lock, so threads can step disjoint row ranges of one batch at once."""
    for i in range(lo, hi):
        if not active[i]:
            continue
        c, lay = constants[i], layout[i]
        ts = pre_step_kernel(pre[i], action[i], time_s[i], native_contact_geoms(lay), c)
        thrust_status[i] = ts
        if ts == THRUST_NOT_FINITE:  # nothing was written, nothing is stepped
            status[i], distance_after_m[i] = STEP_OK, distance_m[i]
            continue
        native_mj_step(lay, c.frame_skip)
        _, geom1, geom2, efc_address, dim, frame, pos = native_contacts(lay)
        warnings = native_warning_numbers(lay, N_WARNINGS)
        status[i], o, distance_after_m[i] = post_step_kernel(
            post[i], warnings, geom1, geom2, efc_address, dim, frame, pos, native_efc_force(lay),
            time_s[i] + c.dt_s, distance_m[i], c,
        )
        if o.shape[0] == obs.shape[1]:
            obs[i, :] = o
