"""Build the MuJoCo Husky Carbon ramp scene from :class:`HuskyParams` and :class:`RampConfig`.

``assets/husky_base.xml`` holds what is not a number of the robot or the ramp (options, default
classes, materials, lights). Everything numeric is added here through ``mujoco.MjSpec`` from the
parameter set, so the model never keeps a second copy of the robot's numbers.

The robot: a torso box whose lower face holds the four hips; per leg a hip-frontal hinge (axis
mirrored per side so positive is abduction), a hip-sagittal hinge at ``sagittal_hip_offset_m``, a
femur, a knee hinge, a tibia and a sphere foot; PD position servos with torque limits on all 12
joints; four electric ducted fans (EDFs) as vectored thrusters.

Thrusters (an estimate): Husky Carbon's EDF thrust and placement are not published. Each EDF is
modelled as a gimballed, vectored thruster like the sister robot's: three ``motor`` actuators on the
EDF's site, one per body axis, each with first-order spool-up lag (``edf_time_constant_s``) as
actuator dynamics. The per-axis control range is the EDF's maximum thrust; keeping each EDF's
vector inside its norm limit is the job of :class:`wair_gym.model.thrusters.ThrustAllocator`.
"""

from __future__ import annotations

import copy
import functools
import math
import os
from importlib import resources

import mujoco
import numpy as np

from wair_gym.core.params import EDF_NAMES, LEG_NAMES, LEG_SIGN_Y, HuskyParams
from wair_gym.core.rotations import rot_z
from wair_gym.core.terrain import RampConfig, YawedRamp, check_ramp_yaw
from wair_gym.core.validation import check_choice
from wair_gym.model import names
from wair_gym.model.kinematics import LegKinematics
from wair_gym.model.names import ModelIndex
from wair_gym.model.poses import (
    PLATEAU_LENGTH_M,
    hold_targets,
    quat_y,
    root_qpos,
    standing_body_pose,
)
from wair_gym.runs.atomic import atomic_write_text

BASE_XML = "husky_base.xml"

LINK_RADIUS_M = 0.012
"""Femur and tibia capsule radius (geometry and the rod shape of their inertia; not published)."""
HOUSING_RADIUS_M = 0.03
"""Radius of the hip motor housings between the HF and HS joints (geometry and inertia shape)."""
EDF_DUCT_RADIUS_M = 0.04
"""Duct radius of the drawn EDFs (an 80 mm fan, as on the sister robot); visual only."""
GROUND_THICKNESS_M = 0.2
"""Thickness of the ground boxes; any value well above contact penetration works."""
FOOT_SITE_SCALE = 1.25
"""Touch-sensor site radius over foot radius: contacts sit on the foot's surface, so the sensing
volume must reach slightly past it."""
HOME_PATH_LENGTH_M = -0.75
"""Body-centre path length of the ``home`` keyframe (on the flat run-up, where the gait starts)."""


def load_base_spec() -> mujoco.MjSpec:
    """The base MJCF shipped in the ``wair_gym.assets`` package, as an MjSpec."""
    xml = resources.files("wair_gym.assets").joinpath(BASE_XML)
    if not xml.is_file():
        raise FileNotFoundError(f"base model {BASE_XML!r} is missing from package wair_gym.assets")
    with resources.as_file(xml) as path:
        return mujoco.MjSpec.from_file(str(path))


def _rod_inertia(mass_kg: float, length_m: float, radius_m: float) -> list[float]:
    """Principal inertia of a solid cylinder along z about its centre, kg m^2."""
    transverse = mass_kg * (3.0 * radius_m**2 + length_m**2) / 12.0
    return [transverse, transverse, 0.5 * mass_kg * radius_m**2]


def _add_link(
    parent: mujoco.MjsBody,
    body_name: str,
    pos: list[float],
    joint_name: str,
    range_deg: tuple[float, float],
    mass_kg: float,
    length_m: float,
    collision_length_m: float,
    joint_default: mujoco.MjsDefault,
    visual: mujoco.MjsDefault,
    collision: mujoco.MjsDefault,
) -> mujoco.MjsBody:
    """A leg link hanging along -z from a y-axis hinge: a rod of ``mass_kg`` and ``length_m``,
    drawn whole and colliding over its first ``collision_length_m``."""
    link = parent.add_body(name=body_name, pos=pos)
    link.add_joint(
        default=joint_default, name=joint_name, axis=[0.0, 1.0, 0.0],
        range=np.radians(range_deg).tolist(),
    )
    link.explicitinertial = True
    link.mass = mass_kg
    link.ipos = [0.0, 0.0, -length_m / 2.0]
    link.inertia = _rod_inertia(mass_kg, length_m, LINK_RADIUS_M)
    link.add_geom(
        default=visual, type=mujoco.mjtGeom.mjGEOM_CAPSULE, material="link",
        size=[LINK_RADIUS_M, 0.0, 0.0], fromto=[0.0, 0.0, 0.0, 0.0, 0.0, -length_m],
    )
    link.add_geom(
        default=collision, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[LINK_RADIUS_M, 0.0, 0.0], fromto=[0.0, 0.0, 0.0, 0.0, 0.0, -collision_length_m],
    )
    return link


def _add_leg(spec: mujoco.MjSpec, torso: mujoco.MjsBody, params: HuskyParams, leg: int) -> None:
    name = LEG_NAMES[leg]
    sy = LEG_SIGN_Y[leg]
    husky = spec.find_default("husky")
    visual = spec.find_default("visual")
    collision = spec.find_default("collision")
    foot_cls = spec.find_default("foot")
    ranges = {
        "HF": params.hip_frontal_range_deg,
        "HS": params.hip_sagittal_range_deg,
        "K": params.knee_range_deg,
    }
    ox, oy, oz = params.sagittal_hip_offset_m
    hs_offset = np.array([ox, sy * oy, oz])
    a, b, rf = params.femur_length_m, params.tibia_length_m, params.foot_radius_m

    hip = torso.add_body(name=names.hip_body(name), pos=params.hip_positions_m()[leg].tolist())
    hip.add_joint(
        default=husky, name=names.leg_joint(name, "HF"), axis=[float(sy), 0.0, 0.0],
        range=np.radians(ranges["HF"]).tolist(),
    )
    housing_len = float(np.linalg.norm(hs_offset))
    hip.explicitinertial = True
    hip.mass = params.hip_link_mass_kg
    hip.ipos = (hs_offset / 2.0).tolist()
    # The housing is a cylinder along the HF-to-HS offset (mostly lateral): its axis is body y.
    ixx, iyy, izz = _rod_inertia(params.hip_link_mass_kg, housing_len, HOUSING_RADIUS_M)
    hip.inertia = [ixx, izz, iyy]
    hip.add_geom(
        default=visual, type=mujoco.mjtGeom.mjGEOM_CYLINDER, material="housing",
        size=[HOUSING_RADIUS_M, housing_len / 2.0, 0.0], pos=(hs_offset / 2.0).tolist(),
        quat=[math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0],
    )

    # The shin's collision capsule stops short of the foot so that only the sphere meets the ground
    # during stance.
    femur = _add_link(
        hip, names.femur_body(name), hs_offset.tolist(), names.leg_joint(name, "HS"),
        ranges["HS"], params.femur_mass_kg, a, a, husky, visual, collision,
    )
    tibia = _add_link(
        femur, names.tibia_body(name), [0.0, 0.0, -a], names.leg_joint(name, "K"),
        ranges["K"], params.tibia_mass_kg, b, b - rf, husky, visual, collision,
    )
    tibia.add_geom(
        default=foot_cls, name=names.foot_geom(name), size=[rf, 0.0, 0.0], pos=[0.0, 0.0, -b],
    )
    tibia.add_site(
        default=husky, name=names.foot_site(name), type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[FOOT_SITE_SCALE * rf, 0.0, 0.0], pos=[0.0, 0.0, -b],
    )


def _home_standing_pose(params: HuskyParams, ground: YawedRamp) -> tuple[np.ndarray, float]:
    """Body-centre position and pitch of the ``home`` keyframe: standing at
    ``HOME_PATH_LENGTH_M`` on the walking line's profile of ``ground``. Besides the ground's
    geoms (:func:`_add_ground`) it is all that a scene takes from its ground (the torso's
    compiled pose and the keyframe), which :func:`differ_in_ground_only` relies on."""
    return standing_body_pose(params, ground.path_ramp(), HOME_PATH_LENGTH_M)


def _add_torso(
    spec: mujoco.MjSpec, params: HuskyParams, ground: YawedRamp, body_mode: str
) -> mujoco.MjsBody:
    husky = spec.find_default("husky")
    centre, pitch = _home_standing_pose(params, ground)
    torso = spec.worldbody.add_body(name=names.TORSO_BODY, pos=centre.tolist(), quat=quat_y(pitch).tolist())
    if body_mode == "3d":
        torso.add_freejoint(name=names.ROOT_FREE_JOINT)
    else:
        # Slide refs equal the body's position, so qpos of root_x/root_z is the world x/z of the
        # body centre and qpos0 is the home pose.
        x_name, z_name, pitch_name = names.ROOT_SAGITTAL_JOINTS
        for jname, axis, ref in ((x_name, [1, 0, 0], centre[0]), (z_name, [0, 0, 1], centre[2])):
            torso.add_joint(
                name=jname, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, ref=float(ref),
                limited=False, armature=0.0, damping=0.0,
            )
        torso.add_joint(
            name=pitch_name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], ref=pitch,
            limited=False, armature=0.0, damping=0.0,
        )
    torso.explicitinertial = True
    torso.mass = params.body_mass_kg
    torso.ipos = list(params.com_offset_m)
    torso.inertia = list(params.body_inertia_kgm2)

    half = [params.hip_x_m, params.hip_y_m, params.torso_height_m / 2.0]
    box_pos = [0.0, 0.0, params.torso_height_m / 2.0]  # lower face on the hip plane
    torso.add_geom(
        default=spec.find_default("visual"), type=mujoco.mjtGeom.mjGEOM_BOX, size=half,
        pos=box_pos, material="carbon",
    )
    torso.add_geom(
        default=spec.find_default("collision"), name=names.TORSO_GEOM,
        type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=box_pos,
    )
    torso.add_site(default=husky, name=names.TORSO_SITE, size=[0.01, 0.0, 0.0])
    torso.add_site(default=husky, name=names.IMU_SITE, size=[0.01, 0.0, 0.0])
    for edf, pos in zip(EDF_NAMES, params.edf_positions_m, strict=True):
        # Sites keep the torso's axes: the three thrust components act along body x, y, z.
        torso.add_site(default=husky, name=names.edf_site(edf), pos=list(pos), size=[0.01, 0, 0])
        torso.add_geom(
            default=spec.find_default("visual"), type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            material="edf", size=[EDF_DUCT_RADIUS_M, 0.02, 0.0], pos=list(pos),
        )
    return torso


def _add_ground(spec: mujoco.MjSpec, ground: YawedRamp) -> None:
    """The flat run-up, the incline and the plateau of ``ground.ramp`` as boxes, all turned
    about the vertical through the foot point (slope_start_m, 0, 0) by ``ground.yaw_deg``."""
    ramp, yaw = ground.ramp, ground.yaw_rad
    default = spec.find_default("ground")
    t = GROUND_THICKNESS_M
    # Turned, the ramp is widened so that a walk along +x stays on it up the whole incline.
    half_w = ramp.width_m / 2.0 + ramp.slope_length_m * abs(math.sin(yaw))
    friction = [ramp.mu, 0.005, 0.0001]
    foot = np.array([ramp.slope_start_m, 0.0, 0.0])

    def add(name: str, material: str, half_length: float, pos: np.ndarray, quat: np.ndarray) -> None:
        if yaw != 0.0:  # (unturned, the numbers stay exactly the unturned ramp's)
            pos = foot + rot_z(yaw) @ (pos - foot)
            turned = np.empty(4)
            mujoco.mju_mulQuat(turned, np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]), quat)
            quat = turned
        spec.worldbody.add_geom(
            default=default, name=name, material=material, friction=friction,
            size=[half_length, half_w, t / 2.0], pos=pos.tolist(), quat=quat.tolist(),
        )

    level = np.array([1.0, 0.0, 0.0, 0.0])
    add(names.GROUND_FLAT_GEOM, "ground", ramp.flat_length_m / 2.0,
        np.array([ramp.slope_start_m - ramp.flat_length_m / 2.0, 0.0, -t / 2.0]), level)
    # The incline box's top face runs from (slope_start_m, 0) up to the slope end; the box is
    # rotated about +y by -slope so its x axis is the slope tangent.
    mid_top = ramp.surface_point(ramp.slope_length_m / 2.0)
    add(names.GROUND_INCLINE_GEOM, "incline", ramp.slope_length_m / 2.0,
        mid_top - ramp.slope_normal * (t / 2.0), quat_y(-ramp.slope_rad))
    top = ramp.surface_point(ramp.slope_length_m)
    add(names.GROUND_PLATEAU_GEOM, "ground", PLATEAU_LENGTH_M / 2.0,
        np.array([top[0] + PLATEAU_LENGTH_M / 2.0, 0.0, top[2] - t / 2.0]), level)


def _add_actuators(spec: mujoco.MjSpec, params: HuskyParams) -> None:
    ranges = (params.hip_frontal_range_deg, params.hip_sagittal_range_deg, params.knee_range_deg)
    tau = params.joint_torque_limit_Nm
    for leg in LEG_NAMES:
        for kind, rng in zip(names.LEG_JOINT_KINDS, ranges, strict=True):
            act = spec.add_actuator(
                name=names.leg_actuator(leg, kind), target=names.leg_joint(leg, kind),
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
            )
            act.set_to_position(kp=params.joint_kp_Nm_per_rad, kv=params.joint_kd_Nms_per_rad)
            act.ctrllimited = True
            act.ctrlrange = np.radians(rng).tolist()
            act.forcelimited = True
            act.forcerange = [-tau, tau]
    f_max = params.max_thrust_per_edf_N
    for edf in EDF_NAMES:
        for axis_i, axis in enumerate(names.THRUST_AXES):
            act = spec.add_actuator(
                name=names.thrust_actuator(edf, axis), target=names.edf_site(edf),
                trntype=mujoco.mjtTrn.mjTRN_SITE,
            )
            act.set_to_motor()
            gear = [0.0] * 6
            gear[axis_i] = 1.0
            act.gear = gear
            # filterexact is MuJoCo's first-order filter integrated exactly, so the spool-up lag is
            # the same whatever the timestep.
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            dynprm = np.zeros(10)
            dynprm[0] = params.edf_time_constant_s
            act.dynprm = dynprm.tolist()
            act.ctrllimited = True
            act.ctrlrange = [-f_max, f_max]


def _add_sensors(spec: mujoco.MjSpec) -> None:
    site = mujoco.mjtObj.mjOBJ_SITE
    sens = mujoco.mjtSensor
    spec.add_sensor(name=names.GYRO_SENSOR, type=sens.mjSENS_GYRO, objtype=site,
                    objname=names.IMU_SITE)
    spec.add_sensor(name=names.ACCEL_SENSOR, type=sens.mjSENS_ACCELEROMETER, objtype=site,
                    objname=names.IMU_SITE)
    spec.add_sensor(name=names.QUAT_SENSOR, type=sens.mjSENS_FRAMEQUAT, objtype=site,
                    objname=names.IMU_SITE)
    spec.add_sensor(name=names.LINVEL_SENSOR, type=sens.mjSENS_FRAMELINVEL, objtype=site,
                    objname=names.TORSO_SITE)
    for leg in LEG_NAMES:
        spec.add_sensor(name=names.touch_sensor(leg), type=sens.mjSENS_TOUCH, objtype=site,
                        objname=names.foot_site(leg))


def _home_pose(
    model: mujoco.MjModel, params: HuskyParams, ground: YawedRamp
) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, ctrl) of the ``home`` keyframe of ``model``: standing at the nominal leg length on
    the flat run-up, at rest, the leg servos' targets gravity-compensated (see
    :func:`wair_gym.model.poses.hold_targets`). Nothing in it reads the model's keyframes."""
    index = ModelIndex.from_model(model, require_home=False)
    data = mujoco.MjData(model)
    centre, pitch = _home_standing_pose(params, ground)
    data.qpos[index.root_qpos_adr] = root_qpos(index.body_mode, centre, pitch)
    data.qpos[index.leg_qpos_adr] = LegKinematics(params).standing_angles_rad()
    data.ctrl[index.leg_actuators] = hold_targets(model, data, index)
    return data.qpos.copy(), data.ctrl.copy()


def _scene_spec(params: HuskyParams, ground: YawedRamp, body_mode: str) -> mujoco.MjSpec:
    """Everything of the scene but its ``home`` keyframe, which is computed on the compiled
    scene."""
    spec = load_base_spec()
    spec.modelname = f"husky_carbon_ramp_{body_mode}"
    # What a scene takes from its ground: the ground's geoms and the home pose (see
    # differ_in_ground_only, on which move_ground relies).
    torso = _add_torso(spec, params, ground, body_mode)
    for leg in range(len(LEG_NAMES)):
        _add_leg(spec, torso, params, leg)
    _add_ground(spec, ground)
    _add_actuators(spec, params)
    _add_sensors(spec)
    return spec


def _checked_scene(
    params: HuskyParams | None, ramp: RampConfig | YawedRamp | None, body_mode: str
) -> tuple[HuskyParams, YawedRamp]:
    check_choice("body_mode", body_mode, names.BODY_MODES)
    ground = ramp if isinstance(ramp, YawedRamp) else YawedRamp(RampConfig() if ramp is None else ramp)
    check_ramp_yaw("ramp_yaw_deg", ground.yaw_deg, body_mode)
    return (HuskyParams() if params is None else params, ground)


def build_spec(
    params: HuskyParams | None = None,
    ramp: RampConfig | YawedRamp | None = None,
    body_mode: str = "3d",
) -> mujoco.MjSpec:
    """The Husky Carbon ramp scene as an editable MjSpec, its ``home`` keyframe included.

    :param params: robot parameters (default ``HuskyParams()``).
    :param ramp: ramp geometry and friction (default ``RampConfig()``); a
        :class:`~wair_gym.core.terrain.YawedRamp` turns it from the walking direction (3-D only).
    :param body_mode: ``"3d"`` (free torso) or ``"sagittal"`` (torso on slide-x, slide-z, hinge-y).
    """
    params, ground = _checked_scene(params, ramp, body_mode)
    spec = _scene_spec(params, ground, body_mode)
    qpos, ctrl = _home_pose(spec.compile(), params, ground)
    spec.add_key(name=names.HOME_KEY, qpos=qpos.tolist(), ctrl=ctrl.tolist())
    return spec


def build_model(
    params: HuskyParams | None = None,
    ramp: RampConfig | YawedRamp | None = None,
    body_mode: str = "3d",
) -> mujoco.MjModel:
    """Compiled :func:`build_spec`, the same model to the bit (``tests/test_model.py``) from one
    compile instead of two: the ``home`` keyframe is compiled as a placeholder and filled in on
    the model. The last few scenes are kept (``SCENE_CACHE_SIZE``) and every call returns a copy
    of its own, so the robots of a vector env on one ramp compile it once and may each change
    their model (domain randomisation does)."""
    params, ground = _checked_scene(params, ramp, body_mode)
    return copy.copy(_compiled_scene(params, ground, body_mode))


SCENE_CACHE_SIZE = 8
"""Compiled scenes kept by :func:`build_model` (a few ramps at once: the baselines' and the
policies' episodes of one evaluation, several tasks of a test module)."""


@functools.lru_cache(maxsize=SCENE_CACHE_SIZE)
def _compiled_scene(params: HuskyParams, ground: YawedRamp, body_mode: str) -> mujoco.MjModel:
    spec = _scene_spec(params, ground, body_mode)
    spec.add_key(name=names.HOME_KEY)
    model = spec.compile()
    qpos, ctrl = _home_pose(model, params, ground)
    model.key_qpos[0], model.key_ctrl[0] = qpos, ctrl
    return model


GEOM_FIELDS: tuple[str, ...] = tuple(n for n in dir(mujoco.MjModel) if n.startswith("geom_"))
"""MjModel's arrays with a row per geom: what :func:`move_ground` writes of the ground's geoms."""


def differ_in_ground_only(params: HuskyParams, a: YawedRamp, b: YawedRamp) -> bool:
    """True when the scenes of grounds ``a`` and ``b`` (one robot, one body mode) differ only in
    their ground geoms, so that :func:`move_ground` turns the one into the other: a scene takes
    nothing else from its ground but the home pose (:func:`_home_standing_pose`, on the flat
    run-up), and that is the same for both. It holds for grounds that differ in slope, yaw,
    friction, width or the lengths of the run-up and the incline; not where the incline starts
    elsewhere (the home pose stands a fixed distance before its foot)."""
    centre_a, pitch_a = _home_standing_pose(params, a)
    centre_b, pitch_b = _home_standing_pose(params, b)
    return pitch_a == pitch_b and np.array_equal(centre_a, centre_b)


def move_ground(model: mujoco.MjModel, data: mujoco.MjData, ground: YawedRamp) -> None:
    """Make ``model``, a scene of :func:`build_model`, the scene of ``ground`` in place, where
    :func:`differ_in_ground_only` holds for the two grounds: then it is, array by array, the
    model that :func:`build_model` compiles for ``ground`` (``tests/test_model.py``), without
    compiling the robot, computing the home pose again or making a new model.

    Written: every geom field of the ground's geoms and the world body's bounding-volume
    hierarchy, taken from the ground compiled alone (:func:`_ground_model`, so that MuJoCo
    itself derives the frames, bounding boxes and radii and the hierarchy from
    :func:`_add_ground`'s geoms), and the scene's extent (:func:`_set_extent`). The rest of
    the model is left as it is: what domain randomisation changed stays changed, except the
    ground's friction, which becomes ``ground``'s. The model stays the same object, so every
    view of its arrays sees the new ground. ``data``, an MjData of ``model``, is scratch: its
    state is overwritten.
    """
    alone = _ground_model(ground)
    ids, alone_ids = _ground_geom_ids(model), _ground_geom_ids(alone)
    world_geoms = (int(model.body_geomnum[0]), int(alone.body_geomnum[0]))
    bvh = (int(model.body_bvhnum[0]), int(alone.body_bvhnum[0]))
    if ids != alone_ids or world_geoms[0] != world_geoms[1] or bvh[0] != bvh[1]:
        raise ValueError(
            f"move_ground needs a scene of build_model, whose world body holds the ground's "
            f"geoms alone (geoms {ids} of {world_geoms[0]}, hierarchy of {bvh[0]} volumes; the "
            f"ground alone: {alone_ids} of {world_geoms[1]}, {bvh[1]})"
        )
    for name in GEOM_FIELDS:
        getattr(model, name)[ids] = getattr(alone, name)[alone_ids]
    # The hierarchy's leaves name geoms by id, the same ids in both (checked above).
    lo, alone_lo = int(model.body_bvhadr[0]), int(alone.body_bvhadr[0])
    for name in ("bvh_aabb", "bvh_child", "bvh_depth", "bvh_nodeid"):
        getattr(model, name)[lo : lo + bvh[0]] = getattr(alone, name)[alone_lo : alone_lo + bvh[0]]
    _set_extent(model, data)


def _ground_geom_ids(model: mujoco.MjModel) -> list[int]:
    return [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in names.GROUND_GEOMS]


@functools.lru_cache(maxsize=1)
def _ground_base_spec() -> mujoco.MjSpec:
    """The base MJCF without its textures, never changed (:func:`_ground_model` works on copies):
    the ground's geoms read its default class and materials, not the textures, which MuJoCo
    generates at every compile (the slow part of compiling the ground alone)."""
    spec = load_base_spec()
    for texture in list(spec.textures):
        spec.delete(texture)
    for material in spec.materials:
        material.textures = [""] * len(material.textures)
    return spec


def _ground_model(ground: YawedRamp) -> mujoco.MjModel:
    """The ground of ``ground`` compiled alone: a world body with :func:`_add_ground`'s geoms."""
    spec = _ground_base_spec().copy()
    _add_ground(spec, ground)
    return spec.compile()


def _set_extent(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Set ``model.stat.center`` and ``model.stat.extent`` (the scale of the viewer's and the
    renderer's camera and clipping planes) by MuJoCo's rule, which only its compiler applies
    (``setStat``): the box, at qpos0, around the bodies' frames and centres of mass, the joint
    anchors, the sites and the geoms grown by their bounding radius; its centre, and its longest
    edge but at least twice the mean body size. The scenes have none of what that rule treats
    apart (planes, height fields, flexes). ``data`` is scratch."""
    special = (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
    if model.nflex or np.isin(model.geom_type, special).any():
        raise ValueError("_set_extent: planes, height fields and flexes are not handled")
    mujoco.mj_resetData(model, data)
    mujoco.mj_kinematics(model, data)
    points = np.concatenate([data.xpos[1:], data.xipos[1:], data.xanchor, data.site_xpos])
    radius = model.geom_rbound[:, None]
    lo = np.minimum(points.min(axis=0), (data.geom_xpos - radius).min(axis=0))
    hi = np.maximum(points.max(axis=0), (data.geom_xpos + radius).max(axis=0))
    model.stat.center[:] = (lo + hi) * 0.5
    edge = hi - lo
    model.stat.extent = max(max(1e-5, max(edge[0], max(edge[1], edge[2]))), 2.0 * model.stat.meansize)


def export_mjcf(spec: mujoco.MjSpec, path: str | os.PathLike[str] | None = None) -> str:
    """MJCF text of a built scene, to read or load elsewhere; also written to ``path`` if given
    (atomically, :func:`~wair_gym.runs.atomic.atomic_write_text`). MuJoCo writes numbers with
    6 significant digits, so a model compiled from the text matches the spec to about 1e-6."""
    spec.compile()  # to_xml needs a compiled spec
    xml = spec.to_xml()
    if path is not None:
        atomic_write_text(path, xml)
    return xml
