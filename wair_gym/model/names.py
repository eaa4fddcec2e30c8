"""Every name in the MuJoCo scene, and their ids resolved once per compiled model.

Code that touches the MuJoCo model looks things up through :class:`ModelIndex`, never through
hand-written indices: ``index.leg_qpos_adr[leg, joint]`` instead of ``data.qpos[7 + 3 * leg]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from wair_gym.core.params import EDF_NAMES, LEG_NAMES

BODY_MODES: tuple[str, ...] = ("3d", "sagittal")
"""``"3d"``: torso on a free joint. ``"sagittal"``: torso on slide-x, slide-z and hinge-y joints
(the paper's simulation with frontal-plane motion constrained)."""

LEG_JOINT_KINDS: tuple[str, ...] = ("HF", "HS", "K")
"""Hip frontal, hip sagittal, knee: the per-leg joint order used by every (4, 3) array."""

THRUST_AXES: tuple[str, ...] = ("x", "y", "z")
"""Body axes of an EDF's three thrust components."""

TORSO_BODY = "torso"
TORSO_GEOM = "torso_collision"
ROOT_FREE_JOINT = "root"
ROOT_SAGITTAL_JOINTS: tuple[str, ...] = ("root_x", "root_z", "root_pitch")
IMU_SITE = "imu"
TORSO_SITE = "torso_centre"
GYRO_SENSOR = "imu_gyro"
ACCEL_SENSOR = "imu_accel"
QUAT_SENSOR = "imu_quat"
LINVEL_SENSOR = "torso_linvel"
GROUND_FLAT_GEOM = "ground_flat"
GROUND_INCLINE_GEOM = "ground_incline"
GROUND_PLATEAU_GEOM = "ground_plateau"
GROUND_GEOMS: tuple[str, ...] = (GROUND_FLAT_GEOM, GROUND_INCLINE_GEOM, GROUND_PLATEAU_GEOM)
HOME_KEY = "home"


def hip_body(leg: str) -> str:
    """Body between the hip frontal and hip sagittal joints."""
    return f"{leg}_hip"


def femur_body(leg: str) -> str:
    return f"{leg}_femur"


def tibia_body(leg: str) -> str:
    return f"{leg}_tibia"


def leg_joint(leg: str, kind: str) -> str:
    """Joint name, e.g. ``FR_HS``."""
    return f"{leg}_{kind}"


def leg_actuator(leg: str, kind: str) -> str:
    """PD position actuator of a leg joint, e.g. ``FR_HS_pd``."""
    return f"{leg}_{kind}_pd"


def foot_geom(leg: str) -> str:
    return f"{leg}_foot"


def foot_site(leg: str) -> str:
    """Site at the foot-sphere centre; also the touch sensor's volume."""
    return f"{leg}_foot_site"


def touch_sensor(leg: str) -> str:
    return f"{leg}_touch"


def edf_site(edf: str) -> str:
    return f"{edf}_site"


def thrust_actuator(edf: str, axis: str) -> str:
    """One body-axis component of one EDF's thrust vector, e.g. ``EDF_FR_x``."""
    return f"{edf}_{axis}"


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise ValueError(f"model has no {obj.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return int(i)


@dataclass(frozen=True)
class ModelIndex:
    """Ids and addresses of everything the package reads or writes in a compiled scene.

    Per-leg arrays follow LEG_NAMES and LEG_JOINT_KINDS; per-EDF arrays follow EDF_NAMES and
    THRUST_AXES.
    """

    body_mode: str
    torso_body: int
    torso_site: int
    imu_site: int
    root_qpos_adr: np.ndarray
    """qpos addresses of the root joint(s): 7 for a free joint (x, y, z, quaternion), 3 for the
    sagittal joints (x, z, pitch)."""
    root_dof_adr: np.ndarray
    """qvel addresses of the root joint(s): 6 (free) or 3 (sagittal)."""
    leg_joints: np.ndarray
    """(4, 3) joint ids."""
    leg_qpos_adr: np.ndarray
    """(4, 3) qpos addresses."""
    leg_dof_adr: np.ndarray
    """(4, 3) qvel addresses."""
    leg_actuators: np.ndarray
    """(4, 3) actuator ids of the joint PD servos."""
    foot_geoms: np.ndarray
    """(4,) foot sphere geom ids."""
    foot_sites: np.ndarray
    """(4,) foot-centre site ids."""
    edf_sites: np.ndarray
    """(4,) EDF site ids."""
    thrust_actuators: np.ndarray
    """(4, 3) actuator ids of the EDF thrust components."""
    ground_geoms: np.ndarray
    """(3,) ground geom ids: flat, incline, plateau."""
    gyro_adr: int
    accel_adr: int
    quat_adr: int
    linvel_adr: int
    touch_adr: np.ndarray
    """(4,) sensordata addresses of the foot touch sensors."""
    home_key: int
    """Id of the ``home`` keyframe (-1 while the scene is being built and has none yet)."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel, *, require_home: bool = True) -> ModelIndex:
        """Resolve every name of the scene in ``model``; a missing name is a ValueError."""
        obj = mujoco.mjtObj
        if mujoco.mj_name2id(model, obj.mjOBJ_JOINT, ROOT_FREE_JOINT) >= 0:
            mode = "3d"
            roots = [_id(model, obj.mjOBJ_JOINT, ROOT_FREE_JOINT)]
        else:
            mode = "sagittal"
            roots = [_id(model, obj.mjOBJ_JOINT, n) for n in ROOT_SAGITTAL_JOINTS]
        root_qpos: list[int] = []
        root_dof: list[int] = []
        for j in roots:
            width_q, width_v = (7, 6) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else (1, 1)
            root_qpos += range(model.jnt_qposadr[j], model.jnt_qposadr[j] + width_q)
            root_dof += range(model.jnt_dofadr[j], model.jnt_dofadr[j] + width_v)

        joints = np.array(
            [[_id(model, obj.mjOBJ_JOINT, leg_joint(leg, k)) for k in LEG_JOINT_KINDS]
             for leg in LEG_NAMES]
        )

        def sensor_adr(name: str) -> int:
            return int(model.sensor_adr[_id(model, obj.mjOBJ_SENSOR, name)])

        return cls(
            body_mode=mode,
            torso_body=_id(model, obj.mjOBJ_BODY, TORSO_BODY),
            torso_site=_id(model, obj.mjOBJ_SITE, TORSO_SITE),
            imu_site=_id(model, obj.mjOBJ_SITE, IMU_SITE),
            root_qpos_adr=np.array(root_qpos),
            root_dof_adr=np.array(root_dof),
            leg_joints=joints,
            leg_qpos_adr=model.jnt_qposadr[joints].copy(),
            leg_dof_adr=model.jnt_dofadr[joints].copy(),
            leg_actuators=np.array(
                [[_id(model, obj.mjOBJ_ACTUATOR, leg_actuator(leg, k)) for k in LEG_JOINT_KINDS]
                 for leg in LEG_NAMES]
            ),
            foot_geoms=np.array([_id(model, obj.mjOBJ_GEOM, foot_geom(leg)) for leg in LEG_NAMES]),
            foot_sites=np.array([_id(model, obj.mjOBJ_SITE, foot_site(leg)) for leg in LEG_NAMES]),
            edf_sites=np.array([_id(model, obj.mjOBJ_SITE, edf_site(e)) for e in EDF_NAMES]),
            thrust_actuators=np.array(
                [[_id(model, obj.mjOBJ_ACTUATOR, thrust_actuator(e, a)) for a in THRUST_AXES]
                 for e in EDF_NAMES]
            ),
            ground_geoms=np.array([_id(model, obj.mjOBJ_GEOM, g) for g in GROUND_GEOMS]),
            gyro_adr=sensor_adr(GYRO_SENSOR),
            accel_adr=sensor_adr(ACCEL_SENSOR),
            quat_adr=sensor_adr(QUAT_SENSOR),
            linvel_adr=sensor_adr(LINVEL_SENSOR),
            touch_adr=np.array([sensor_adr(touch_sensor(leg)) for leg in LEG_NAMES]),
            home_key=(
                _id(model, obj.mjOBJ_KEY, HOME_KEY) if require_home
                else int(mujoco.mj_name2id(model, obj.mjOBJ_KEY, HOME_KEY))
            ),
        )
