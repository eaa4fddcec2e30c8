"""The paper's scripted trot, run in closed loop in MuJoCo.

:class:`TrotController` turns the shared gait of :mod:`wair_gym.gait` into targets for the 12 PD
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
  :func:`~wair_gym.control.stance.stance_forces` splits it into foot forces inside each foot's
  friction cone (with a margin), so when friction cannot give it all the body lags instead of the
  feet sliding. Each stance leg then needs the torques tau = bias - J^T f, which a position
  servo delivers from the target q + (tau + kd qdot) / kp.
* A swing foot that lands in the last part of its swing becomes a stance foot where it landed;
  a stance foot that has not yet touched reaches for the ground below it.

Two additions the paper's frontal-plane-constrained simulation did not need, both because two
point feet on a diagonal give the stance legs no moment about the line through them, so the 3-D
robot tips about it unless the feet are placed right: in 3-D the footholds are shifted along the
path so that the diagonals pass under the COM's vertical projection, and the footholds across the
path follow Raibert's placement on the measured sideways velocity.

Works with both body modes of the scene (free torso or sagittal joints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from wair_gym._validation import check_choice, check_range
from wair_gym.control.kinematics import IKSolution, LegKinematics
from wair_gym.control.stance import StanceForceConfig, stance_forces
from wair_gym.gait import TrotGait
from wair_gym.model.names import ModelIndex
from wair_gym.model.poses import hold_targets, root_qpos
from wair_gym.model.thrusters import applied_wrench
from wair_gym.params import GRAVITY_MPS2, LEG_NAMES, HuskyParams
from wair_gym.rotations import rot_y

FOOTHOLD_SOURCES: tuple[str, ...] = ("measured", "plan")

_REACH_INTO_GROUND_M = 0.005
"""A stance foot not yet touching aims this far into the ground, so that it does touch."""


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs tens of microseconds per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of a rotation matrix."""
    cos_a = min(max(0.5 * (float(np.trace(r)) - 1.0), -1.0), 1.0)
    angle = math.acos(cos_a)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = math.sin(angle)
    if s < 1e-9:
        return 0.5 * v  # small angles (the near-pi case does not occur in walking)
    return v * (0.5 * angle / s)


def _composite_inertia(data: mujoco.MjData, bodies: np.ndarray) -> np.ndarray:
    """(3, 3) rotational inertia of the bodies about their subtree COM, world axes.

    MuJoCo's ``cinert`` holds each body's inertia about the COM of its kinematic tree, so the
    whole robot's inertia is their sum."""
    c = data.cinert[bodies].sum(axis=0)
    return np.array([[c[0], c[3], c[4]], [c[3], c[1], c[5]], [c[4], c[5], c[2]]])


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
    """Shift every foothold along the path so the diagonal support lines pass under the COM's
    vertical projection (see :meth:`TrotController._foothold_shift_m`). None: only for the free
    (3-D) body, which would tip about the line through two diagonal feet; the sagittal body
    cannot tip that way, and its stance forces balance the pitch."""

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
    frequency). The sagittal climbs work from 150 to 1600; the free body, balanced on a diagonal
    pair of point feet, needs the stiff end to hold its roll and yaw."""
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
    """Pitch (rotation about world +y) of a body rotation matrix, from its x axis."""
    return math.atan2(-float(rot[2, 0]), float(rot[0, 0]))


class TrotController:
    """Closed-loop trot of the MuJoCo Husky Carbon.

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
        self.gait = gait
        self.ramp = gait.ramp
        self.config = config if config is not None else TrotControllerConfig()
        self.index = ModelIndex.from_model(model)
        self.kinematics = LegKinematics(params)
        self.foot_radius_m = params.foot_radius_m
        self._sagittal_hips_m = params.sagittal_hip_positions_m()
        self._kp = model.actuator_gainprm[self.index.leg_actuators, 0].copy()
        # Where the diagonals of the gait's hip-symmetric footholds cross (mean hip-sagittal x)
        # and how high the torso COM rides above the ground along its normal.
        self._com_lead_m = float(params.com_offset_m[0] - np.mean(self._sagittal_hips_m[:, 0]))
        self._com_height_m = float(gait.body_height_m + params.com_offset_m[2])
        # A position servo's bias is -kp q - kv qdot: biasprm[2] holds -kv.
        self._kd_over_kp = -model.actuator_biasprm[self.index.leg_actuators, 2] / self._kp
        self._jac = np.zeros((3, model.nv))
        self._jac_com = np.zeros((3, model.nv))
        self._vel6 = np.zeros(6)
        # Plain-float copies of the ramp geometry: these are evaluated many times per step.
        self._incline_x_m = (self.ramp.slope_start_m, self.ramp.slope_end_x_m)
        self._tan_slope = math.tan(self.ramp.slope_rad)
        self._slope_normal = self.ramp.slope_normal
        self._flat_normal = np.array([0.0, 0.0, 1.0])
        self._leg_of_foot_geom = {int(g): leg for leg, g in enumerate(self.index.foot_geoms)}
        self._ground_geoms = {int(g) for g in self.index.ground_geoms}
        self._subtree_bodies = np.flatnonzero(model.body_rootid == self.index.torso_body)
        self._centre_on_com = (
            self.index.body_mode == "3d"
            if self.config.centre_footholds_on_com is None
            else bool(self.config.centre_footholds_on_com)
        )
        self._total_mass_kg = float(np.sum(model.body_mass[self._subtree_bodies]))
        self._clear()

    def _clear(self) -> None:
        n = len(LEG_NAMES)
        self._in_stance = np.ones(n, dtype=bool)
        self._interval_start_s = np.full(n, -np.inf)
        self._anchor_m = np.zeros((n, 3))
        self._liftoff_m = np.zeros((n, 3))
        self._target_m = np.zeros((n, 3))
        self.reachable = np.ones(n, dtype=bool)
        """(4,) whether each leg's last foot target was inside its workspace and joint limits."""
        self._early_touchdown = np.zeros(n, dtype=bool)
        self.last_stance_forces_N = np.zeros((n, 3))
        """(4, 3) ground forces the stance feet were last asked for (world; zero for others)."""
        self._last_call_s = -math.inf

    # --- geometry helpers ---
    def _normal_at(self, x: float) -> np.ndarray:
        """RampConfig.normal_at, for a float."""
        lo, hi = self._incline_x_m
        return self._slope_normal if lo <= x <= hi else self._flat_normal

    def _height_m(self, x: float) -> float:
        """RampConfig.height_m, for a float."""
        lo, hi = self._incline_x_m
        return (min(max(x, lo), hi) - lo) * self._tan_slope

    def _ground_below(self, point: np.ndarray) -> np.ndarray:
        """Ground contact point under a foot centre (off the centre by the radius along the
        normal, then onto the surface)."""
        n = self._normal_at(float(point[0]))
        p = np.asarray(point, dtype=float) - self.foot_radius_m * n
        return np.array([p[0], p[1], self._height_m(p[0])])

    def _measured_body(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body-centre position, rotation and linear velocity (world)."""
        idx = self.index
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, idx.torso_site, self._vel6, 0)
        rot = data.xmat[idx.torso_body].reshape(3, 3).copy()
        return data.xpos[idx.torso_body].copy(), rot, self._vel6[3:].copy()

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
        data.ctrl[idx.leg_actuators] = hold_targets(model, data, idx)
        mujoco.mj_forward(model, data)
        if self.config.start_moving:
            self._set_start_velocity(model, data, ref.vel_mps)
        self._clear()
        for leg in range(len(LEG_NAMES)):
            self._anchor_m[leg] = self._ground_below(self._foot_centre(data, leg))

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

    def joint_targets(self, model: mujoco.MjModel, data: mujoco.MjData, t_s: float) -> np.ndarray:
        """Joint position targets (4, 3) [HF, HS, K] per leg for the servos at time ``t_s``.

        Called once per control step; the time since the previous call is taken as the time
        the targets will be held.
        """
        cfg = self.config
        n = len(LEG_NAMES)
        centre, rot, vel = self._measured_body(model, data)
        omega = self._vel6[:3].copy()  # world angular velocity, from the same query
        contact = self._feet_in_contact(data)
        hold_s = t_s - self._last_call_s if 0.0 < t_s - self._last_call_s < 1.0 else 0.0
        self._last_call_s = t_s
        feet_body = np.zeros((n, 3))
        feet_vel_body = np.zeros((n, 3))
        swing_down = np.zeros((n, 3))
        swing_lift = np.zeros(n)
        stance_now = np.zeros(n, dtype=bool)
        early = np.zeros(n, dtype=bool)
        for leg in range(n):
            in_stance, start, end = self.gait.stance_interval(leg, t_s)
            stance_now[leg] = in_stance
            new_interval = start != self._interval_start_s[leg]
            self._interval_start_s[leg] = start
            if in_stance:
                if new_interval and not self._in_stance[leg]:
                    # Touchdown: hold the foot where it is (on the ground under it), so the
                    # stance leg does not drag the foot to a point it missed.
                    self._anchor_m[leg] = self._ground_below(self._foot_centre(data, leg))
                self._in_stance[leg] = True
                # Until it touches, reach for the ground a little into it, the foot held still
                # in the world so that it does not land sliding; the force fit takes over once
                # it touches.
                normal = self._normal_at(float(self._anchor_m[leg][0]))
                foot_w = self._anchor_m[leg] + (self.foot_radius_m - _REACH_INTO_GROUND_M) * normal
                feet_body[leg] = rot.T @ (foot_w - centre)
                feet_vel_body[leg] = rot.T @ (-vel - _cross3(omega, foot_w - centre))
                continue
            self._in_stance[leg] = False
            if new_interval:
                self._start_swing(data, leg, t_s, end, centre, rot, vel)
                self._early_touchdown[leg] = False
            u = (t_s - start) / (end - start)
            if contact[leg] and (self._early_touchdown[leg] or u >= cfg.early_touchdown_fraction):
                # Landed before the schedule's touchdown: from here on a stance foot, held where
                # it landed, instead of being dragged along the ground to the end of its curve.
                if not self._early_touchdown[leg]:
                    self._anchor_m[leg] = self._ground_below(self._foot_centre(data, leg))
                    self._early_touchdown[leg] = True
                early[leg] = True
                continue
            target = self._target_m[leg].copy()
            if cfg.lateral_update_in_swing:
                target[1] = self._lateral_target_m(leg, centre, rot, vel, t_s, end)
            p = self.gait.swing_point(self._liftoff_m[leg], target, u)
            n0 = self._normal_at(float(self._liftoff_m[leg][0]))
            n1 = self._normal_at(float(self._target_m[leg][0]))
            normal = (1.0 - u) * n0 + u * n1
            normal = normal / np.linalg.norm(normal)
            foot_w = p + self.foot_radius_m * normal
            feet_body[leg] = rot.T @ (foot_w - centre)
            swing_down[leg] = rot.T @ normal
            swing_lift[leg] = max(float(p[2] - self._height_m(p[0])) * normal[2], 0.0)
            du = 1e-3
            dp = self.gait.swing_point(self._liftoff_m[leg], target, min(u + du, 1.0)) - (
                self.gait.swing_point(self._liftoff_m[leg], target, max(u - du, 0.0))
            )
            span = min(u + du, 1.0) - max(u - du, 0.0)
            # The leg moves the foot relative to the body, which moves too: without the body's
            # velocity here the foot would land moving with the body.
            foot_vel_w = dp / (span * (end - start))
            feet_vel_body[leg] = rot.T @ (foot_vel_w - vel - _cross3(omega, foot_w - centre))
        pushing = (stance_now | early) & contact
        targets = np.zeros((n, 3))
        for leg in np.flatnonzero(~pushing):
            sol = self.kinematics.inverse(leg, feet_body[leg])
            if not sol.reachable and not stance_now[leg] and swing_lift[leg] > 0.0:
                sol = self._lowered_swing(leg, feet_body[leg], swing_down[leg], swing_lift[leg])
            if not sol.reachable and not stance_now[leg] and self._below_ground(
                centre + rot @ self.kinematics.foot_position(leg, sol.angles_rad)
            ):
                foot_now = rot.T @ (self._foot_centre(data, leg) - centre)
                sol = self._partial_swing(leg, foot_now, feet_body[leg])
            targets[leg] = sol.angles_rad
            self.reachable[leg] = sol.reachable
        if cfg.velocity_feedforward:
            targets += self._velocity_feedforward(model, data, rot, feet_vel_body, hold_s, pushing)
        self.last_stance_forces_N = np.zeros((n, 3))
        if pushing.any():
            targets[pushing] = self._stance_force_targets(
                model, data, t_s, centre, rot, omega, pushing, hold_s
            )[pushing]
            self.reachable[pushing] = True
        lo = model.actuator_ctrlrange[self.index.leg_actuators, 0]
        hi = model.actuator_ctrlrange[self.index.leg_actuators, 1]
        return np.clip(targets, lo, hi)

    def _feet_in_contact(self, data: mujoco.MjData) -> np.ndarray:
        """(4,) bool: each foot sphere touches a ground geom."""
        touching = np.zeros(len(LEG_NAMES), dtype=bool)
        for c in range(data.ncon):
            con = data.contact[c]
            for g, other in ((int(con.geom1), int(con.geom2)), (int(con.geom2), int(con.geom1))):
                leg = self._leg_of_foot_geom.get(g)
                if leg is not None and other in self._ground_geoms:
                    touching[leg] = True
        return touching

    def _body_wrench_request(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        t_s: float,
        centre: np.ndarray,
        rot: np.ndarray,
        omega: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(wrench (6,) the ground must apply to the robot about its COM, the COM (3,)), world
        frame: weight less thrust, plus the body feedback towards the gait's reference.

        The commanded COM acceleration is the reference's plus PD terms on the body-centre error
        (clipped to ``max_tracking_error_m``) and velocity error; the commanded angular
        acceleration is the reference's pitch acceleration plus PD terms on the attitude error.
        """
        cfg = self.config
        idx = self.index
        ref = self.gait.body_reference(t_s)
        com = data.subtree_com[idx.torso_body].copy()
        # The velocity fed back is the whole robot's COM velocity: the swing legs' motion moves
        # the torso to and fro but not the COM, and feeding that back would ask the ground for
        # forces the legs' motion does not need.
        mujoco.mj_jacSubtreeCom(model, data, self._jac_com, idx.torso_body)
        vel = self._jac_com @ data.qvel
        acc_ref, pitch_acc_ref = self.gait.body_acceleration(t_s)
        e_p = ref.centre_m - centre
        n_p = float(np.linalg.norm(e_p))
        if n_p > cfg.max_tracking_error_m:
            e_p *= cfg.max_tracking_error_m / n_p
        e_v = ref.com_vel_mps - vel
        n_v = float(np.linalg.norm(e_v))
        if n_v > cfg.max_velocity_error_mps:
            e_v *= cfg.max_velocity_error_mps / n_v
        acc = acc_ref + cfg.body_stiffness_per_s2 * e_p + cfg.body_damping_per_s * e_v
        # Attitude error as a rotation vector (world axes) from the measured to the reference
        # body orientation; the reference has no roll or yaw.
        e_r = _rotation_vector(rot_y(ref.pitch_rad) @ rot.T)
        omega_ref = np.array([0.0, ref.pitch_rate_radps, 0.0])
        alpha = (
            np.array([0.0, pitch_acc_ref, 0.0])
            + cfg.attitude_stiffness_per_s2 * e_r
            + cfg.attitude_damping_per_s * (omega_ref - omega)
        )
        inertia = _composite_inertia(data, self._subtree_bodies)
        thrust = applied_wrench(model, data, idx)
        f_thrust = rot @ thrust[:3]
        m_thrust = rot @ thrust[3:] + _cross3(data.xipos[idx.torso_body] - com, f_thrust)
        force = self._total_mass_kg * (acc + np.array([0.0, 0.0, GRAVITY_MPS2])) - f_thrust
        moment = inertia @ alpha - m_thrust
        return np.concatenate([force, moment]), com

    def _stance_force_targets(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        t_s: float,
        centre: np.ndarray,
        rot: np.ndarray,
        omega: np.ndarray,
        pushing: np.ndarray,
        hold_s: float,
    ) -> np.ndarray:
        """Servo targets (4, 3) (rows of ``pushing`` legs only) that make the stance feet in
        contact push with the fitted stance forces.

        A stance leg is a torque source: tau = bias - J^T f (its static torque for the ground
        force f, plus the gravity and velocity terms of its own links). A position servo gives
        kp (target - q) - kd qdot, so the target q + qdot h/2 + (tau + kd qdot) / kp yields tau on
        average over the hold time h of the target, while the joint moves with the velocity
        qdot that keeps the foot still on the ground.
        """
        idx = self.index
        wrench, com = self._body_wrench_request(model, data, t_s, centre, rot, omega)
        legs = np.flatnonzero(pushing)
        points = np.array([self._ground_below(self._foot_centre(data, leg)) for leg in legs])
        normals = np.array([self._normal_at(float(p[0])) for p in points])
        fit = stance_forces(
            points, normals, com, wrench, self.ramp.mu, self.config.stance_force,
            sagittal=idx.body_mode == "sagittal",
        )
        targets = np.zeros((len(LEG_NAMES), 3))
        for k, leg in enumerate(legs):
            site = idx.foot_sites[leg]
            mujoco.mj_jac(model, data, self._jac, None, points[k], model.site_bodyid[site])
            dofs = idx.leg_dof_adr[leg]
            tau = data.qfrc_bias[dofs] - self._jac[:, dofs].T @ fit.forces_N[k]
            q = data.qpos[idx.leg_qpos_adr[leg]]
            # The joint velocity that keeps the contact point still (J_leg qdot cancels the
            # point's velocity from everything else): the servo's damping then acts on the
            # foot's sliding only.
            jac_leg = self._jac[:, dofs]
            try:
                qdot = data.qvel[dofs] - np.linalg.solve(jac_leg, self._jac @ data.qvel)
            except np.linalg.LinAlgError:
                qdot = data.qvel[dofs]  # singular leg (fully stretched): keep its velocity
            kd = self._kd_over_kp[leg] * self._kp[leg]
            targets[leg] = q + 0.5 * hold_s * qdot + (tau + kd * qdot) / self._kp[leg]
            self.last_stance_forces_N[leg] = fit.forces_N[k]
        return targets

    def _below_ground(self, foot_centre_m: np.ndarray) -> bool:
        """True if a foot sphere at this centre (world) would sink into the ground."""
        p = np.asarray(foot_centre_m, dtype=float)
        depth = self._height_m(float(p[0])) - (float(p[2]) - self.foot_radius_m)
        return depth * self._normal_at(float(p[0]))[2] > 0.0

    def _partial_swing(
        self, leg: int, foot_now_body: np.ndarray, target_body: np.ndarray
    ) -> IKSolution:
        """IK of the furthest reachable point on the segment from the foot's current position to
        its swing target (body frame), used when neither the target nor the ground below it can
        be reached and the target's clamped angles would put the foot into the ground: the foot
        gets as far as the joints allow at its current clearance instead of being dragged.
        """
        best = self.kinematics.inverse(leg, foot_now_body)
        if not best.reachable:
            return best
        lo, hi = 0.0, 1.0  # fraction of the way to the target: lo reachable, hi not
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            sol = self.kinematics.inverse(leg, foot_now_body + mid * (target_body - foot_now_body))
            if sol.reachable:
                lo, best = mid, sol
            else:
                hi = mid
        return IKSolution(best.angles_rad, False, "swing target beyond reach; partial step")

    def _lowered_swing(
        self, leg: int, foot_body: np.ndarray, normal_body: np.ndarray, lift_m: float
    ) -> IKSolution:
        """IK of the highest reachable point between a swing target and the ground below it.

        Near its front edge the leg's workspace is low (the HS joint limit stops the femur from
        swinging further forward), so a swing apex can lie outside it; lowering the foot along
        the ground normal keeps the step's progress and gives up clearance only.
        """
        lo, hi = 0.0, lift_m  # lowering by hi is known reachable only once checked
        best = self.kinematics.inverse(leg, foot_body - hi * normal_body)
        if not best.reachable:
            return best
        for _ in range(8):  # lift resolved to 1/256 of the apex height
            mid = 0.5 * (lo + hi)
            sol = self.kinematics.inverse(leg, foot_body - mid * normal_body)
            if sol.reachable:
                hi, best = mid, sol
            else:
                lo = mid
        return best

    def _start_swing(
        self,
        data: mujoco.MjData,
        leg: int,
        t_s: float,
        t_touchdown_s: float,
        centre: np.ndarray,
        rot: np.ndarray,
        vel: np.ndarray,
    ) -> None:
        """Liftoff: remember where the foot leaves from and pick its foothold with the paper's
        velocity heuristic on the measured body state."""
        self._liftoff_m[leg] = self._ground_below(self._foot_centre(data, leg))
        normal = self._normal_at(float(centre[0]))
        tangent = np.array([normal[2], 0.0, -normal[0]])
        speed = float(vel @ tangent)
        pitch = body_pitch_rad(rot)
        hip = centre + rot @ self._sagittal_hips_m[leg]
        hip_s = self.gait.ground_path_length_below_m(hip, pitch)
        # Until touchdown the stance legs carry the body along the reference, so the hip advances
        # by the reference's displacement; the measured speed drives the heuristic itself.
        if self.config.foothold_source == "plan":
            # The plan's foothold for the hip where it will really be: the reference hip at
            # touchdown, moved back by how far the measured hip trails the reference now.
            lag = self.gait.hip_path_length_m(leg, t_s) - hip_s
            hip_s_touchdown = (
                self.gait.hip_path_length_m(leg, t_touchdown_s) - lag
                + self._foothold_shift_m(leg, t_touchdown_s)
            )
            self._target_m[leg] = self.gait.select_foothold(
                leg, t_touchdown_s, hip_s_touchdown, self.gait.config.speed_mps
            )
        else:
            travel = self.gait.body_path_length_m(t_touchdown_s) - self.gait.body_path_length_m(t_s)
            hip_s_touchdown = hip_s + travel + self._foothold_shift_m(leg, t_touchdown_s)
            self._target_m[leg] = self.gait.select_foothold(
                leg, t_touchdown_s, hip_s_touchdown, speed
            )
        self._target_m[leg][1] = self._lateral_target_m(leg, centre, rot, vel, t_s, t_touchdown_s)

    def _foothold_shift_m(self, leg: int, t_touchdown_s: float) -> float:
        """Shift of ``leg``'s foothold along the path that puts the diagonal support lines under
        the COM's vertical projection on the ground (0 unless footholds are centred on the COM,
        see ``centre_footholds_on_com``).

        With two point feet on a diagonal, any offset of the gravity line from that diagonal
        tips the free robot about it, and the stance legs cannot stop it. The gravity line
        passes ``com_lead`` ahead of the hips' diagonals' crossing and, on ground inclined by
        alpha, ``h tan(alpha)`` downhill of the COM's normal projection; the gait's own posture
        shift (:meth:`TrotGait.lean_shift_m`) already moves the foothold part of the way.
        """
        if not self._centre_on_com:
            return 0.0
        t_mid_s = t_touchdown_s + 0.5 * self.gait.config.stance_duration_s
        ground_rad = -self.gait.body_reference(t_mid_s).pitch_rad
        support = self._com_lead_m - self._com_height_m * math.tan(ground_rad)
        return support - self.gait.lean_shift_m(leg, t_mid_s)

    def _lateral_target_m(
        self,
        leg: int,
        centre: np.ndarray,
        rot: np.ndarray,
        vel: np.ndarray,
        t_s: float,
        t_touchdown_s: float,
    ) -> float:
        """World y of a foothold across the path (3-D trot): Raibert's placement about the hip,
        y_hip(touchdown) + v_y T_stance / 2 + k_v v_y + k_p (y - y_ref). Two point feet give the
        stance legs no moment about the diagonal support line, so this placement is what catches
        the body's sideways tipping. In the sagittal model y and v_y are zero and this is the
        gait's own foothold line."""
        cfg = self.config
        half = 0.5 * self.gait.config.stance_duration_s
        vy = float(vel[1])
        hip_y = float((centre + rot @ self._sagittal_hips_m[leg])[1])
        return (
            hip_y
            + vy * (t_touchdown_s - t_s)
            + vy * half
            + cfg.lateral_velocity_gain_s * vy
            + cfg.lateral_position_gain * float(centre[1])
        )

    def _velocity_feedforward(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        rot: np.ndarray,
        feet_vel_body: np.ndarray,
        hold_s: float,
        skip: np.ndarray,
    ) -> np.ndarray:
        """Target offsets (4, 3) for the planned joint velocities qdot_des (legs in ``skip``
        get none): with target q_des + (kd/kp + h/2) qdot_des, held for h seconds, the torque
        is on average kp (q_des(t) - q) + kd (qdot_des - qdot) for the moving q_des(t), instead
        of dragging against every planned joint motion and lagging it by half a hold."""
        idx = self.index
        offsets = np.zeros((len(LEG_NAMES), 3))
        for leg in range(len(LEG_NAMES)):
            if skip[leg]:
                continue
            site = idx.foot_sites[leg]
            mujoco.mj_jac(model, data, self._jac, None, data.site_xpos[site], model.site_bodyid[site])
            jac_body = rot.T @ self._jac[:, idx.leg_dof_adr[leg]]
            try:
                qdot = np.linalg.solve(jac_body, feet_vel_body[leg])
            except np.linalg.LinAlgError:
                continue  # singular leg (fully stretched): no feedforward this step
            offsets[leg] = (self._kd_over_kp[leg] + 0.5 * hold_s) * qdot
        return offsets
