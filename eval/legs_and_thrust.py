"""Legs and thrusters together: the planners and trained policies (thrust-only and
legs-and-thrust) on the same seeded episodes, each episode with the least thrust energy any
controller could have spent in it (:mod:`wair_gym.evaluation.thrust_bound`) and what the legs did.

    python eval/legs_and_thrust.py --policy runs/residual runs/thrust_only --episodes 20 --out DIR

The planners run on ``--env`` (their leg residuals are zero, so on ``WairHuskyResidual-v1``
they are the thrust-only controllers they are on ``WairHusky-v1``); a policy runs on the
environment it was trained on, with the same ramp. Writes ``DIR/episodes.json`` (every
episode's metrics, bound and leg statistics), ``DIR/summary.json`` (means per controller) and
``DIR/config.json`` through :class:`wair_gym.runs.output_dir.OutputDir`, and prints one line per
controller.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli.flags import command_summary
from wair_gym.controllers import BASELINES, make_baseline
from wair_gym.controllers.base import Controller
from wair_gym.controllers.policy import PolicyController
from wair_gym.core.quantities import episodes_rule, mu_rule, seed_rule, slope_deg_rule
from wair_gym.evaluation.metrics import EpisodeMetrics, aggregate
from wair_gym.evaluation.thrust_bound import SlopeWindowRecorder
from wair_gym.runs.atomic import atomic_write_json
from wair_gym.runs.output_dir import OutputDir, OutputDirError

EXTRA = ("bound_N2s", "stepwise_bound_N2s", "window_s", "window_energy_N2s", "energy_over_bound", "mean_abs_residual_rad",
         "max_abs_residual_rad", "joint_torque_peak_frac", "pitch_error_deg", "body_height_m")
"""What an episode's row adds to the evaluation's metrics."""
SHOWN = ("success_rate", "thrust_energy", "bound_N2s", "stepwise_bound_N2s", "energy_over_bound", "min_normal_force_N",
         "mean_abs_residual_rad", "joint_torque_peak_frac", "pitch_error_deg", "body_height_m",
         "falls")


class WithoutLegs:
    """A legs-and-thrust policy with its leg residuals zeroed: what its thrust alone does."""

    def __init__(self, policy: Controller) -> None:
        self.policy = policy
        self.name = f"{getattr(policy, 'name', 'policy')} without legs"

    def reset(self, env: Any) -> None:
        self.policy.reset(env)

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        action = np.array(self.policy.act(obs, env), dtype=np.float32)
        action[env.n_thrust_actions:] = 0.0
        return action


def episode(env: gym.Env, controller: Controller, seed: int) -> dict[str, float]:
    """One seeded episode: the metrics, the window bound and the legs' statistics."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    controller.reset(base)
    metrics = EpisodeMetrics(base.dt)
    metrics.start(info)
    rec = SlopeWindowRecorder(env)
    rec.reset()
    n_res = base.n_residual_actions
    residual_abs: list[np.ndarray] = []
    pitch_err_deg: list[float] = []
    height_m: list[float] = []
    legs = np.asarray(base.index.leg_actuators).ravel()
    torque_limit_Nm = np.abs(base.model.actuator_forcerange[legs]).max(axis=1)
    torque_peak_frac = 0.0
    normal = np.array([-math.sin(base.ramp.slope_rad), 0.0, math.cos(base.ramp.slope_rad)])
    foot = np.array([base.ramp.slope_start_m, 0.0, 0.0])
    done = False
    while not done:
        action = controller.act(obs, base)
        obs, _, term, trunc, info = env.step(action)
        metrics.update(info)
        rec.step(info)
        if n_res:
            executed = np.clip(np.asarray(action, float)[-n_res:], -1.0, 1.0)
            residual_abs.append(np.abs(executed) * base.residual_limit_rad)
        torque_peak_frac = max(
            torque_peak_frac, float(np.max(np.abs(base.data.actuator_force[legs]) / torque_limit_Nm))
        )
        if rec.on_incline[-1]:
            # Posture on the incline: pitch against the slope-parallel reference (nose-up on the
            # incline is negative pitch) and the torso COM's height above the incline plane.
            pitch_err_deg.append(math.degrees(base.body_pitch_rad() + base.ramp.slope_rad))
            height_m.append(float((base.data.xipos[base.index.torso_body] - foot) @ normal))
        done = term or trunc
    row = metrics.summary()
    b = rec.bound()
    row.update({
        "bound_N2s": b.bound_N2s,
        "stepwise_bound_N2s": b.stepwise_bound_N2s,
        "window_s": b.duration_s,
        "window_energy_N2s": b.window_energy_N2s,
        "energy_over_bound": row["thrust_energy"] / b.bound_N2s if b.bound_N2s > 0 else math.nan,
        "mean_abs_residual_rad": float(np.mean(residual_abs)) if residual_abs else 0.0,
        "max_abs_residual_rad": float(np.max(residual_abs)) if residual_abs else 0.0,
        "joint_torque_peak_frac": torque_peak_frac,
        "pitch_error_deg": float(np.mean(pitch_err_deg)) if pitch_err_deg else math.nan,
        "body_height_m": float(np.mean(height_m)) if height_m else math.nan,
    })
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--out", default="results/legs_and_thrust")
    ap.add_argument("--env", default="WairHuskyResidual-v1", help="environment of the planners")
    ap.add_argument("--controller", nargs="*", default=["collocation", "mpc"], choices=BASELINES)
    ap.add_argument("--policy", nargs="*", default=[], help="wair-train run folders")
    ap.add_argument("--policy-kind", default="final")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--slope-deg", type=float, default=30.0)
    ap.add_argument("--mu", type=float, default=0.35)
    ap.add_argument("--without-legs", action="store_true",
                    help="also run every legs-and-thrust policy with its leg residuals zeroed")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    try:
        episodes_rule("--episodes", args.episodes)
        seed_rule("--seed", args.seed)
        slope_deg_rule("--slope-deg", args.slope_deg)
        mu_rule("--mu", args.mu)
        policies = {str(Path(p).resolve()): PolicyController(p, args.policy_kind)
                    for p in args.policy}
        for run, pol in policies.items():
            if pol.artefact is None:
                raise ValueError(f"--policy {run!r} has no safe artefact")
        out = OutputDir(args.out).open()
    except (ValueError, OutputDirError) as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    ramp = {"slope_deg": args.slope_deg, "mu": args.mu}
    runs: list[tuple[str, str, Controller]] = [(c, args.env, make_baseline(c))
                                               for c in args.controller]
    for run, pol in policies.items():
        assert pol.artefact is not None
        name = f"policy:{Path(run).name}:{args.policy_kind}"
        runs.append((name, pol.artefact.env_id, pol))
        if args.without_legs and gym.spec(pol.artefact.env_id).kwargs.get("leg_mode") == "trot_residual":
            runs.append((f"{name}:without_legs", pol.artefact.env_id, WithoutLegs(pol)))
    config: dict[str, Any] = {
        **{k: v for k, v in vars(args).items() if k not in ("out", "overwrite")},
        "policy": sorted(policies), "policy_weights": {r: p.weights_hash() for r, p in policies.items()},
    }
    with out:
        try:
            out.check_config(config, args.overwrite)
        except OutputDirError as exc:
            ap.exit(2, f"{ap.prog}: error: {exc}\n")
        episodes: dict[str, list[dict[str, float]]] = {}
        summary: dict[str, Any] = {}
        for name, env_id, ctrl in runs:
            env = gym.make(env_id, **ramp)
            rows = []
            for i in range(args.episodes):
                rows.append(episode(env, ctrl, args.seed + i))
                print(f"  {name} episode {i + 1}/{args.episodes}: energy "
                      f"{rows[-1]['thrust_energy']:.1f}, bound {rows[-1]['bound_N2s']:.1f}",
                      flush=True)
            env.close()
            episodes[name] = rows
            summary[name] = {"env_id": env_id, **aggregate(rows, EXTRA)}
            print(f"{name:40s} " + "  ".join(
                f"{m} {summary[name][m]['mean']:.3f}" for m in SHOWN), flush=True)
        atomic_write_json(out.staging / "episodes.json", episodes)
        atomic_write_json(out.staging / "summary.json", summary)
        out.commit(config)
    return 0


if __name__ == "__main__":
    sys.exit(main())
