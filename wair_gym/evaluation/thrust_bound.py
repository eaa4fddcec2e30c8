"""The least thrust energy an episode could have spent, from what the robot did in it.

:func:`wair_gym.core.statics.thrust_energy_lower_bound_N2s` holds over any window in which every
ground contact lies on the incline. :class:`SlopeWindowRecorder` finds that window in a MuJoCo
episode (the last stretch of control steps, up to the episode's end, with every foot past the
foot of the incline and no contact with the flat run-up or the plateau), measures the whole
robot's COM velocity at both ends of it and the thrust energy spent inside it, and applies the
bound. Before the window some feet stand on the flat, whose cone holds the weight without
thrust, so nothing is owed there.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from wair_gym.core.statics import thrust_energy_lower_bound_N2s


@dataclass(frozen=True)
class SlopeWindowBound:
    """One episode's window on the incline, the bound over it and what was spent in it."""

    window_start_s: float
    """Episode time at which the window begins (every contact on the incline from then on)."""
    duration_s: float
    """Length of the window (0 if the robot never stood on the incline alone)."""
    velocity_change_mps: tuple[float, float]
    """Change of the whole robot's COM velocity over the window, up the slope and along the
    outward normal."""
    mass_kg: float
    """Total mass of the MuJoCo model (body and legs), the mass Newton's law moves."""
    bound_N2s: float
    """The least integral of |f_t|^2 dt over the window that any controller could spend."""
    stepwise_bound_N2s: float
    """The same bound summed over the window's control steps, each with its own velocity
    change: the least this motion (its COM accelerations as they happened) could have cost.
    At least ``bound_N2s`` (Cauchy-Schwarz); the gap is what the motion's unevenness costs."""
    window_energy_N2s: float
    """What this episode spent in the window (the metric's sum restricted to it)."""
    mean_thrust_N: tuple[float, float]
    """Time-mean thrust over the window in slope axes: up the slope, into it."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "window_start_s": self.window_start_s,
            "duration_s": self.duration_s,
            "velocity_change_mps": list(self.velocity_change_mps),
            "mass_kg": self.mass_kg,
            "bound_N2s": self.bound_N2s,
            "stepwise_bound_N2s": self.stepwise_bound_N2s,
            "window_energy_N2s": self.window_energy_N2s,
            "mean_thrust_N": list(self.mean_thrust_N),
        }


class SlopeWindowRecorder:
    """Records, after every control step of one episode, whether every contact lies on the
    incline, the COM velocity of the whole robot and the applied thrust in world axes."""

    def __init__(self, env: Any) -> None:
        base = env.unwrapped
        if base.ground.yaw_deg != 0.0:
            raise ValueError(
                f"the slope-window bound holds on an unturned incline; this env's ramp is turned "
                f"{base.ground.yaw_deg:g} deg from the walk (ramp_yaw_deg must be 0)"
            )
        self._base = base
        self._model = base.model
        # A scratch copy: the COM velocity is computed from qpos and qvel without touching the
        # simulation's own data (mj_forward there would change its warm start).
        self._scratch = mujoco.MjData(self._model)
        self._jacp = np.zeros((3, self._model.nv))
        flat, incline, plateau = (int(g) for g in base.index.ground_geoms)
        self._off_incline = {flat, plateau}
        self._incline = incline
        self._foot_geoms = [int(g) for g in base.index.foot_geoms]
        self._foot_radius_m = float(base.params.foot_radius_m)
        self.on_incline: list[bool] = []
        self.com_velocity: list[np.ndarray] = []
        self.thrust_world_N: list[np.ndarray] = []
        self.time_s: list[float] = []

    def reset(self) -> None:
        """Start a new episode (records the state after the reset as the first sample)."""
        self.on_incline.clear()
        self.com_velocity.clear()
        self.thrust_world_N.clear()
        self.time_s.clear()
        self._sample(np.zeros(3))

    def step(self, info: dict[str, Any]) -> None:
        """Record the state after a step whose ``info`` carried the applied thrust."""
        f_body = np.asarray(info["thrust_wrench"], float)[:3]
        rot = self._base.data.xmat[self._base.index.torso_body].reshape(3, 3)
        self._sample(rot @ f_body)

    def _sample(self, thrust_world_N: np.ndarray) -> None:
        d = self._base.data
        ramp = self._base.ramp
        feet_past = all(
            d.geom_xpos[g][0] >= ramp.slope_start_m + self._foot_radius_m for g in self._foot_geoms
        )
        off = any(
            int(d.contact.geom1[i]) in self._off_incline or int(d.contact.geom2[i]) in self._off_incline
            for i in range(d.ncon)
        )
        self.on_incline.append(bool(feet_past and not off))
        s = self._scratch
        s.qpos[:], s.qvel[:] = d.qpos, d.qvel
        mujoco.mj_kinematics(self._model, s)
        mujoco.mj_comPos(self._model, s)
        mujoco.mj_jacSubtreeCom(self._model, s, self._jacp, 0)
        self.com_velocity.append(self._jacp @ s.qvel)
        self.thrust_world_N.append(np.asarray(thrust_world_N, float))
        self.time_s.append(float(self._base.time_s))

    def bound(self) -> SlopeWindowBound:
        """The bound over the episode's last all-on-incline stretch of samples."""
        ramp = self._base.ramp
        mass = float(self._model.body_subtreemass[0])
        dt = float(self._base.dt)
        flags = np.asarray(self.on_incline, bool)
        # Sample k is the state after step k (sample 0 after the reset); the window runs from
        # the first sample of the trailing run of True flags to the last sample.
        n = len(flags)
        k0 = n
        while k0 > 0 and flags[k0 - 1]:
            k0 -= 1
        steps = n - 1 - k0
        if k0 >= n or steps < 1:
            return SlopeWindowBound(
                self.time_s[-1], 0.0, (0.0, 0.0), mass, 0.0, 0.0, 0.0, (0.0, 0.0)
            )
        tangent = np.array([np.cos(ramp.slope_rad), 0.0, np.sin(ramp.slope_rad)])
        normal = np.array([-np.sin(ramp.slope_rad), 0.0, np.cos(ramp.slope_rad)])
        dv = self.com_velocity[-1] - self.com_velocity[k0]
        # The thrust of step k acts between samples k - 1 and k.
        f = np.asarray(self.thrust_world_N[k0 + 1:])
        duration = steps * dt
        dv_slope = (float(dv @ tangent), float(dv @ normal))
        bound = thrust_energy_lower_bound_N2s(mass, ramp.slope_deg, ramp.mu, duration, dv_slope)
        v = np.asarray(self.com_velocity[k0:])
        dv_steps = np.diff(v, axis=0)
        stepwise = sum(
            thrust_energy_lower_bound_N2s(
                mass, ramp.slope_deg, ramp.mu, dt, (float(d @ tangent), float(d @ normal))
            )
            for d in dv_steps
        )
        mean_f = f.mean(axis=0)
        return SlopeWindowBound(
            window_start_s=self.time_s[k0],
            duration_s=duration,
            velocity_change_mps=dv_slope,
            mass_kg=mass,
            bound_N2s=bound,
            stepwise_bound_N2s=float(stepwise),
            window_energy_N2s=float(np.einsum("ij,ij->", f, f) * dt),
            mean_thrust_N=(float(mean_f @ tangent), float(-(mean_f @ normal))),
        )
