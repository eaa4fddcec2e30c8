"""Decision time: a policy's step against the 3-D MPC's re-solve, side by side in one run.

On ``WairHusky3D-v3`` at the headline (30 deg, friction 0.35) the MPC drives the episode of
seed 0, and every call of its ``act`` is timed: the calls that re-plan are its re-solves
(measuring the state, the receding-horizon collocation solve warm-started from the previous
plan, the plan's thrust for now); the others, between re-plans, only read the latest plan. The
policy's decision is :class:`~wair_gym.controllers.policy.PolicyController`'s ``act`` on one
observation (raw float32 in, the observation normalisation, the actor MLP's forward pass and
the action's clipping, float32 action out), timed call by call on the observations the MPC's
episode passed through.

The policy is loaded the way ``wair-eval --policy`` loads one (``--policy``: a run folder or a
policy file of one; its safe artefact, or with ``--trust-pickle`` its SB3 pickles). Without it,
an untrained policy of the architecture ``wair-train`` builds (``build_ppo`` with
``PPOConfig``'s ``net_arch`` and activation, on this env) is saved as a safe artefact and loaded
the same way: the inference cost does not depend on the weights' values. Torch runs on the CPU
with ``--torch-threads`` threads (1 by default, as ``TrainConfig.torch_threads``: one core
each, since the MPC's IPOPT solve runs in one thread too).

The machine is shared and noisy, so the two are measured in turns (an MPC batch of
``--resolves`` re-solves, then a policy batch of ``--policy-steps`` steps, ...), and each round's
ratio of the medians (MPC re-solve / policy step) is what to read: the median over the rounds
and their spread are printed. Every MPC batch starts again from the episode's reset (untimed,
as any reset): the env and the MPC are deterministic, so every round re-solves from the same
states (the report says whether they were), and the rounds differ only by the machine's load.
Target: the policy at least 100 times faster. Each is also put against the time it has in real
time: the policy's step and the MPC's mean compute per control step against the control period,
the MPC's re-solve against its re-planning period (below 1: it keeps up). ``--out FILE`` writes
all of it as JSON.

    python benchmarks/bench_decision_time.py [--rounds 5] [--resolves 40] [--policy-steps 2000]
        [--policy RUN_OR_FILE [--policy-kind final] [--trust-pickle]] [--torch-threads 1]
        [--slope-deg 30] [--mu 0.35] [--out FILE]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli.flags import command_summary
from wair_gym.controllers.base import Controller
from wair_gym.controllers.mpc import MPCController
from wair_gym.runs.atomic import atomic_write_report_json

ENV_ID = "WairHusky3D-v3"
TARGET_RATIO = 100.0
"""The policy's step is to be at least this many times faster than the MPC's re-solve."""
WARMUP_RESOLVES = 2
"""MPC re-solves run untimed before the first round (the first builds the solver's problem)."""
WARMUP_POLICY_STEPS = 200
"""Policy steps run untimed before the first round."""


@dataclass
class MPCBatch:
    """The timed ``act`` calls of one MPC batch."""

    resolve_s: list[float] = field(default_factory=list)
    """Each call that re-planned, s."""
    solver_s: list[float] = field(default_factory=list)
    """The collocation solve alone inside each of them (``MPCStats.solve_times_s``), s."""
    iterations: list[int] = field(default_factory=list)
    """IPOPT's iterations of each re-solve (the same in every batch: the same states)."""
    step_s: list[float] = field(default_factory=list)
    """Every call, re-planning or not, s."""
    observations: list[np.ndarray] = field(default_factory=list)
    """The observation each call was given (what the policy batch then acts on)."""
    failures: int = 0
    """Re-solves that did not converge (the MPC then keeps its previous plan)."""
    episodes: int = 0
    """Episodes the batch ran in (more than one when the first ended before its re-solves)."""


class MPCEpisodes:
    """The MPC driving seeded episodes of one env. Every batch starts again from the reset of
    ``first_seed``: the env and the MPC are deterministic, so every batch re-solves from the same
    states, and the rounds differ only by the machine's noise. An episode that ends before the
    batch has its re-solves is followed by the next seed's (resets are untimed)."""

    def __init__(self, env_kwargs: dict[str, Any], first_seed: int = 0) -> None:
        self.env = gym.make(ENV_ID, **env_kwargs)
        self.base = self.env.unwrapped
        self.controller = MPCController()
        self.first_seed = first_seed
        self.obs, _ = self.env.reset(seed=first_seed)
        self.controller.reset(self.base)  # the open-loop plan, the MPC's first warm start

    @property
    def control_period_s(self) -> float:
        return float(self.base.dt)

    @property
    def replan_period_s(self) -> float:
        return float(self.controller._period_s)

    def run(self, resolves: int) -> MPCBatch:
        """Step the env with the MPC acting, from the first seed's reset, until ``resolves`` of
        its calls have re-planned, timing each call."""
        batch = MPCBatch()
        ctl = self.controller
        seed = self.first_seed
        done = True
        while len(batch.resolve_s) < resolves:
            if done:
                self.obs, _ = self.env.reset(seed=seed)
                ctl.reset(self.base)
                seed += 1
                batch.episodes += 1
            before, failures = len(ctl.stats.solve_times_s), ctl.stats.failures
            obs = self.obs
            t0 = time.perf_counter()
            action = ctl.act(obs, self.base)
            elapsed = time.perf_counter() - t0
            batch.step_s.append(elapsed)
            batch.observations.append(obs)
            if len(ctl.stats.solve_times_s) > before:
                batch.resolve_s.append(elapsed)
                batch.solver_s.append(ctl.stats.solve_times_s[-1])
                batch.iterations.append(ctl.stats.iterations[-1])
                batch.failures += ctl.stats.failures - failures
            self.obs, _, term, trunc, _ = self.env.step(action)
            done = term or trunc
        return batch

    def close(self) -> None:
        self.env.close()


def untrained_policy(env_kwargs: dict[str, Any]) -> Controller:
    """A policy of the architecture ``wair-train`` trains (``build_ppo`` on this env with the
    default ``PPOConfig``, the observation normalisation of PPO from scratch), written as a safe
    artefact into a temporary run folder and loaded from it as ``wair-eval`` loads a policy."""
    from wair_gym.runs.policy_artefact import from_sb3, save_artefact
    from wair_gym.runs.run_folder import FINAL_POLICY, artefact_path
    from wair_gym.training.config import PPOConfig
    from wair_gym.training.envs import env_action_space, make_vec_env, running_normalizer
    from wair_gym.training.ppo import build_ppo

    # One env here: a minibatch of one rollout (the minibatch size is no part of the network).
    config = replace(PPOConfig(), batch_size=PPOConfig.n_steps)
    venv = make_vec_env(ENV_ID, env_kwargs, 1, kind="dummy")
    normalizer = running_normalizer(venv, config.gamma)
    model = build_ppo(normalizer, config, seed=0)
    artefact = from_sb3(
        model.policy,
        normalizer,
        env_id=ENV_ID,
        env_kwargs=env_kwargs,
        config_hash="untrained",
        num_timesteps=0,
        env_action_space=env_action_space(ENV_ID, env_kwargs),
    )
    normalizer.close()
    with tempfile.TemporaryDirectory(prefix="bench-decision-") as run:
        save_artefact(artefact, artefact_path(Path(run) / FINAL_POLICY))
        return load_policy(run, "final", trust_pickle=False)


def load_policy(given: str, kind: str, trust_pickle: bool) -> Controller:
    """The policy ``given`` names (a run folder or a policy file of one), loaded as
    ``wair-eval --policy`` loads it (refused if it was trained on another env)."""
    from wair_gym.cli.evaluate import load_policy_controller
    from wair_gym.evaluation.policy_files import resolve_policy

    return load_policy_controller(resolve_policy(given, kind), ENV_ID, trust_pickle)


def policy_description(policy: Controller, given: str | None) -> dict[str, Any]:
    """What the report says of the policy timed."""
    artefact = getattr(policy, "artefact", None)
    out: dict[str, Any] = {"source": given if given is not None else "untrained (built here)"}
    if artefact is not None:
        out.update(
            loaded_from="safe artefact",
            net_arch=list(artefact.net_arch),
            activation=artefact.activation,
            obs_dim=artefact.obs_dim,
            action_dim=artefact.action_dim,
            num_timesteps=artefact.num_timesteps,
        )
    else:
        out["loaded_from"] = "SB3 pickles (--trust-pickle)"
    return out


def time_policy(
    policy: Controller, env: Any, observations: Sequence[np.ndarray], steps: int
) -> list[float]:
    """Seconds of each of ``steps`` calls of ``policy.act``, one observation each (cycling over
    ``observations``)."""
    times = []
    n = len(observations)
    for i in range(steps):
        obs = observations[i % n]
        t0 = time.perf_counter()
        policy.act(obs, env)
        times.append(time.perf_counter() - t0)
    return times


def spread(values: Sequence[float]) -> dict[str, float]:
    """Median, 95th percentile, extremes and mean of ``values``."""
    v = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "min": float(v.min()),
        "max": float(v.max()),
        "mean": float(v.mean()),
        "n": int(v.size),
    }


def measure(
    rounds: int,
    resolves: int,
    policy_steps: int,
    *,
    slope_deg: float = 30.0,
    mu: float = 0.35,
    policy: Controller | None = None,
    policy_source: str | None = None,
    torch_threads: int = 1,
    warmup_resolves: int = WARMUP_RESOLVES,
    warmup_policy_steps: int = WARMUP_POLICY_STEPS,
    verbose: bool = True,
) -> dict[str, Any]:
    """Interleaved rounds of MPC re-solves and policy steps; the report (every time in s).

    :param policy: the policy to time (:func:`load_policy`); None: :func:`untrained_policy`.
    :param policy_source: what the report names as the policy's source (``--policy``).
    """
    th.set_num_threads(torch_threads)
    env_kwargs = {"slope_deg": slope_deg, "mu": mu}
    controller = untrained_policy(env_kwargs) if policy is None else policy
    mpc = MPCEpisodes(env_kwargs)
    controller.reset(mpc.base)
    if warmup_resolves > 0 or warmup_policy_steps > 0:
        warm = mpc.run(warmup_resolves)
        time_policy(controller, mpc.base, warm.observations or [mpc.obs], warmup_policy_steps)
    if verbose:
        print(
            f"{ENV_ID}, {slope_deg:g} deg, mu {mu:g}: MPC re-solves and policy steps in turns "
            f"(torch threads {th.get_num_threads()})",
            flush=True,
        )
        print(
            f"  {'round':5s} {'MPC re-solve s':>14s} {'MPC per step s':>14s} "
            f"{'policy step us':>15s} {'re-solve/':>10s} {'MPC step/':>15s}"
        )
        print(
            f"  {'':5s} {'(median)':>14s} {'(mean)':>14s} {'(median)':>15s} {'policy':>10s} "
            f"{'policy':>15s}",
            flush=True,
        )
    per_round: list[dict[str, float]] = []
    resolve_s: list[float] = []
    solver_s: list[float] = []
    mpc_step_s: list[float] = []
    policy_s: list[float] = []
    failures = 0
    iterations: list[list[int]] = []
    last_obs: list[np.ndarray] = []
    for r in range(rounds):
        batch = mpc.run(resolves)
        steps = time_policy(controller, mpc.base, batch.observations, policy_steps)
        resolve_s += batch.resolve_s
        solver_s += batch.solver_s
        mpc_step_s += batch.step_s
        policy_s += steps
        failures += batch.failures
        iterations.append(batch.iterations)
        last_obs.append(batch.observations[-1])
        row = {
            "mpc_resolve_s": statistics.median(batch.resolve_s),
            "mpc_per_step_s": statistics.fmean(batch.step_s),
            "policy_step_s": statistics.median(steps),
        }
        row["ratio"] = row["mpc_resolve_s"] / row["policy_step_s"]
        row["per_step_ratio"] = row["mpc_per_step_s"] / row["policy_step_s"]
        per_round.append(row)
        if verbose:
            print(
                f"  {r + 1:5d} {row['mpc_resolve_s']:14.4f} {row['mpc_per_step_s']:14.4f} "
                f"{1e6 * row['policy_step_s']:15.1f} {row['ratio']:10.0f} "
                f"{row['per_step_ratio']:15.0f}",
                flush=True,
            )
    control_s, replan_s = mpc.control_period_s, mpc.replan_period_s
    mpc.close()
    ratios = [row["ratio"] for row in per_round]
    per_step_ratios = [row["per_step_ratio"] for row in per_round]
    policy_med = statistics.median(policy_s)
    resolve_med = statistics.median(resolve_s)
    per_step_mean = statistics.fmean(mpc_step_s)
    return {
        "env_id": ENV_ID,
        "env_kwargs": env_kwargs,
        "rounds": rounds,
        "resolves_per_round": resolves,
        "policy_steps_per_round": policy_steps,
        "torch_threads": th.get_num_threads(),
        "policy": policy_description(controller, policy_source),
        "control_period_s": control_s,
        "replan_period_s": replan_s,
        "mpc_episodes_per_round": batch.episodes,
        "mpc_episode_time_per_round_s": len(batch.step_s) * control_s,
        "mpc_same_states_every_round": all(
            it == iterations[0] and np.array_equal(o, last_obs[0])
            for it, o in zip(iterations, last_obs, strict=True)
        ),
        "mpc_failures": failures,
        "mpc_resolve_s": spread(resolve_s),
        "mpc_solver_s": spread(solver_s),
        "mpc_per_step_s": {"mean": per_step_mean, "n": len(mpc_step_s)},
        "policy_step_s": spread(policy_s),
        "ratio": {"median": statistics.median(ratios), "min": min(ratios), "max": max(ratios)},
        "per_step_ratio": {
            "median": statistics.median(per_step_ratios),
            "min": min(per_step_ratios),
            "max": max(per_step_ratios),
        },
        "real_time": {
            "policy_step_per_control_period": policy_med / control_s,
            "mpc_per_step_per_control_period": per_step_mean / control_s,
            "mpc_resolve_per_replan_period": resolve_med / replan_s,
        },
        "target_ratio": TARGET_RATIO,
        "per_round": per_round,
    }


def print_summary(report: dict[str, Any]) -> None:
    """The report's figures as the lines the benchmark ends with."""
    res, pol, rt = report["mpc_resolve_s"], report["policy_step_s"], report["real_time"]
    ratio, per_step = report["ratio"], report["per_step_ratio"]
    print(
        f"MPC re-solve: median {res['median']:.4f} s (p95 {res['p95']:.4f}, {res['n']} "
        f"re-solves, {report['mpc_failures']} not converged; the solve alone "
        f"{report['mpc_solver_s']['median']:.4f} s)"
    )
    print(
        f"MPC per control step: mean {report['mpc_per_step_s']['mean']:.4f} s over "
        f"{report['mpc_per_step_s']['n']} steps (a re-solve every "
        f"{report['replan_period_s']:g} s, the plan read in between; every round the first "
        f"{report['mpc_episode_time_per_round_s']:g} s of the seeded episode, the same states "
        f"every round: {report['mpc_same_states_every_round']})"
    )
    print(
        f"policy step: median {pol['median'] * 1e6:.1f} us (p95 {pol['p95'] * 1e6:.1f} us, "
        f"{pol['n']} steps, torch threads {report['torch_threads']}; "
        f"{report['policy']['source']})"
    )
    print(
        f"MPC re-solve / policy step = {ratio['median']:.0f} (median of {report['rounds']} "
        f"rounds; min {ratio['min']:.0f}, max {ratio['max']:.0f}; target >= "
        f"{report['target_ratio']:g})"
    )
    print(
        f"MPC mean per step / policy step = {per_step['median']:.0f} (min "
        f"{per_step['min']:.0f}, max {per_step['max']:.0f})"
    )
    print(
        f"real time (compute / period; below 1 keeps up): policy step / control period "
        f"{report['control_period_s']:g} s = {rt['policy_step_per_control_period']:.4f}, MPC "
        f"per step / control period = {rt['mpc_per_step_per_control_period']:.2f}, MPC "
        f"re-solve / re-plan period {report['replan_period_s']:g} s = "
        f"{rt['mpc_resolve_per_replan_period']:.2f}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--rounds", type=int, default=5, help="MPC and policy batches (default 5)")
    ap.add_argument(
        "--resolves",
        type=int,
        default=40,
        help="MPC re-solves per round, the first ones of the seeded episode (default 40: its "
        "first 2 s; 120 re-solves are the whole 6 s episode)",
    )
    ap.add_argument(
        "--policy-steps", type=int, default=2000, help="policy steps per round (default 2000)"
    )
    ap.add_argument(
        "--policy",
        default=None,
        metavar="RUN_OR_FILE",
        help="a trained policy of WairHusky3D-v3, as wair-eval --policy takes it "
        "(default: an untrained one of wair-train's architecture)",
    )
    ap.add_argument(
        "--policy-kind",
        default="final",
        help="which policy of a run folder given to --policy (default final)",
    )
    ap.add_argument(
        "--trust-pickle",
        action="store_true",
        help="load --policy from its SB3 pickles instead of its safe artefact",
    )
    ap.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch CPU threads of the policy (default 1: one core)",
    )
    ap.add_argument("--slope-deg", type=float, default=30.0)
    ap.add_argument("--mu", type=float, default=0.35)
    ap.add_argument("--out", default=None, metavar="FILE", help="write the report as JSON")
    args = ap.parse_args()
    for name in ("rounds", "resolves", "policy_steps", "torch_threads"):
        if getattr(args, name) < 1:
            ap.error(
                f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}"
            )
    policy = None
    if args.policy is not None:
        try:
            policy = load_policy(args.policy, args.policy_kind, args.trust_pickle)
        except ValueError as exc:
            ap.error(str(exc))
    report = measure(
        args.rounds,
        args.resolves,
        args.policy_steps,
        slope_deg=args.slope_deg,
        mu=args.mu,
        policy=policy,
        policy_source=args.policy,
        torch_threads=args.torch_threads,
    )
    print_summary(report)
    if args.out is not None:
        print(f"wrote {atomic_write_report_json(args.out, report)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
