"""WairHusky-v0: thruster-assisted incline walking for Husky Carbon (the paper's task)."""

from __future__ import annotations

import math
import os
import sys
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from wair_gym._compiled.jit import first_use_notice
from wair_gym._compiled.mjnative import step_layout
from wair_gym.core.ground import distance_along_slope_m
from wair_gym.core.params import HuskyParams
from wair_gym.core.terrain import RampConfig, YawedRamp, check_ramp_yaw
from wair_gym.envs.batch import StepBatch, layout_placeholder
from wair_gym.envs.config import RENDER_MODES, WairHuskyConfig
from wair_gym.envs.contacts import FootContacts, FootContactSensor
from wair_gym.envs.randomization import DomainRandomization
from wair_gym.envs.rewards import REWARD_TERMS, RewardParams, RewardWeights, weights_vector
from wair_gym.envs.step_kernels import (
    PHYSICS_WARNING_IDS,
    PHYSICS_WARNINGS,
    POST_FIELDS,
    PRE_FIELDS,
    STEP_BAD_CONDIM,
    STEP_CONSTANTS,
    STEP_FELL,
    STEP_PHYSICS_ERROR,
    STEP_SUCCESS,
    THRUST_NOT_FINITE,
    THRUST_SATURATED,
    allocate_state,
    body_rpy_kernel,
    observation_bounds,
    observation_kernel,
    observation_noise_std,
    post_step_views,
    pre_step_views,
)
from wair_gym.gait.schedule import TrotConfig, TrotGait
from wair_gym.gait.trot import TrotController, TrotControllerConfig
from wair_gym.model.builder import build_model, differ_in_ground_only, move_ground
from wair_gym.model.names import ModelIndex
from wair_gym.model.thrusters import ThrustAllocator, applied_wrench

DISPLAY_VARIABLES: tuple[str, ...] = ("DISPLAY", "WAYLAND_DISPLAY")
"""What tells a Linux program where its display is; the viewer's GLFW aborts the process
without one."""


RESET_OPTIONS: tuple[str, ...] = ("mu", "ramp_yaw_deg", "slope_deg")
"""What ``reset(options=...)`` may set for one episode."""

MOVE_GROUND_IN_PLACE = True
"""An episode on another ramp moves the ground of the env's own model in place
(:func:`~wair_gym.model.builder.move_ground`: the same model to the bit as a compile) and builds
only the gait anew; False: it compiles the scene and rebuilds everything tied to it, as every
ramp change did before (``benchmarks/bench_reset.py`` and the tests run both ways)."""


def check_display() -> None:
    """A one-line ValueError when ``render_mode 'human'`` cannot open a window: on Linux, no
    display is named (macOS and Windows always have one)."""
    if sys.platform.startswith("linux") and not any(os.environ.get(v) for v in DISPLAY_VARIABLES):
        raise ValueError(
            "render_mode 'human' needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is "
            "set; use render_mode 'rgb_array' (wair-eval --video) or run under one (xvfb-run)"
        )


class WairHuskyEnv(gym.Env):
    r"""Husky Carbon walks up a slippery incline with the help of four ducted fans.

    ## Description
    The paper "Thruster-Assisted Incline Walking" in MuJoCo. Husky Carbon trots (the paper's
    gait: diagonal pairs, predefined footholds picked by a velocity heuristic, Bezier swings, body
    parallel to the ground) from a flat run-up onto an incline of ``slope_deg`` with Coulomb
    friction ``mu``. At 30 degrees and mu = 0.35 (the default) friction alone cannot hold the
    robot, since tan(30 deg) = 0.577 > 0.35: the policy must command thrust that keeps the stance
    feet's ground reaction forces inside their friction cones. The legs are driven by the scripted
    trot; in ``leg_mode="trot_residual"`` the policy also adds bounded offsets to its joint targets.

    ## Action Space
    A float32 ``Box(-1, 1)``; actions outside it are clipped, a NaN or infinite action is a
    ValueError. Action 0 means zero thrust and no leg residual.

    ``action_mode="wrench"``: the thrust wrench u_e = [f_t; m_t] at the body COM, in body axes,
    realised by the four EDFs (least-norm allocation; ``info["thrust_saturated"]`` when they cannot).

    | body_mode | index | meaning | scale |
    |---|---|---|---|
    | sagittal | 0, 1, 2 | f_x, f_z (N), m_y (N m) | ``force_limit_N``, ``force_limit_N``, ``moment_limit_Nm`` |
    | 3d | 0-5 | f_x, f_y, f_z (N), m_x, m_y, m_z (N m) | ``force_limit_N`` x3, ``moment_limit_Nm`` x3 |

    ``action_mode="edf"``: every EDF's thrust vector in body axes, 3 entries per EDF in the order
    FR, HR, FL, HL, each scaled by the EDF's maximum thrust and clipped to that norm
    (``info["thrust_saturated"]`` when one was). The planners' controllers reach it through
    ``ThrustAllocator.allocate_within_limits`` (:func:`wair_gym.controllers.base.thrust_action`),
    which keeps every EDF inside its limit.

    ``leg_mode="trot_residual"`` appends joint-target offsets, each scaled by
    ``residual_limit_rad``: HS and K of every leg in the sagittal body mode (8), HF, HS and K in
    3d (12), legs in the order FR, HR, FL, HL.

    ## Observation Space
    A float32 ``Box`` of what a real Husky could sense, each entry clipped to the bounds below:

    | index | meaning | unit | bounds |
    |---|---|---|---|
    | 0-2 | gravity direction in the body frame (unit vector) | - | ±1 |
    | 3-5 | body angular velocity, body frame (gyro) | rad/s | ±50 |
    | 6-8 | body linear velocity, body frame | m/s | ±20 |
    | 9-20 | joint positions, HF, HS, K per leg (FR, HR, FL, HL) | rad | ±pi |
    | 21-32 | joint velocities, same order | rad/s | ±100 |
    | 33-34 | gait phase as sin, cos | - | ±1 |
    | 35-38 | foot contact flags (FR, HR, FL, HL) | 0/1 | [0, 1] |
    | 39-(38+n) | previous action (n = action size) | - | ±1 |
    | last | commanded slope | rad | [0, pi/2] |

    The table is :data:`~wair_gym.envs.step_kernels.OBSERVATION`, where each group is declared
    once with its bounds and sensor noise. With domain randomisation's
    ``observation_noise_scale`` the sensed entries (0-32) carry zero-mean Gaussian noise of that
    scale times their declared ``noise_std``; the ground friction is never observed.

    ## Rewards
    reward = sum of ``weight * term`` over the terms below (the weights of ``reward_version``,
    see Version History, with any entries of ``reward_weights`` replaced; every weighted term is
    in ``info["reward_terms"]`` and they sum exactly to the reward):

    - ``progress``: metres gained along the slope tangent by the COM in the step.
    - ``posture``: (pitch - pitch_ref)^2 + roll^2 times dt; pitch_ref is the slope-parallel pitch.
    - ``friction_cone``: sum over stance feet of max(0, |f_t| / (mu f_n) - margin)^2 / (1 - margin)^2
      times dt, from the MuJoCo contact force in the contact frame. MuJoCo clamps friction to the
      cone and slips instead of violating it, so the term fires above ``cone_margin`` < 1.
    - ``foot_slip``: metres slid by stance feet in the step (contact-point tangential speed x dt).
    - ``normal_force``: sum over planned stance feet of max(0, f_min - f_n) / f_min times dt.
    - ``thrust_effort``: the paper's J = 1/2 w1 |f_t|^2 + 1/2 w2 |m_t|^2 on the applied wrench
      (normalised by ``RewardParams``' scales) times dt.
    - ``fall``: 1 on the step the robot falls.
    - ``lateral_slip`` (reward version v2 on): metres the COM drifted across the walking
      direction in the step, |v_y| x dt.
    - ``yaw_rate`` (v2 on): the torso's yaw rate squared times dt.
    - ``roll`` (v3 on): roll^2 times dt, on top of ``posture``'s (a cross-slope rolls the body).
    - ``edf_limit`` (v3 on): sum over EDFs of max(0, command fraction - edf_margin)^2 /
      (1 - edf_margin)^2 times dt: zero while every fan is commanded under ``edf_margin`` (0.9)
      of its limit, 1 per fan-second at it.

    A term a version does not have (weight None) is neither summed nor reported. The terms are
    small compiled functions in :mod:`wair_gym.envs.rewards`, evaluated for a whole batch of
    robots after the step; adding one is its function there, declared with ``reward_term``
    (weight and version), and a line in its listing (``weighted_terms_kernel``). What they read
    is the step's declared state (``ROBOT_STATE`` in :mod:`wair_gym.envs.step_kernels`): a new
    quantity is one entry there and the line of the post-step that writes it. The terms compile
    apart from the step: editing them recompiles only them; weights and constants given at run
    time compile nothing.

    ## Starting State
    Standing in the gait's initial pose on the flat run-up (body-centre path length
    ``TrotConfig.start_path_length_m`` before the foot of the incline), joints perturbed by
    uniform noise of ``reset_noise_scale`` rad; domain randomisation sampled if enabled.

    ## Episode End
    - terminated, fall: torso height above the ground under it below ``min_body_height_m``, roll or
      pitch error above ``max_tilt_deg``, or the torso touches the ground.
    - terminated, success: the COM has gone ``success_distance_m`` along the slope
      (``info["is_success"]``).
    - terminated, physics error: MuJoCo raised an instability warning (it silently resets the state
      on bad accelerations) or the state is not finite; ``info["physics_error"] = True`` and the
      observation is the last finite one.
    - truncated: the time limit of ``register(max_episode_steps=...)``.

    ## Info
    ``reward_terms``, ``distance_along_slope_m``, ``foot_slip_m`` (cumulative stance slip),
    ``mu_eff`` (4,), ``normal_force_N`` (4,), ``thrust_wrench`` (applied, body frame, 6-D:
    N and N m), ``thrust_saturated``, ``edf_command_fraction`` (4,: each EDF's commanded thrust
    norm over its limit, FR, HR, FL, HL), ``physics_error``, ``is_success``, ``fell``, ``time_s``.

    ## Arguments
    A :class:`~wair_gym.envs.config.WairHuskyConfig` (``WairHuskyEnv(config)``), or its fields as
    keyword arguments (what ``gymnasium.make`` passes; both together: the keywords replace the
    config's fields). Every value is checked before anything is built.
    ``slope_deg`` (30), ``mu`` (0.35), ``slope_start_m`` (1.0), ``slope_length_m`` (3.0),
    ``ramp_yaw_deg`` (0; 3-D only: the ramp turned about the vertical through its foot point so
    that its fall line points that many degrees from the walking direction +x, towards +y for a
    positive yaw; the walk along +x then climbs a cross-slope too, see
    :class:`~wair_gym.core.terrain.YawedRamp`; ``slope_deg`` stays the fall line's inclination, the
    distance is measured along the walking line's profile and the trot keeps the body level
    across it), ``body_mode`` ("sagittal" | "3d"), ``action_mode`` ("wrench" | "edf"), ``leg_mode`` ("trot" |
    "trot_residual"), ``control_period_s`` (0.02), ``frame_skip`` (None: from the period),
    ``reward_version`` ("v0"; the -v1 ids pass "v1"; "v2" adds the turned-ramp terms, "v3" roll
    and the fans' limits),
    ``reward_weights`` (mapping of term -> weight replacing the version's, None removing a term;
    unknown names are an error), ``reward_params``,
    ``success_distance_m`` (1.5, the paper's planned travel), ``domain_randomization`` (a task
    name, "nominal", "robust" or "robust3d" (3-D: the ramp's yaw drawn too), a mapping or a
    :class:`~wair_gym.envs.randomization.DomainRandomization`: ground, robot, pushes and sensor
    noise, all drawn from the env's seeded generator), ``params`` (:class:`HuskyParams`), ``trot`` (:class:`TrotConfig`),
    ``centre_footholds_on_com`` (None: on for the 3-D body; False: along the path the trot steps
    on the gait's planned footholds, those the collocation plan assumes, instead of moving them
    so that its diagonal support lines cross the ground force's line of action through the COM;
    see :class:`~wair_gym.gait.trot.TrotControllerConfig`),
    ``thrust_to_weight`` (overrides params), ``residual_limit_rad`` (0.2), ``reset_noise_scale``
    (0.01), ``render_mode`` (None | "rgb_array" | "human"), ``width``/``height`` (480 x 360).

    ## Speed
    The per-step work (thrust allocation, the trot controller, contacts, the quantities the
    rewards need, observation) runs in numba-compiled kernels; the first use of an installation
    compiles them (announced on the terminal, then cached on disk: ``wair_gym._compiled.jit``). Where it can (see ``wair_gym._compiled.mjnative``) one compiled call does the whole
    step, MuJoCo's C ``mj_step`` included; elsewhere, or with the environment variable
    ``WAIR_GYM_NATIVE_STEP=0``, the step calls ``mujoco.mj_step`` between two compiled calls,
    with identical results. The env is a batch of one robot of :mod:`wair_gym.envs.batch`, the
    same step that :class:`~wair_gym.envs.vector.WairHuskyVectorEnv` runs for many robots
    (``gymnasium.make_vec``; much faster per robot). ``benchmarks/bench_vec.py`` measures both
    against bare MuJoCo physics.

    ## Version History
    - WairHusky3D-v3: v2's robot and the reward of version v3: v2's terms plus ``roll`` and
      ``edf_limit``, for the 3-D robust task (``domain_randomization="robust3d"``: the robust
      task on a ramp turned 0-30 deg per episode). On a turned ramp the failures are a rolled
      body and fans at their limit, which v2's reward does not price. Physics, spaces and
      termination are v2's; v2 and the other ids are bit for bit as before (golden rollouts).
    - WairHusky3D-v2: the 3-D body with v1's reward, whose trot steps on the footholds the
      collocation plan assumes (``centre_footholds_on_com=False``) on a 1 cm grid
      (``trot=TrotConfig(foothold_spacing_m=0.01)``; passing ``trot`` replaces it). The v0/v1 3-D
      trot moves each foothold along the path (by whole steps of its 5 cm grid) so that its support lines cross the line of action of the ground force; the
      plan's thrust moments hold the roll about those lines for footholds where the feet are not,
      and the open-loop 3-D plan fell at the foot of the incline. With the plan's footholds it
      climbs the headline; the MPC climbs with either trot. The sagittal ids have no such rule and no v2.
    - Reward version v2 (``reward_version="v2"``; no id has it yet): v1's reward and the terms
      ``lateral_slip`` and ``yaw_rate``, for ramps turned from the walk. The registered ids'
      observations, rewards and infos are bit for bit as before (golden rollouts).
    - v1: the reward values efficiency the way the paper does. The thrust-effort term (the
      paper's J) weighs -20 instead of -0.2 (``REWARD_VERSIONS``), so an efficient climb's
      thrust costs a sizeable part of its progress reward instead of a negligible one: under v0, PPO
      fine-tuning of a cloned policy raised its thrust energy with nothing to stop it. Spaces,
      dynamics, termination and the other terms are v0's.
    - The 3-D ids' trot (``body_mode="3d"``, v0 and v1 alike) later changed without a version
      bump: its diagonal support lines follow the line of action of the ground force (weight
      less the applied thrust) through the COM instead of the COM's vertical projection. Two
      diagonal feet make no moment about the line through them, so with thrust the old rule
      tipped the robot under a steady forward thrust. The sagittal ids are bit for bit as before. Then, again without a
      bump, the support lines also follow that line of action across the path (a thrust with a
      sideways part, as plans on a ramp turned from the walk have), and ``ramp_yaw_deg`` came;
      the sagittal ids are still bit for bit as before.
    - v0: first release. The compiled per-step path came later without a version bump: it gives
      the same observations, rewards and infos (to floating-point round-off, tested); so did the
      single-call native step after it (bit for bit, tested against the bindings path), and the
      batched step after that (bit for bit against the previous release on recorded rollouts of
      every env kind).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": list(RENDER_MODES), "render_fps": 50}
    CONFIG: ClassVar[type[WairHuskyConfig]] = WairHuskyConfig
    """The typed config this environment is built from (its fields are its arguments)."""

    def __init__(self, config: WairHuskyConfig | None = None, **kwargs: Any) -> None:
        # Everything is checked (the config's own rules) before anything is built.
        first_use_notice()
        self.config = c = WairHuskyConfig.from_kwargs(config, kwargs)
        self._kwargs = c.as_kwargs()
        self._centre_footholds_on_com = c.centre_footholds_on_com
        self._ramp_yaw_deg = float(c.ramp_yaw_deg)
        self.ramp = c.ramp()
        p = c.params if c.params is not None else HuskyParams()
        if c.thrust_to_weight is not None:
            p = p.replace(thrust_to_weight=c.thrust_to_weight)
        self.params = p
        self._base_ramp = self.ramp
        self._base_ramp_yaw_deg = self._ramp_yaw_deg
        self.weights = RewardWeights.from_mapping(c.reward_weights, c.reward_version)
        self.reward_params = c.reward_params if c.reward_params is not None else RewardParams()
        self.randomization = DomainRandomization.from_mapping(c.domain_randomization)
        self.body_mode = c.body_mode
        self.action_mode = c.action_mode
        self.leg_mode = c.leg_mode
        self.success_distance_m = float(c.success_distance_m)
        self.residual_limit_rad = float(c.residual_limit_rad)
        self.reset_noise_scale = float(c.reset_noise_scale)
        self.min_body_height_m = float(c.min_body_height_m)
        self.max_tilt_rad = math.radians(c.max_tilt_deg)
        self.render_mode = c.render_mode
        if self.render_mode == "human":
            check_display()  # one line here, not an abort inside GLFW at the first frame
        self.width, self.height = int(c.width), int(c.height)

        self._trot_config = c.trot if c.trot is not None else TrotConfig()
        self._build_scene(self.ramp)
        dt = float(self.model.opt.timestep)
        self.frame_skip = (
            c.frame_skip if c.frame_skip is not None else max(1, round(c.control_period_s / dt))
        )
        self.dt = self.frame_skip * dt
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        self.allocator = ThrustAllocator(self.params)
        self.force_limit_N = self.params.max_total_thrust_N
        self.moment_limit_Nm = self.allocator.max_moment_Nm

        n_wrench = 3 if c.body_mode == "sagittal" else 6
        self._n_thrust = n_wrench if c.action_mode == "wrench" else 12
        if c.leg_mode == "trot_residual":
            self._residual_joints = (
                np.array([[1, 2]] * 4) if c.body_mode == "sagittal" else np.array([[0, 1, 2]] * 4)
            )
        else:
            self._residual_joints = np.zeros((4, 0), dtype=int)
        self._n_residual = int(self._residual_joints.size)
        n_act = self._n_thrust + self._n_residual
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self._obs_low, self._obs_high = observation_bounds(n_act)
        self._obs_size = self._obs_low.shape[0]
        self.observation_space = spaces.Box(self._obs_low, self._obs_high, dtype=np.float32)
        self._noise_std = observation_noise_std(n_act, self.randomization.observation_noise_scale)
        self._noisy = bool(self._noise_std.any())
        # The compiled observation clips in float64 against the float32 bounds, as np.clip did.
        self._obs_low64 = self._obs_low.astype(np.float64)
        self._obs_high64 = self._obs_high.astype(np.float64)
        self._action_shape = self.action_space.shape
        self._edf_mode = c.action_mode == "edf"
        self._sagittal = c.body_mode == "sagittal"
        self._pseudo_inverse = self.allocator.pseudo_inverse
        self._max_thrust_per_edf_N = float(self.params.max_thrust_per_edf_N)

        self._mu = self.ramp.mu
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None
        # The step's state, declared once (ROBOT_STATE): what the compiled step reads and writes.
        self._state = allocate_state({
            "action": n_act, "edfs": len(self.index.thrust_actuators),
            "legs": len(self.index.foot_geoms), "warnings": len(PHYSICS_WARNINGS),
        })
        self._terms = np.zeros(len(REWARD_TERMS))
        self._constants = np.zeros((), dtype=STEP_CONSTANTS)
        self._native = step_layout() is not None
        self._layout = layout_placeholder()
        self._reset_state()
        self._bind_views()
        # The step's arrays become row 0 of a batch of one (a vector env re-attaches its robots).
        StepBatch(1).attach(self, 0)

    @property
    def weights(self) -> RewardWeights:
        """Weight of every reward term."""
        return self._weights

    @weights.setter
    def weights(self, value: RewardWeights) -> None:
        self._weights = value
        # The terms of this reward, with their columns among the computed ones (REWARD_TERMS).
        self._reported_terms = [(REWARD_TERMS.index(n), n) for n in value.weighted]
        self._store_vector("_weights_vec", weights_vector(value))

    @property
    def reward_params(self) -> RewardParams:
        """Constants of the reward terms."""
        return self._reward_params

    @reward_params.setter
    def reward_params(self, value: RewardParams) -> None:
        self._reward_params = value
        self._store_vector("_reward_params_record", value.as_record())

    @property
    def _contacts(self) -> FootContacts:
        """The foot contacts of the last step (views of the arrays the step writes)."""
        return FootContacts(*(self._state[name] for name in FootContacts._fields))

    def _store_vector(self, name: str, values: np.ndarray) -> None:
        """Set the array attribute ``name``; once it exists, in place (the step's view table
        holds it)."""
        if hasattr(self, name):
            getattr(self, name)[...] = values
        else:
            setattr(self, name, values)

    @property
    def n_thrust_actions(self) -> int:
        """Action entries that command thrust (the first ones)."""
        return self._n_thrust

    @property
    def n_residual_actions(self) -> int:
        """Action entries that offset the trot's joint targets (the last ones; 0 in ``trot``)."""
        return self._n_residual

    @property
    def time_s(self) -> float:
        """Simulated time since the last reset (the gait's clock)."""
        return self._time_s

    def body_pitch_rad(self) -> float:
        """Measured body pitch (rotation about +y; nose-up on the incline is negative)."""
        return self.body_rpy_rad()[1]

    def body_rpy_rad(self) -> tuple[float, float, float]:
        """Measured torso roll, pitch and yaw (Z-Y-X Euler angles, the HROM's convention)."""
        return body_rpy_kernel(self.data.xmat, self.index.torso_body)

    def config_dict(self) -> dict[str, Any]:
        """Every argument of this environment, resolved (what its config hash covers)."""
        # The version only names a set of weights; the resolved weights below are what counts
        # (so a v0 env's hash is the same as before versions existed).
        skip = ("render_mode", "width", "height", "reward_version")
        cfg = {k: v for k, v in self._kwargs.items() if k not in skip}
        if cfg["ramp_yaw_deg"] == 0.0:  # recorded only when turned: earlier hashes hold
            del cfg["ramp_yaw_deg"]
        if cfg["centre_footholds_on_com"] is None:  # likewise, recorded only when set
            del cfg["centre_footholds_on_com"]
        cfg["params"] = self.params.to_dict()
        cfg["trot"] = self.gait.config.to_dict()
        # The terms of this reward only: a term a version does not have is not part of its hash.
        cfg["reward_weights"] = {k: v for k, v in self.weights.as_dict().items() if v is not None}
        cfg["reward_params"] = self.reward_params.as_dict(self.weights.weighted)
        cfg["domain_randomization"] = self.randomization.as_dict()
        cfg["frame_skip"] = self.frame_skip
        cfg["timestep_s"] = float(self.model.opt.timestep)
        return cfg

    # --- helpers ---
    def _build_scene(self, ramp: RampConfig) -> None:
        """Compile the scene for ``ramp`` (turned by ``ramp_yaw_deg``: :attr:`ground`) and
        everything tied to its model and ground."""
        self.ramp = ramp
        self.ground = YawedRamp(ramp, self._ramp_yaw_deg)
        self.model = build_model(self.params, self.ground, self.body_mode)
        self.data = mujoco.MjData(self.model)
        self.index = ModelIndex.from_model(self.model)
        self.gait = TrotGait(self.params, self.ground, self._trot_config)
        self.trot = TrotController(
            self.model, self.params, self.gait,
            TrotControllerConfig(centre_footholds_on_com=self._centre_footholds_on_com),
        )
        # Nominal model values that domain randomisation perturbs and every reset restores.
        self._nominal = {
            "geom_friction": self.model.geom_friction.copy(),
            "body_mass": self.model.body_mass.copy(),
            "body_inertia": self.model.body_inertia.copy(),
            "actuator_gear": self.model.actuator_gear.copy(),
            "actuator_dynprm": self.model.actuator_dynprm.copy(),
        }
        self._is_torso_geom = self.model.geom_bodyid == self.index.torso_body
        self._contact_sensor = FootContactSensor(
            self.model, self.index.foot_geoms, self.index.ground_geoms
        )
        idx = self.index
        self._thrust_ctrl = np.ascontiguousarray(idx.thrust_actuators.ravel())
        self._leg_ctrl = np.ascontiguousarray(idx.leg_actuators.ravel())
        self._leg_qpos = np.ascontiguousarray(idx.leg_qpos_adr.ravel())
        self._leg_dof = np.ascontiguousarray(idx.leg_dof_adr.ravel())
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None

    def _change_ramp(self, ramp: RampConfig, yaw_deg: float) -> None:
        """The scene of ``ramp`` turned by ``yaw_deg`` for the coming episode. Where only the
        ground differs (:func:`~wair_gym.model.builder.differ_in_ground_only`; always so for
        the slopes, yaws and friction a reset draws), its geoms are moved in place on the env's
        model, which stays the same object with the same MjData (its views stay valid), and the
        gait on the new ground is handed to the trot; otherwise the scene is compiled anew. The
        view tables are bound again either way: the gait's arrays are new."""
        ground = YawedRamp(ramp, yaw_deg)
        if MOVE_GROUND_IN_PLACE and differ_in_ground_only(self.params, self.ground, ground):
            move_ground(self.model, self.data, ground)
            # The nominal model values now hold the new ground's friction.
            geoms = self.index.ground_geoms
            self._nominal["geom_friction"][geoms] = self.model.geom_friction[geoms]
            self._ramp_yaw_deg, self.ramp, self.ground = yaw_deg, ramp, ground
            self.gait = TrotGait(self.params, ground, self._trot_config)
            self.trot.use_gait(self.gait)
        else:
            self._ramp_yaw_deg = yaw_deg
            self._build_scene(ramp)
        self._bind_views()

    def _bind_views(self) -> None:
        """Gather what the step hands its kernels (see step_kernels): MjData's arrays that never
        move (every buffer outside the arena; contacts and constraint forces live in the arena
        and are fetched per step), what is fixed for the scene and the env's own arrays that the
        kernels update. Whatever replaces one of these arrays must call this again."""
        d, m, idx, sensor = self.data, self.model, self.index, self._contact_sensor
        gait, trot_arrays, trot_state = self.trot.kernel_arrays()
        self._pre_views = pre_step_views(
            gait, trot_arrays, trot_state, self.trot.mj_views(m, d),
            pseudo_inverse=self._pseudo_inverse, ctrl=d.ctrl, thrust_ctrl=self._thrust_ctrl,
            residual_joints=self._residual_joints, leg_ctrl=self._leg_ctrl,
            **{name: self._state[name] for name in PRE_FIELDS if name in self._state},
        )
        self._post_views = post_step_views(
            gait, m, d, leg_of_geom=sensor.leg_of_geom, is_ground=sensor.is_ground,
            is_torso=self._is_torso_geom, foot_geoms=sensor.foot_geoms,
            geom_bodyid=sensor.geom_bodyid, body_rootid=sensor.body_rootid,
            thrust_actuators=idx.thrust_actuators, edf_sites=idx.edf_sites,
            leg_qpos_adr=self._leg_qpos, leg_dof_adr=self._leg_dof, obs_low=self._obs_low64,
            obs_high=self._obs_high64,
            **{name: self._state[name] for name in POST_FIELDS if name in self._state},
        )
        self._store_vector("_pre_table", self._pre_views.table)
        self._store_vector("_post_table", self._post_views.table)
        layout = step_layout() if self._native else None
        if layout is not None:
            self._layout[:] = layout.vector(m, d)
        self._torso_xfrc = d.xfrc_applied[idx.torso_body, :3]
        self._torso_xipos = d.xipos[idx.torso_body]
        self._slope_rad = float(self.ramp.slope_rad)
        self._torso_body, self._gyro_adr = int(idx.torso_body), int(idx.gyro_adr)
        self._linvel_adr = int(idx.linvel_adr)
        self._bind_step_constants()

    def _scenario_for_reset(self, options: dict[str, Any] | None) -> tuple[RampConfig, float]:
        """The ramp of the coming episode and its yaw: ``options`` override the constructor's
        slope, friction and ramp yaw for this episode; otherwise the slope and the yaw are
        sampled if randomised (in that order, the yaw only when it is), else the constructor's."""
        opts = dict(options or {})
        unknown = set(opts) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(
                f"reset options {sorted(unknown)} are unknown; allowed: {', '.join(RESET_OPTIONS)}"
            )
        slope = opts.get("slope_deg")
        if slope is None and self.randomization.slope_deg is not None:
            slope = float(self.np_random.uniform(*self.randomization.slope_deg))
        if slope is None:
            slope = self._base_ramp.slope_deg
        yaw = opts.get("ramp_yaw_deg")
        if yaw is None and self.randomization.ramp_yaw_deg is not None:
            yaw = float(self.np_random.uniform(*self.randomization.ramp_yaw_deg))
        if yaw is None:
            yaw = self._base_ramp_yaw_deg
        yaw = check_ramp_yaw("reset option ramp_yaw_deg", yaw, self.body_mode)
        mu = opts.get("mu", self._base_ramp.mu)
        return self._base_ramp.replace(slope_deg=float(slope), mu=float(mu)), yaw

    def _reset_state(self) -> None:
        # The step's state is reset in place (the view tables hold it; made once, in __init__).
        # MjData's reset clears every EDF command, hence edf_command_fraction too.
        for array in self._state.values():
            array[...] = 0
        self._time_s = 0.0
        self._foot_slip_m = 0.0
        self._last_obs = np.zeros(self._obs_size, dtype=np.float32)
        self._push_steps_left = 0
        self._push_force = np.zeros(3)
        self._thrust_gain = 1.0
        self._terms[:] = 0.0
        self._distance_now_m = float("nan")

    def _warning_counts(self) -> np.ndarray:
        return self.data.warning.number[PHYSICS_WARNING_IDS].astype(np.int64)

    def _distance_m(self) -> float:
        """Distance of the torso COM along the slope (the step kernel's rule)."""
        p = self._torso_xipos
        return float(distance_along_slope_m(self.gait.arrays.gp, float(p[0]), float(p[2])))

    def _apply_randomization(self) -> None:
        m, nom, r, rng = self.model, self._nominal, self.randomization, self.np_random
        m.geom_friction[:] = nom["geom_friction"]
        m.body_mass[:] = nom["body_mass"]
        m.body_inertia[:] = nom["body_inertia"]
        m.actuator_gear[:] = nom["actuator_gear"]
        m.actuator_dynprm[:] = nom["actuator_dynprm"]
        self._mu = self.ramp.mu
        if r.friction_mu is not None:
            self._mu = float(rng.uniform(*r.friction_mu))
            m.geom_friction[self.index.ground_geoms, 0] = self._mu
        if r.body_mass_scale is not None:
            s = float(rng.uniform(*r.body_mass_scale))
            m.body_mass[self.index.torso_body] *= s
            m.body_inertia[self.index.torso_body] *= s
        if r.thrust_gain_scale is not None:
            self._thrust_gain = float(rng.uniform(*r.thrust_gain_scale))
            m.actuator_gear[self.index.thrust_actuators.ravel(), :] *= self._thrust_gain
        if r.edf_time_constant_s is not None:
            tau = float(rng.uniform(*r.edf_time_constant_s))
            m.actuator_dynprm[self.index.thrust_actuators.ravel(), 0] = max(tau, 1e-4)

    def _observation(self) -> np.ndarray:
        d, idx = self.data, self.index
        contacts = (
            self._contacts.in_contact if self._contacts is not None else np.zeros(4, dtype=bool)
        )
        return observation_kernel(
            d.xmat, idx.torso_body, d.sensordata, idx.gyro_adr, idx.linvel_adr, d.qpos, d.qvel,
            self._leg_qpos, self._leg_dof, 2.0 * math.pi * self.gait.phase(self._time_s),
            contacts, self._state["prev_action"], self.ramp.slope_rad, self._obs_low64, self._obs_high64,
        )

    # --- gymnasium API ---
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        ramp, yaw_deg = self._scenario_for_reset(options)
        if ramp != self.ramp or yaw_deg != self._ramp_yaw_deg:
            self._change_ramp(ramp, yaw_deg)
        self._reset_state()
        self._apply_randomization()
        self._bind_step_constants()  # the friction may be new
        mujoco.mj_resetData(self.model, self.data)
        self.trot.reset(self.model, self.data)
        if self.reset_noise_scale > 0.0:
            adr = self.index.leg_qpos_adr.ravel()
            self.data.qpos[adr] += self.np_random.uniform(
                -self.reset_noise_scale, self.reset_noise_scale, size=adr.size
            )
        mujoco.mj_forward(self.model, self.data)
        self._state["warnings_seen"][:] = self._warning_counts()
        self._distance_now_m = self._distance_m()
        for field, value in zip(self._contacts, self._contact_sensor.read(self.data), strict=True):
            field[...] = value
        # The thrust MuJoCo applies in this state: the trot's next step needs it.
        self._state["thrust_wrench"][:] = applied_wrench(self.model, self.data, self.index)
        obs = self._sensed(self._observation())
        self._last_obs = obs
        return obs, self._info(np.zeros(6), False, False, False, False, dict.fromkeys(self.weights.weighted, 0.0))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != self._action_shape:
            raise ValueError(
                f"action must have shape {self.action_space.shape}, got {np.shape(action)}"
            )
        if self.randomization.push_force_N is not None:
            # The push draws random numbers: a bad action is refused before it changes them.
            if not np.isfinite(a).all():
                raise ValueError(f"action must be finite, got {a.tolist()}")
            self._push()
        # Nothing between the last step (or reset) and here recomputes the kinematics, so the
        # distance measured then is the distance now (and the progress terms add up exactly).
        # The thrust wrench applied in the current state was read then too (the trot's input).
        b, i = self._batch, self._row
        b.action[i], b.time_s[i], b.distance_m[i], b.active[i] = a, self._time_s, self._distance_now_m, True
        b.run(i, i + 1)
        thrust_status = int(b.thrust_status[i])
        if thrust_status == THRUST_NOT_FINITE:
            raise ValueError(f"action must be finite, got {a.tolist()}")
        b.finish(i, i + 1)
        out = (int(b.status[i]), float(b.slip_m[i]), b.obs[i], float(b.distance_after_m[i]))
        status = self._advance(*out)
        saturated = thrust_status == THRUST_SATURATED
        if status & STEP_PHYSICS_ERROR:
            # The state is not trustworthy; report it and keep the last finite observation.
            terms = dict.fromkeys(self.weights.weighted, 0.0)
            info = self._info(np.zeros(6), saturated, True, False, False, terms)
            return self._last_obs.copy(), 0.0, True, False, info
        fell = bool(status & STEP_FELL)
        success = bool(status & STEP_SUCCESS)
        values = self._terms.tolist()
        terms = {name: values[k] for k, name in self._reported_terms}
        reward = float(sum(terms.values()))
        info = self._info(self._state["thrust_wrench"].copy(), saturated, False, success, fell, terms)
        if self.render_mode == "human":
            self.render()
        return self._last_obs, reward, bool(fell or success), False, info

    def _advance(self, status: int, slip_m: float, obs: np.ndarray, distance_m: float) -> int:
        """Take in the step kernel's outputs (status bits, stance slip, observation, distance
        after the step): the clock, the distance, the cumulative slip and the last observation
        (kept as it was after a physics error). Returns the status."""
        self._time_s += self.dt
        self._distance_now_m = distance_m
        if status & STEP_PHYSICS_ERROR:
            return status
        if status & STEP_BAD_CONDIM:
            raise ValueError("foot contacts must have condim 3")
        self._foot_slip_m += slip_m
        self._last_obs = self._sensed(obs)
        return status

    def _sensed(self, obs: np.ndarray) -> np.ndarray:
        """``obs`` as the robot's sensors read it: with domain randomisation's sensor noise
        (drawn from the env's seeded ``np_random``), kept inside the observation bounds."""
        if not self._noisy:
            return obs.copy()
        noisy = obs + self.np_random.normal(0.0, 1.0, obs.shape) * self._noise_std
        return np.clip(noisy, self._obs_low, self._obs_high).astype(np.float32)

    def _bind_step_constants(self) -> None:
        """The step's constants of this episode (``STEP_CONSTANTS``, by name)."""
        c = self._constants
        values = {
            "frame_skip": self.frame_skip, "n_thrust": self._n_thrust,
            "edf_mode": self._edf_mode, "sagittal": self._sagittal,
            "force_limit_N": self.force_limit_N, "moment_limit_Nm": self.moment_limit_Nm,
            "max_thrust_per_edf_N": self._max_thrust_per_edf_N,
            "residual_limit_rad": self.residual_limit_rad, "slope_rad": self._slope_rad,
            "mu": self._mu, "dt_s": self.dt,
            "min_body_height_m": self.min_body_height_m, "max_tilt_rad": self.max_tilt_rad,
            "success_distance_m": self.success_distance_m, "torso_body": self._torso_body,
            "gyro_adr": self._gyro_adr, "linvel_adr": self._linvel_adr,
        }
        for name in STEP_CONSTANTS.names:  # a field without a value is a KeyError here
            c[name] = values[name]

    def _push(self) -> None:
        """Domain randomisation's pushes: maybe start one, and apply the current one (or none)
        to the torso for this step."""
        r = self.randomization
        if self._push_steps_left == 0 and self.np_random.uniform() < r.push_probability:
            mag = float(self.np_random.uniform(*r.push_force_N))
            lo, hi = (0.0, 2.0 * math.pi) if r.push_direction_deg is None else (
                math.radians(r.push_direction_deg[0]), math.radians(r.push_direction_deg[1]))
            ang = float(self.np_random.uniform(lo, hi))  # one draw either way: the same stream
            self._push_force = mag * np.array([math.cos(ang), math.sin(ang), 0.0])
            if self.body_mode == "sagittal":
                self._push_force[1] = 0.0
            self._push_steps_left = max(1, round(r.push_duration_s / self.dt))
        if self._push_steps_left > 0:
            self._torso_xfrc[:] = self._push_force
            self._push_steps_left -= 1
        else:
            self._torso_xfrc[:] = 0.0

    def _info(
        self,
        wrench: np.ndarray,
        saturated: bool,
        physics_error: bool,
        success: bool,
        fell: bool,
        terms: dict[str, float],
    ) -> dict[str, Any]:
        # ``wrench`` is a fresh array: the info keeps it, and owns copies of the others.
        c = self._contacts
        mu_eff = c.mu_eff.copy() if c is not None else np.zeros(4)
        normal = c.normal_force_N.copy() if c is not None else np.zeros(4)
        stance = self._state["stance"].copy()
        return {
            "reward_terms": terms,
            "distance_along_slope_m": self._distance_now_m if not physics_error else float("nan"),
            "foot_slip_m": self._foot_slip_m,
            "mu_eff": mu_eff,
            "normal_force_N": normal,
            "thrust_wrench": wrench,
            "thrust_saturated": bool(saturated),
            "edf_command_fraction": self._state["edf_command_fraction"].copy(),
            "physics_error": bool(physics_error),
            "is_success": bool(success),
            "stance_feet": stance,
            "mu": self._mu,
            "fell": bool(fell),
            "time_s": self._time_s,
        }

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to make().")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = self.index.torso_body
            cam.distance = 2.0
            cam.azimuth = 90.0
            cam.elevation = -10.0
            self._renderer.update_scene(self.data, camera=cam)
            return self._renderer.render().copy()
        if self._viewer is None:
            check_display()
            from mujoco import viewer

            self._viewer = viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_viewer"] = None
        # Views into this MjData; the unpickled env binds its own.
        for key in ("_pre_views", "_post_views", "_torso_xfrc", "_torso_xipos", "_batch"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        StepBatch(1).attach(self, 0)  # binds the views
