"""The paper's scripted trot, run in closed loop in MuJoCo.

:class:`TrotController` turns the shared gait of :mod:`wair_gym.gait.schedule` into targets for the 12 PD
servos, once per control step:

* Contact schedule from the gait (diagonal pairs alternate).
* At each liftoff the foothold along the path is the open-loop plan's (``gait.select_foothold``
  for the reference hip, the footholds the collocation plan assumed), moved back by as much as
  the measured hip trails its reference; optionally the velocity heuristic on the measured hip
  and speed instead. The swing follows ``gait.swing_point`` from the liftoff point to that
  foothold, in the measured body frame, IK and position servos, with the joint velocities that
  move the foot along the curve while the body moves too.
* Stance feet are force sources. The body needs a wrench from the ground: its weight less the
  measured thrust, plus PD feedback of the COM and attitude towards the gait's body reference.
  :func:`~wair_gym.gait.stance.stance_forces` splits it into foot forces inside each foot's
  friction cone (with a margin), so when friction cannot give it all the body lags instead of the
  feet sliding. Each stance leg then needs the torques tau = bias - J^T f, which a position
  servo delivers from the target q + (tau + kd qdot) / kp.
* A swing foot that lands in the last part of its swing becomes a stance foot where it landed;
  a stance foot that has not yet touched reaches for the ground below it.

Two additions the paper's frontal-plane-constrained simulation did not need, both because two
point feet on a diagonal give the stance legs no moment about the line through them, so the 3-D
robot tips about it unless the feet are placed right: in 3-D the footholds are shifted along the
path so that the diagonals cross the line of action of the ground force through the COM (the
weight less the thrust applied at liftoff: under the COM's vertical projection without thrust,
ahead of it with a forward thrust), and the footholds across the path follow Raibert's placement
on the measured sideways velocity.

Works with both body modes of the scene (free torso or sagittal joints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from wair_gym.core.params import GRAVITY_MPS2, LEG_NAMES, HuskyParams
from wair_gym.core.validation import check_choice, check_range
from wair_gym.gait import kernels as gk
from wair_gym.gait import trot_kernel as tk
from wair_gym.gait import trot_tables as tt
from wair_gym.gait.schedule import TrotGait
from wair_gym.gait.stance import StanceForceConfig
from wair_gym.gait.trot_ik import ground_below
from wair_gym.gait.vec3 import pitch_of
from wair_gym.model.kinematics import LegKinematics
from wair_gym.model.names import ModelIndex
from wair_gym.model.poses import hold_targets, root_qpos
from wair_gym.model.thrusters import applied_wrench

FOOTHOLD_SOURCES: tuple[str, ...] = ("measured", "plan")

@dataclass(frozen=True)
class TrotControllerConfig:
    """Options of the closed-loop trot."""

    velocity_feedforward: bool = True
    """Add the planned joint velocities of the position-servoed legs (swing, and stance feet
    still reaching for the ground) to their targets (see
    :meth:`TrotController._velocity_feedforward`)."""
    max_tracking_error_m: float = 0.03
    """The body feedback acts on the body-centre error to the reference clipped to this norm, so
    a body that lags (after a start from rest, or friction-limited on a slope) is not pushed
    harder than its feet can hold."""

    lateral_velocity_gain_s: float = 0.1
    """Sideways foothold shift per unit of sideways body speed, beyond v_y T_stance / 2 (3-D
    only: the sagittal model has no sideways motion)."""
    lateral_position_gain: float = 0.25
    """Sideways foothold shift per metre of sideways body offset from the path (steers the body
    back onto it)."""
    lateral_update_in_swing: bool = True
    """Recompute the sideways shift from the latest body state during the whole swing (the
    foothold along the path stays the one picked at liftoff)."""

    start_moving: bool = True
    """:meth:`TrotController.reset` starts the robot at the reference velocity (feet still)
    instead of at rest; the gait's reference starts at full speed, and a start from rest makes
    the first steps chase it."""
    centre_footholds_on_com: bool | None = None
    """Shift every foothold along the path so the diagonal support lines cross the ground
    force's line of action through the COM at mid-stance (the weight less the thrust applied at
    liftoff, kept inside the friction cone; see ``trot_footholds._foothold_shift_m``). None:
    only for the free (3-D) body, which would tip about the line through two diagonal feet; the
    sagittal body cannot tip that way, and its stance forces balance the pitch. False on the
    free body (the ``WairHusky3D-v2`` id): along the path the feet land where the collocation
    plan assumes them, and an open-loop plan's thrust moments hold the roll about the lines
    through them; the sideways half of the rule (``trot_footholds._lateral_support_shift_m``)
    stays on the free body."""

    foothold_source: str = "plan"
    """``"measured"``: pick each foothold at liftoff with the velocity heuristic on the measured
    hip and body speed; ``"plan"``: the open-loop plan's foothold (``gait.planned_foothold``, the
    one the collocation plan assumed), moved along the path by as much as the measured hip
    trails its reference, so the leg keeps the plan's posture when the body lags."""
    early_touchdown_fraction: float = 0.75
    """A swing foot that touches the ground after this fraction of its swing becomes a stance
    foot where it landed, instead of being dragged to the rest of its curve."""
    stance_force: StanceForceConfig = field(default_factory=StanceForceConfig)
    """Friction-cone margin, minimum normal force and weights of the stance-force fit."""
    body_stiffness_per_s2: float = 64.0
    """Body-position feedback: commanded COM acceleration per metre of error (8 rad/s)."""
    body_damping_per_s: float = 14.0
    """Body-velocity feedback: commanded COM acceleration per m/s of error of the whole robot's
    COM velocity (damping ratio 0.9)."""
    attitude_stiffness_per_s2: float = 900.0
    """Attitude feedback: commanded angular acceleration per radian of error (30 rad/s natural
    frequency). The sagittal climbs work over a wide range of it; the free body, balanced on a
    diagonal pair of point feet, needs the stiff end of that range to hold its roll and yaw."""
    attitude_damping_per_s: float = 48.0
    """Angular-velocity feedback: commanded angular acceleration per rad/s of error (damping
    ratio 0.8)."""
    max_velocity_error_mps: float = 0.3
    """The velocity error the body feedback acts on is clipped to this norm."""

    def __post_init__(self) -> None:
        check_choice("foothold_source", self.foothold_source, FOOTHOLD_SOURCES)
        for name in (
            "body_stiffness_per_s2", "body_damping_per_s", "attitude_stiffness_per_s2",
            "attitude_damping_per_s",
        ):
            check_range(name, getattr(self, name), 0.0, 1e4)
        check_range("max_velocity_error_mps", self.max_velocity_error_mps, 0.0, 10.0)
        check_range("early_touchdown_fraction", self.early_touchdown_fraction, 0.0, 1.0)
        check_range("lateral_velocity_gain_s", self.lateral_velocity_gain_s, 0.0, 1.0)
        check_range("lateral_position_gain", self.lateral_position_gain, 0.0, 10.0)
        check_range("max_tracking_error_m", self.max_tracking_error_m, 0.0, 1.0,
                    low_inclusive=False)


def body_pitch_rad(rot: np.ndarray) -> float:
    """Pitch (rotation about world +y) of a (3, 3) body rotation matrix, from its x axis (the
    trot's own rule, :func:`~wair_gym.gait.vec3.pitch_of`)."""
    return float(pitch_of(np.ascontiguousarray(rot, dtype=float).ravel()))


class TrotController:
    """Closed-loop trot of the MuJoCo Husky Carbon.

    The control step itself is compiled (:func:`wair_gym.gait.trot_kernel.trot_targets`);
    this class holds its settings and memory as arrays and hands it MuJoCo's state.

    :param model: the compiled scene (either body mode).
    :param params: robot parameters the scene was built from.
    :param gait: the trot to run (schedule, footholds, swing curve, body reference).
    :param config: controller options.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        params: HuskyParams,
        gait: TrotGait,
        config: TrotControllerConfig | None = None,
    ) -> None:
        self.params = params
        self.config = config if config is not None else TrotControllerConfig()
        self.index = idx = ModelIndex.from_model(model)
        self.kinematics = kin = LegKinematics(params)
        self.foot_radius_m = params.foot_radius_m
        self._jac = np.zeros((3, model.nv))
        self._scratch = mujoco.MjData(model)
        cfg = self.config
        sagittal_hips = params.sagittal_hip_positions_m()
        kp = model.actuator_gainprm[idx.leg_actuators, 0].copy()
        subtree = np.flatnonzero(model.body_rootid == idx.torso_body)
        centre_on_com = (
            idx.body_mode == "3d"
            if cfg.centre_footholds_on_com is None
            else bool(cfg.centre_footholds_on_com)
        )
        cp = np.zeros(tt.CP_SIZE)
        cp[tt.CP_FOOT_R] = params.foot_radius_m
        cp[tt.CP_MAX_TRACK] = cfg.max_tracking_error_m
        cp[tt.CP_LAT_VGAIN] = cfg.lateral_velocity_gain_s
        cp[tt.CP_LAT_PGAIN] = cfg.lateral_position_gain
        cp[tt.CP_EARLY_FRAC] = cfg.early_touchdown_fraction
        cp[tt.CP_CONE_MARGIN] = cfg.stance_force.cone_margin
        cp[tt.CP_F_MIN] = cfg.stance_force.f_min_N
        cp[tt.CP_MOMENT_WEIGHT] = cfg.stance_force.moment_weight_per_m
        cp[tt.CP_REGULARIZATION] = cfg.stance_force.regularization
        cp[tt.CP_BODY_KP] = cfg.body_stiffness_per_s2
        cp[tt.CP_BODY_KD] = cfg.body_damping_per_s
        cp[tt.CP_ATT_KP] = cfg.attitude_stiffness_per_s2
        cp[tt.CP_ATT_KD] = cfg.attitude_damping_per_s
        cp[tt.CP_MAX_VEL_ERR] = cfg.max_velocity_error_mps
        # Where the diagonals of the gait's hip-symmetric footholds cross (mean hip-sagittal x);
        # what comes from the gait is set by use_gait.
        cp[tt.CP_COM_LEAD] = float(params.com_offset_m[0] - np.mean(sagittal_hips[:, 0]))
        cp[tt.CP_MASS] = float(np.sum(model.body_mass[subtree]))
        cp[tt.CP_FEMUR] = kin.femur_m
        cp[tt.CP_TIBIA] = kin.tibia_m
        cp[tt.CP_MIN_LEN] = kin.min_length_m
        cp[tt.CP_MAX_LEN] = kin.max_length_m
        cp[tt.CP_GRAVITY] = GRAVITY_MPS2
        ci = np.zeros(tt.CI_SIZE, dtype=np.int64)
        ci[tt.CI_VEL_FF] = int(cfg.velocity_feedforward)
        ci[tt.CI_LAT_UPDATE] = int(cfg.lateral_update_in_swing)
        ci[tt.CI_CENTRE_ON_COM] = int(centre_on_com)
        ci[tt.CI_PLAN_SOURCE] = int(cfg.foothold_source == "plan")
        ci[tt.CI_SAGITTAL] = int(idx.body_mode == "sagittal")
        ci[tt.CI_TORSO_BODY] = idx.torso_body
        ci[tt.CI_TORSO_SITE] = idx.torso_site
        leg_of_geom = np.full(model.ngeom, -1, dtype=np.int64)
        leg_of_geom[np.asarray(idx.foot_geoms, dtype=int)] = np.arange(len(LEG_NAMES))
        is_ground = np.zeros(model.ngeom, dtype=np.bool_)
        is_ground[np.asarray(idx.ground_geoms, dtype=int)] = True
        as_int = lambda v: np.ascontiguousarray(v, dtype=np.int64)  # noqa: E731
        self._arrays = tt.TrotArrays(
            cp=cp,
            ci=ci,
            hip_m=np.ascontiguousarray(kin.hip_m, dtype=float),
            hs_offset_m=np.ascontiguousarray(kin.hs_offset_m, dtype=float),
            sign_y=np.ascontiguousarray(kin.sign_y, dtype=float),
            limits_rad=np.ascontiguousarray(kin.limits_rad, dtype=float),
            sagittal_hips_m=np.ascontiguousarray(sagittal_hips, dtype=float),
            leg_qpos_adr=as_int(idx.leg_qpos_adr),
            leg_dof_adr=as_int(idx.leg_dof_adr),
            leg_joints=as_int(idx.leg_joints),
            foot_sites=as_int(idx.foot_sites),
            foot_site_body=as_int(model.site_bodyid[idx.foot_sites]),
            subtree_bodies=as_int(subtree),
            body_rootid=as_int(model.body_rootid),
            body_parentid=as_int(model.body_parentid),
            body_dofadr=as_int(np.maximum(model.body_dofadr, 0)),
            body_dofnum=as_int(model.body_dofnum),
            leg_of_geom=leg_of_geom,
            is_ground=is_ground,
            kp=kp,
            # A position servo's bias is -kp q - kv qdot: biasprm[2] holds -kv.
            kd_over_kp=-model.actuator_biasprm[idx.leg_actuators, 2] / kp,
            ctrl_lo=model.actuator_ctrlrange[idx.leg_actuators, 0].copy(),
            ctrl_hi=model.actuator_ctrlrange[idx.leg_actuators, 1].copy(),
        )
        n = len(LEG_NAMES)
        self._state = tt.TrotState(
            in_stance=np.ones(n, dtype=np.bool_),
            interval_start_s=np.full(n, -np.inf),
            anchor_m=np.zeros((n, 3)),
            liftoff_m=np.zeros((n, 3)),
            target_m=np.zeros((n, 3)),
            reachable=np.ones(n, dtype=np.bool_),
            early_touchdown=np.zeros(n, dtype=np.bool_),
            last_forces_N=np.zeros((n, 3)),
            last_call_s=np.full(1, -math.inf),
        )
        self._views_of: tuple[mujoco.MjModel, mujoco.MjData] | None = None
        self._views: tt.TrotMj | None = None
        self.use_gait(gait)
        self._clear()

    def use_gait(self, gait: TrotGait) -> None:
        """Run ``gait`` from now on: what the controller takes from its gait (the ramp's friction,
        the COM's height above the ground) is set here, the rest depends on the model and the
        robot only. An environment whose next episode has another ramp on the same model hands
        the controller that ramp's gait instead of building a new controller; the caller then
        passes the new :meth:`kernel_arrays` on (the gait's arrays are new) and resets."""
        self.gait = gait
        self.ramp = gait.ramp
        cp = self._arrays.cp
        cp[tt.CP_MU] = self.ramp.mu
        # How high the torso COM rides above the ground along its normal.
        cp[tt.CP_COM_HEIGHT] = float(gait.body_height_m + self.params.com_offset_m[2])

    @property
    def reachable(self) -> np.ndarray:
        """(4,) whether each leg's last foot target was inside its workspace and joint limits."""
        return self._state.reachable

    @property
    def last_stance_forces_N(self) -> np.ndarray:
        """(4, 3) ground forces the stance feet were last asked for (world; zero for others)."""
        return self._state.last_forces_N

    def _clear(self) -> None:
        s = self._state
        s.in_stance[:] = True
        s.interval_start_s[:] = -np.inf
        s.anchor_m[:] = 0.0
        s.liftoff_m[:] = 0.0
        s.target_m[:] = 0.0
        s.reachable[:] = True
        s.early_touchdown[:] = False
        s.last_forces_N[:] = 0.0
        s.last_call_s[0] = -math.inf

    def _ground_below(self, point: np.ndarray) -> np.ndarray:
        """Ground contact point under a foot centre (off the centre by the radius along the
        normal, then onto the surface)."""
        return ground_below(
            self.gait.arrays.gp, self.foot_radius_m, np.asarray(point, dtype=float)
        )

    def _foot_centre(self, data: mujoco.MjData, leg: int) -> np.ndarray:
        return data.site_xpos[self.index.foot_sites[leg]].copy()

    # --- interface for the environment ---
    def stance_feet(self, t_s: float) -> np.ndarray:
        """(4,) bool: the feet the gait has in stance at ``t_s``."""
        return self.gait.stance(t_s)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Put the robot at the gait's start: body on its reference at t = 0, all four feet on
        the ground below their hips, servos holding the pose, thrusters off; clear the
        controller's state.

        With ``config.start_moving`` the body already moves at the reference velocity and the
        leg joints move so that every foot stands still on the ground (the state the trot passes
        through in steady walking); otherwise everything starts at rest while the reference
        starts at full speed.
        """
        idx = self.index
        ref = self.gait.body_reference(0.0)
        data.qpos[idx.root_qpos_adr] = root_qpos(idx.body_mode, ref.centre_m, ref.pitch_rad)
        data.qpos[idx.leg_qpos_adr] = self.kinematics.standing_angles_rad(
            self.gait.body_height_m - self.foot_radius_m
        )
        data.qvel[:] = 0.0
        data.act[:] = 0.0
        data.ctrl[idx.thrust_actuators] = 0.0
        data.ctrl[idx.leg_actuators] = hold_targets(model, data, idx, scratch=self._scratch)
        mujoco.mj_forward(model, data)
        if self.config.start_moving:
            self._set_start_velocity(model, data, ref.vel_mps)
        self._clear()
        for leg in range(len(LEG_NAMES)):
            self._state.anchor_m[leg] = self._ground_below(self._foot_centre(data, leg))

    def _set_start_velocity(
        self, model: mujoco.MjModel, data: mujoco.MjData, vel_mps: np.ndarray
    ) -> None:
        idx = self.index
        root = idx.root_dof_adr
        if idx.body_mode == "3d":
            data.qvel[root[:3]] = vel_mps  # free joint: world-frame linear velocity first
        else:
            data.qvel[root[0]] = vel_mps[0]
            data.qvel[root[1]] = vel_mps[2]
        for leg in range(len(LEG_NAMES)):
            site = idx.foot_sites[leg]
            mujoco.mj_jac(model, data, self._jac, None, data.site_xpos[site], model.site_bodyid[site])
            # Foot velocity = body velocity + J_leg qdot_leg: zero it.
            data.qvel[idx.leg_dof_adr[leg]] = np.linalg.solve(
                self._jac[:, idx.leg_dof_adr[leg]], -np.asarray(vel_mps, dtype=float)
            )
        mujoco.mj_forward(model, data)

    def kernel_arrays(self) -> tuple[gk.GaitArrays, tt.TrotArrays, tt.TrotState]:
        """The gait's, the controller's and its memory's arrays that
        :func:`~wair_gym.gait.trot_kernel.trot_targets` takes (made once; the memory is
        updated in place)."""
        return self.gait.arrays, self._arrays, self._state

    def mj_views(self, model: mujoco.MjModel, data: mujoco.MjData) -> tt.TrotMj:
        """The MjModel and MjData arrays :func:`~wair_gym.gait.trot_kernel.trot_targets`
        reads, each fetched by its name."""
        if self._views_of is None or self._views_of[0] is not model or self._views_of[1] is not data:
            # The fixed-size arrays of MjModel and MjData never move, so their NumPy views are
            # made once per (model, data) (the contacts, whose count changes, on every call).
            self._views = tt.TrotMj(**{
                name: getattr(model if name in tt.TROT_MJMODEL_FIELDS else data, name)
                for name in tt.TrotMj._fields
            })
            self._views_of = (model, data)
        return self._views

    def joint_targets(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        t_s: float,
        thrust_wrench: np.ndarray | None = None,
    ) -> np.ndarray:
        """Joint position targets (4, 3) [HF, HS, K] per leg for the servos at time ``t_s``.

        Called once per control step; the time since the previous call is taken as the time
        the targets will be held. ``thrust_wrench`` is the thrust MuJoCo applies now (body
        frame, as :func:`~wair_gym.model.thrusters.applied_wrench` returns it); the caller may
        pass it when it has it already, otherwise it is read here.
        """
        if thrust_wrench is None:
            thrust_wrench = applied_wrench(model, data, self.index)
        geoms = data.contact.geom[: data.ncon]
        return tk.trot_targets(
            self.gait.arrays, self._arrays, self._state, float(t_s), self.mj_views(model, data),
            geoms, np.asarray(thrust_wrench, dtype=float),
        )

    def __getstate__(self) -> dict[str, object]:
        # Views into MuJoCo's buffers would unpickle as detached copies; they are remade.
        state = self.__dict__.copy()
        state["_views_of"] = None
        state["_views"] = None
        return state
