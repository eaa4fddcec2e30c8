"""The arrays the compiled trot step reads: its settings, its memory and MuJoCo's arrays.

:class:`~wair_gym.gait.trot.TrotController` makes :class:`TrotArrays` (the model's and the legs'
numbers and the controller's settings; the float and int settings as two vectors indexed by the
``CP_*`` and ``CI_*`` constants) and :class:`TrotState` (its memory between control steps,
updated in place) once, and :class:`TrotMj` (MjModel and MjData arrays under their MuJoCo names)
once per model and data. The environment's compiled step hands all three over in one view table
(:class:`~wair_gym._compiled.views.ViewTable`): :func:`trot_arrays_at`, :func:`trot_state_at` and
:func:`trot_mj_at` read them back out of it, and the ``TROT_*_LEN`` constants count the rows each
takes. They live apart from the kernels so that every part of the step
(:mod:`~wair_gym.gait.trot_kernel` and the modules it calls) and the environment can take them
without importing the step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from wair_gym._compiled.jit import kernel
from wair_gym._compiled.views import b1_1, f8_1, f8_2, i8_1, i8_2

# cp: float parameters
CP_FOOT_R = 0
CP_MAX_TRACK = 1
CP_LAT_VGAIN = 2
CP_LAT_PGAIN = 3
CP_EARLY_FRAC = 4
CP_CONE_MARGIN = 5
CP_F_MIN = 6
CP_MOMENT_WEIGHT = 7
CP_REGULARIZATION = 8
CP_BODY_KP = 9
CP_BODY_KD = 10
CP_ATT_KP = 11
CP_ATT_KD = 12
CP_MAX_VEL_ERR = 13
CP_MU = 14
CP_COM_LEAD = 15
CP_COM_HEIGHT = 16
CP_MASS = 17
CP_FEMUR = 18
CP_TIBIA = 19
CP_MIN_LEN = 20
CP_MAX_LEN = 21
CP_GRAVITY = 22
CP_SIZE = 23
# ci: integer parameters and switches
CI_VEL_FF = 0
CI_LAT_UPDATE = 1
CI_CENTRE_ON_COM = 2
CI_PLAN_SOURCE = 3
CI_SAGITTAL = 4
CI_TORSO_BODY = 5
CI_TORSO_SITE = 6
CI_SIZE = 7


class TrotArrays(NamedTuple):
    """What the control step needs of the model, the legs and the controller's settings."""

    cp: np.ndarray
    """(CP_SIZE,) float parameters (``CP_*``)."""
    ci: np.ndarray
    """(CI_SIZE,) int parameters and switches (``CI_*``)."""
    hip_m: np.ndarray
    """(4, 3) hip-frontal joints, body frame."""
    hs_offset_m: np.ndarray
    """(4, 3) hip-sagittal joint from the hip-frontal joint."""
    sign_y: np.ndarray
    """(4,) side of each leg."""
    limits_rad: np.ndarray
    """(3, 2) joint ranges HF, HS, K."""
    sagittal_hips_m: np.ndarray
    """(4, 3) hip-sagittal joints, body frame."""
    leg_qpos_adr: np.ndarray
    """(4, 3) int."""
    leg_dof_adr: np.ndarray
    """(4, 3) int."""
    leg_joints: np.ndarray
    """(4, 3) int joint ids."""
    foot_sites: np.ndarray
    """(4,) int."""
    foot_site_body: np.ndarray
    """(4,) int body of each foot site (the shank)."""
    subtree_bodies: np.ndarray
    """(B,) int bodies of the robot."""
    body_rootid: np.ndarray
    """(nbody,) int."""
    body_parentid: np.ndarray
    """(nbody,) int."""
    body_dofadr: np.ndarray
    """(nbody,) int."""
    body_dofnum: np.ndarray
    """(nbody,) int."""
    leg_of_geom: np.ndarray
    """(ngeom,) int leg of a foot geom, -1 for other geoms."""
    is_ground: np.ndarray
    """(ngeom,) bool."""
    kp: np.ndarray
    """(4, 3) servo stiffness."""
    kd_over_kp: np.ndarray
    """(4, 3) servo damping over stiffness (s)."""
    ctrl_lo: np.ndarray
    """(4, 3) servo target range."""
    ctrl_hi: np.ndarray
    """(4, 3)"""


class TrotState(NamedTuple):
    """The controller's memory between control steps (arrays updated in place)."""

    in_stance: np.ndarray
    """(4,) bool: the leg was in stance at the last call."""
    interval_start_s: np.ndarray
    """(4,) start of the schedule interval of the last call."""
    anchor_m: np.ndarray
    """(4, 3) where each stance foot is held (ground point)."""
    liftoff_m: np.ndarray
    """(4, 3) where each swing started (ground point)."""
    target_m: np.ndarray
    """(4, 3) foothold of each swing (ground point)."""
    reachable: np.ndarray
    """(4,) bool: the last target of each leg was reachable."""
    early_touchdown: np.ndarray
    """(4,) bool: the swing foot landed early and is held where it landed."""
    last_forces_N: np.ndarray
    """(4, 3) stance forces asked for at the last call (world)."""
    last_call_s: np.ndarray
    """(1,) time of the last call."""


class TrotMj(NamedTuple):
    """The MjModel and MjData arrays the control step reads, each under its MuJoCo name
    (:meth:`TrotController.mj_views` fetches them by these names: ``body_mass`` from the model,
    whose torso mass domain randomisation rescales, the rest from the data)."""

    xpos: np.ndarray
    xmat: np.ndarray
    xipos: np.ndarray
    cvel: np.ndarray
    cdof: np.ndarray
    subtree_com: np.ndarray
    cinert: np.ndarray
    body_mass: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qfrc_bias: np.ndarray
    site_xpos: np.ndarray
    xaxis: np.ndarray
    xanchor: np.ndarray


TROT_MJMODEL_FIELDS: tuple[str, ...] = ("body_mass",)
"""The fields of :class:`TrotMj` that are MjModel's (the others are MjData's)."""

TROT_ARRAYS_LEN = len(TrotArrays._fields)
TROT_STATE_LEN = len(TrotState._fields)
TROT_MJ_LEN = len(TrotMj._fields)


@kernel
def trot_arrays_at(t: np.ndarray, i: int) -> TrotArrays:
    """The :class:`TrotArrays` whose fields are rows ``i``... of view table ``t``, in order."""
    return TrotArrays(
        f8_1(t, i), i8_1(t, i + 1), f8_2(t, i + 2), f8_2(t, i + 3), f8_1(t, i + 4),
        f8_2(t, i + 5), f8_2(t, i + 6), i8_2(t, i + 7), i8_2(t, i + 8), i8_2(t, i + 9),
        i8_1(t, i + 10), i8_1(t, i + 11), i8_1(t, i + 12), i8_1(t, i + 13), i8_1(t, i + 14),
        i8_1(t, i + 15), i8_1(t, i + 16), i8_1(t, i + 17), b1_1(t, i + 18), f8_2(t, i + 19),
        f8_2(t, i + 20), f8_2(t, i + 21), f8_2(t, i + 22),
    )


@kernel
def trot_state_at(t: np.ndarray, i: int) -> TrotState:
    """The :class:`TrotState` whose fields are rows ``i``... of view table ``t``, in order."""
    return TrotState(
        b1_1(t, i), f8_1(t, i + 1), f8_2(t, i + 2), f8_2(t, i + 3), f8_2(t, i + 4),
        b1_1(t, i + 5), b1_1(t, i + 6), f8_2(t, i + 7), f8_1(t, i + 8),
    )


@kernel
def trot_mj_at(t: np.ndarray, i: int) -> TrotMj:
    """The :class:`TrotMj` whose fields are rows ``i``... of view table ``t``, in order."""
    return TrotMj(
        f8_2(t, i), f8_2(t, i + 1), f8_2(t, i + 2), f8_2(t, i + 3), f8_2(t, i + 4),
        f8_2(t, i + 5), f8_2(t, i + 6), f8_1(t, i + 7), f8_1(t, i + 8), f8_1(t, i + 9),
        f8_1(t, i + 10), f8_2(t, i + 11), f8_2(t, i + 12), f8_2(t, i + 13),
    )
