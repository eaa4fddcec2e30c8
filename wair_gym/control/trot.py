"""The paper's scripted trot, run in closed loop in MuJoCo.

:class:`TrotController` turns the shared gait of :mod:`wair_gym.gait` into joint position targets
for the 12 PD servos, once per control step:

* Contact schedule from the gait (diagonal pairs alternate).
* At each liftoff the target foothold along the path is chosen with ``gait.select_foothold`` from
  the MEASURED hip position and body speed (the paper's velocity heuristic); the swing follows
  ``gait.swing_point`` from the liftoff point to that foothold.
* Stance feet stay where they touched down. Their targets are expressed in the frame of the body
  REFERENCE (``gait.body_reference``: pitch = -slope on the incline), moved at most
  ``max_tracking_error_m`` from the measured body, so as the reference moves on the stance legs
  push the body after it.
* Swing-foot targets are expressed in the measured body frame, so the foot lands where it was sent
  in the world whatever the body's tracking error.
* Foot-centre targets -> analytic IK -> joint targets. Two feedforward terms, both written as
  target offsets because the servos only take positions: the static stance torques that carry the
  weight (less the thrust) over kp, and (kd/kp) times the planned joint velocities.

Two additions the paper's frontal-plane-constrained simulation did not need, both because two
point feet on a diagonal give the stance legs no moment about the line through them, so the 3-D
robot tips about it unless the feet are placed right: footholds are shifted along the path so that
the diagonals pass under the COM's vertical projection (the gait centres them on the hips), and in
3-D the footholds across the path follow Raibert's placement on the measured sideways velocity.
In the sagittal model both reduce to the gait's own footholds except the shift along the path.

Works with both body modes of the scene (free torso or sagittal joints).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from wair_gym._validation import check_range
from wair_gym.control.kinematics import IKSolution, LegKinematics
from wair_gym.gait import TrotGait, rot_y
from wair_gym.model.names import ModelIndex
from wair_gym.model.poses import hold_targets, root_qpos
from wair_gym.model.thrusters import applied_wrench
from wair_gym.params import GRAVITY_MPS2, LEG_NAMES, HuskyParams


@dataclass(frozen=True)
class TrotControllerConfig:
    """Options of the closed-loop trot."""

    gravity_feedforward: bool = True
    """Add the static stance torque over kp to the stance joints' targets."""
    velocity_feedforward: bool = True
    """Add (kd/kp) times the planned joint velocity to the targets."""
    max_tracking_error_m: float = 0.03
    """The stance legs push the body towards the reference by at most this much at a time: the
    body frame of the stance targets is the measured centre plus the clipped error to the
    reference, so a body that lags (after a start from rest, or while slipping) is not asked to
    stretch its stance legs beyond their reach."""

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
    centre_footholds_on_com: bool = True
    """Shift every foothold along the path so the diagonal support lines pass under the COM's
    vertical projection (see :meth:`TrotController._foothold_shift_m`)."""

    def __post_init__(self) -> None:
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
        self._vel6 = np.zeros(6)
        # Plain-float copies of the ramp geometry: these are evaluated many times per step.
        self._incline_x_m = (self.ramp.slope_start_m, self.ramp.slope_end_x_m)
        self._tan_slope = math.tan(self.ramp.slope_rad)
        self._slope_normal = self.ramp.slope_normal
        self._flat_normal = np.array([0.0, 0.0, 1.0])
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
        """Joint position targets (4, 3) [HF, HS, K] per leg for the servos at time ``t_s``."""
        centre, rot, vel = self._measured_body(model, data)
        ref = self.gait.body_reference(t_s)
        rot_ref = rot_y(ref.pitch_rad)
        error = ref.centre_m - centre
        err_norm = float(np.linalg.norm(error))
        limit = self.config.max_tracking_error_m
        centre_ref = centre + (error if err_norm <= limit else error * (limit / err_norm))
        feet_body = np.zeros((len(LEG_NAMES), 3))
        stance_now = np.zeros(len(LEG_NAMES), dtype=bool)
        swing_down = np.zeros((len(LEG_NAMES), 3))
        swing_lift = np.zeros(len(LEG_NAMES))
        feet_vel_body = np.zeros((len(LEG_NAMES), 3))
        for leg in range(len(LEG_NAMES)):
            in_stance, start, end = self.gait.stance_interval(leg, t_s)
            stance_now[leg] = in_stance
            new_interval = start != self._interval_start_s[leg]
            if in_stance:
                if new_interval and not self._in_stance[leg]:
                    # Touchdown: hold the foot where it is (on the ground under it), so the
                    # stance leg does not drag the foot to a point it missed.
                    self._anchor_m[leg] = self._ground_below(self._foot_centre(data, leg))
                normal = self._normal_at(float(self._anchor_m[leg][0]))
                foot_w = self._anchor_m[leg] + self.foot_radius_m * normal
                feet_body[leg] = rot_ref.T @ (foot_w - centre_ref)
                feet_vel_body[leg] = -rot_ref.T @ ref.vel_mps
            else:
                if new_interval:
                    self._start_swing(data, leg, t_s, end, centre, rot, vel)
                u = (t_s - start) / (end - start)
                target = self._target_m[leg].copy()
                if self.config.lateral_update_in_swing:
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
                feet_vel_body[leg] = rot.T @ (dp / (span * (end - start)))
            self._in_stance[leg] = in_stance
            self._interval_start_s[leg] = start
        targets = np.zeros((len(LEG_NAMES), 3))
        for leg in range(len(LEG_NAMES)):
            sol = self.kinematics.inverse(leg, feet_body[leg])
            if not sol.reachable and not stance_now[leg] and swing_lift[leg] > 0.0:
                sol = self._lowered_swing(leg, feet_body[leg], swing_down[leg], swing_lift[leg])
            targets[leg] = sol.angles_rad
            self.reachable[leg] = sol.reachable
        if self.config.velocity_feedforward:
            targets = targets + self._velocity_feedforward(model, data, rot, feet_vel_body)
        if self.config.gravity_feedforward and stance_now.any():
            targets = targets + self._stance_feedforward(model, data, rot, stance_now)
        lo = model.actuator_ctrlrange[self.index.leg_actuators, 0]
        hi = model.actuator_ctrlrange[self.index.leg_actuators, 1]
        return np.clip(targets, lo, hi)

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
        travel = self.gait.body_path_length_m(t_touchdown_s) - self.gait.body_path_length_m(t_s)
        hip_s_touchdown = hip_s + travel + self._foothold_shift_m(t_touchdown_s)
        self._target_m[leg] = self.gait.select_foothold(leg, t_touchdown_s, hip_s_touchdown, speed)
        self._target_m[leg][1] = self._lateral_target_m(leg, centre, rot, vel, t_s, t_touchdown_s)

    def _foothold_shift_m(self, t_touchdown_s: float) -> float:
        """Shift of the footholds along the path that puts the diagonal support lines under the
        COM's vertical projection on the ground (0 unless ``centre_footholds_on_com``).

        The gait centres its footholds on the hips. With two point feet on a diagonal, any
        offset of the gravity line from that diagonal tips the robot about it, and the stance
        legs cannot stop it. The gravity line passes ``com_lead`` ahead of the diagonals'
        crossing and, on ground inclined by alpha, ``h tan(alpha)`` downhill of the COM's
        normal projection.
        """
        if not self.config.centre_footholds_on_com:
            return 0.0
        ground_rad = -self.gait.body_reference(t_touchdown_s).pitch_rad
        return self._com_lead_m - self._com_height_m * math.tan(ground_rad)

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
        self, model: mujoco.MjModel, data: mujoco.MjData, rot: np.ndarray, feet_vel_body: np.ndarray
    ) -> np.ndarray:
        """Target offsets (4, 3) that turn the servos' damping into damping about the planned
        motion: with target q + (kd/kp) qdot_des the torque is kp (q_des - q) + kd (qdot_des - qdot)
        instead of dragging against every planned joint motion."""
        idx = self.index
        offsets = np.zeros((len(LEG_NAMES), 3))
        for leg in range(len(LEG_NAMES)):
            site = idx.foot_sites[leg]
            mujoco.mj_jac(model, data, self._jac, None, data.site_xpos[site], model.site_bodyid[site])
            jac_body = rot.T @ self._jac[:, idx.leg_dof_adr[leg]]
            try:
                qdot = np.linalg.solve(jac_body, feet_vel_body[leg])
            except np.linalg.LinAlgError:
                continue  # singular leg (fully stretched): no feedforward this step
            offsets[leg] = self._kd_over_kp[leg] * qdot
        return offsets

    def _stance_feedforward(
        self, model: mujoco.MjModel, data: mujoco.MjData, rot: np.ndarray, stance: np.ndarray
    ) -> np.ndarray:
        """Target offsets (4, 3): joint torques over kp that make the stance feet carry the
        robot's weight less the thrust, without a net moment about the whole-body COM.

        The foot forces are parallel to the total ground force; their magnitudes are the
        least-squares balance of force and moment about the COM (the lever rule for two feet),
        clipped at zero because a foot cannot pull.
        """
        idx = self.index
        wrench = applied_wrench(model, data, idx)
        thrust_world = rot @ wrench[:3]
        thrust_moment_world = rot @ wrench[3:]
        total_mass = float(np.sum(model.body_mass))
        com = data.subtree_com[idx.torso_body]
        ground_force = np.array([0.0, 0.0, total_mass * GRAVITY_MPS2]) - thrust_world
        magnitude = float(np.linalg.norm(ground_force))
        if magnitude < 1e-9:
            return np.zeros((len(LEG_NAMES), 3))
        direction = ground_force / magnitude
        legs = np.flatnonzero(stance)
        points = np.array([self._ground_below(data.site_xpos[idx.foot_sites[leg]]) for leg in legs])
        # Rows: net force along `direction`, then the moment about the COM (the thrust moment at
        # the torso COM is carried over to the whole-body COM unchanged: it is a pure moment).
        # The force row is weighted far above the moment rows: the legs must carry the full
        # weight, and only the moment left over is balanced in the least-squares sense (two feet
        # cannot balance a moment about the line through them).
        a = np.vstack([1e3 * np.ones(legs.size), np.cross(points - com, direction).T])
        b = np.concatenate([[1e3 * magnitude], -thrust_moment_world])
        share = np.clip(np.linalg.lstsq(a, b, rcond=None)[0], 0.0, None)
        offsets = np.zeros((len(LEG_NAMES), 3))
        for k, leg in enumerate(legs):
            site = idx.foot_sites[leg]
            mujoco.mj_jac(model, data, self._jac, None, points[k], model.site_bodyid[site])
            # Static leg: tau + J^T f_ground = 0, so the servo must supply -J^T f.
            tau = -self._jac[:, idx.leg_dof_adr[leg]].T @ (share[k] * direction)
            offsets[leg] = tau / self._kp[leg]
        return offsets
