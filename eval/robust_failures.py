"""The robust suite episode by episode: what each one drew, whether the EDFs could hold the robot
there at all, and which controllers and policies fail it.

    python eval/robust_failures.py --out results/robust_failures.json [--episodes 50] [--seed 0]
        [--controller collocation mpc] [--policy RUN_OR_ARTEFACT ...]
        [--reward-weights '{"thrust_effort": -60}']

Episode ``i`` is ``wair-eval --task robust``'s episode seeded ``seed + i`` (the benchmark's
suite). Its draws are read from the environment after its reset: slope, ground friction, torso
mass and thrust gain (as scales of the nominal robot's) and the EDFs' time constant. From first
principles (:mod:`wair_gym.core.statics`) the quasi-static bound: the smallest thrust that holds the
robot, of that mass, on that slope with that friction, against the most the four EDFs give
(``max_total_thrust_N`` times the gain); and the friction shortfall the planners do not know of
(they plan for mu 0.35 and the nominal mass). Pushes are not in the bound: they are drawn step
by step and last 0.1 s.

A ``--policy`` is a safe policy artefact (``*_policy.json``, ``final_policy.json``) or a
training run's folder, which stands for its last PPO checkpoint (the benchmark's final point).
Writes the table's rows and the settings to ``--out`` (atomically) and prints the table: ``.``
success, ``F`` a fall, ``s`` no fall but short of the goal.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from wair_gym.cli.flags import command_summary

ENV_ID = "WairHusky-v1"
NOMINAL_MU = 0.35
"""The friction every planner plans for (the robust task's nominal ramp)."""
POLICIES_PER_PASS = 5
"""Policies whose episodes run at once in one vector env (a robot per episode, each with its own
MuJoCo model and data, so this bounds the memory one pass takes)."""


@dataclass(frozen=True)
class FailuresConfig:
    """One table of the robust suite's episodes."""

    out: str
    """JSON file of the rows and these settings (written atomically)."""
    episodes: int = 50
    """Episodes of the suite (seeds seed .. seed + episodes - 1)."""
    seed: int = 0
    """Seed of the first episode (the benchmark's suite starts at 0)."""
    controllers: tuple[str, ...] = ("collocation", "mpc")
    """Baseline controllers to run on every episode."""
    policies: tuple[str, ...] = ()
    """Policy artefacts or run folders (a folder: its last PPO checkpoint)."""
    reward_weights: str = "{}"
    """Reward terms replaced (JSON object), as in training; no task metric depends on them."""


def env_kwargs(cfg: FailuresConfig) -> dict[str, Any]:
    weights = json.loads(cfg.reward_weights)
    return {"domain_randomization": "robust", **({"reward_weights": weights} if weights else {})}


def policy_artefact(given: str) -> Path:
    """The artefact JSON ``given`` names: itself, or a run folder's last PPO checkpoint's."""
    path = Path(given).resolve()
    if path.is_file():
        return path
    ckpts = sorted((path / "checkpoints").glob("ppo_*_steps.zip"))
    if not ckpts:
        raise ValueError(f"--policy {given!r} is neither a policy artefact nor a run folder with "
                         "PPO checkpoints")
    from wair_gym.runs.run_folder import artefact_path

    artefact = artefact_path(ckpts[-1])
    if not artefact.is_file():
        raise ValueError(f"--policy {given!r}: {artefact.name} is missing (write it with "
                         f"wair-export {path} --format safe --trust-pickle --policy-kind "
                         f"ckpt_{int(ckpts[-1].stem.split('_')[1])})")
    return artefact


def episode_draws(cfg: FailuresConfig) -> list[dict[str, float]]:
    """Each episode's draws and its quasi-static thrust bound."""
    from wair_gym.core.statics import friction_shortfall_N, minimum_static_thrust

    nominal = gym.make(ENV_ID).unwrapped
    torso = nominal.index.torso_body
    thrusters = nominal.index.thrust_actuators.ravel()
    torso_kg = float(nominal.model.body_mass[torso])
    # The torso's subtree is the whole robot; MuJoCo does not recompute it when a mass changes.
    robot_kg = float(nominal.model.body_subtreemass[torso])
    gear = float(abs(nominal.model.actuator_gear[thrusters]).sum())
    limit_N = float(nominal.params.max_total_thrust_N)
    nominal.close()

    env = gym.make(ENV_ID, **env_kwargs(cfg))
    base = env.unwrapped
    rows = []
    for i in range(cfg.episodes):
        _, info = env.reset(seed=cfg.seed + i)
        model = base.model  # a new slope rebuilds the scene: read the episode's model
        slope_deg, mu = float(base.ramp.slope_deg), float(info["mu"])
        mass_scale = float(model.body_mass[torso]) / torso_kg
        mass_kg = robot_kg + (mass_scale - 1.0) * torso_kg
        gain = float(abs(model.actuator_gear[thrusters]).sum()) / gear
        need_N = minimum_static_thrust(mass_kg, slope_deg, mu).norm_N
        rows.append({
            "seed": cfg.seed + i, "slope_deg": slope_deg, "mu": mu, "mass_scale": mass_scale,
            "mass_kg": mass_kg, "thrust_gain": gain,
            "edf_time_constant_s": float(model.actuator_dynprm[thrusters[0], 0]),
            "min_static_thrust_N": need_N, "max_thrust_N": gain * limit_N,
            "thrust_fraction_needed": need_N / (gain * limit_N),
            "friction_shortfall_N": friction_shortfall_N(mass_kg, slope_deg, mu),
            # What the thrust must supply beyond the planners' assumption (a negative shortfall
            # is friction to spare, which no thrust is asked to use).
            "unplanned_shortfall_N": max(0.0, friction_shortfall_N(mass_kg, slope_deg, mu))
            - max(0.0, friction_shortfall_N(robot_kg, slope_deg, NOMINAL_MU)),
        })
    env.close()
    return rows


def outcome(row: dict[str, float]) -> str:
    if row["success_rate"] >= 1.0:
        return "."
    return "F" if row["falls"] > 0 else "s"


def outcomes(cfg: FailuresConfig) -> dict[str, list[str]]:
    """Each controller's and policy's outcome per episode."""
    from wair_gym.controllers import make_baseline
    from wair_gym.evaluation.policy_eval import run_policies_episodes
    from wair_gym.evaluation.runner import run_episodes
    from wair_gym.runs.policy_artefact import load_artefact

    kwargs = env_kwargs(cfg)
    result: dict[str, list[str]] = {}
    for name in cfg.controllers:
        t0 = time.perf_counter()
        res = run_episodes(make_baseline(name), ENV_ID, kwargs, cfg.episodes, cfg.seed)
        result[name] = [outcome(r) for r in res.episodes]
        print(f"{name}: {result[name].count('.')}/{cfg.episodes} in "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    for first in range(0, len(cfg.policies), POLICIES_PER_PASS):
        chunk = cfg.policies[first:first + POLICIES_PER_PASS]
        t0 = time.perf_counter()
        policies = [load_artefact(policy_artefact(p), env_id=ENV_ID).deterministic_action
                    for p in chunk]
        rows = run_policies_episodes(policies, ENV_ID, kwargs, cfg.episodes, cfg.seed)
        for given, per_episode in zip(chunk, rows, strict=True):
            result[given] = [outcome(r) for r in per_episode]
        print(f"{len(policies)} policies in {time.perf_counter() - t0:.0f} s", flush=True)
    return result


def label(name: str) -> str:
    """A controller's name, or a policy's run folder (and checkpoint, for an artefact file)."""
    path = Path(name)
    if not path.is_absolute():
        return name
    if path.is_dir():
        return path.name
    run = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    return f"{run.name}:{path.stem}"


def print_table(draws: list[dict[str, float]], results: dict[str, list[str]]) -> None:
    names = list(results)
    print("outcome columns: " + ", ".join(f"{k + 1}={label(n)}" for k, n in enumerate(names)))
    print(f"{'seed':>4} {'slope':>6} {'mu':>5} {'tan':>5} {'mass':>5} {'gain':>5} {'tau_s':>6} "
          f"{'need_N':>7} {'max_N':>6} {'frac':>5} {'unpl_N':>7}  outcomes")
    for i, d in enumerate(draws):
        from math import radians, tan

        marks = "".join(results[n][i] for n in names)
        print(f"{d['seed']:>4} {d['slope_deg']:>6.1f} {d['mu']:>5.2f} "
              f"{tan(radians(d['slope_deg'])):>5.2f} {d['mass_scale']:>5.2f} "
              f"{d['thrust_gain']:>5.2f} {d['edf_time_constant_s']:>6.3f} "
              f"{d['min_static_thrust_N']:>7.1f} {d['max_thrust_N']:>6.1f} "
              f"{d['thrust_fraction_needed']:>5.2f} {d['unplanned_shortfall_N']:>7.1f}  {marks}")
    n = len(draws)
    everyone = [d["seed"] for i, d in enumerate(draws) if all(results[k][i] != "." for k in names)]
    beyond = [d["seed"] for d in draws if d["thrust_fraction_needed"] > 1.0]
    print(f"episodes every controller and policy fails: {len(everyone)}/{n} (seeds "
          f"{', '.join(map(str, everyone)) or 'none'}); beyond the EDFs' thrust statically: "
          f"{len(beyond)}/{n}; largest share of the thrust limit needed: "
          f"{max(d['thrust_fraction_needed'] for d in draws):.2f}")
    for k in names:
        print(f"  {label(k)}: {results[k].count('.')}/{n} succeed, {results[k].count('F')} falls, "
              f"{results[k].count('s')} short")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--out", required=True, help="JSON file of the rows and the settings")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--controller", nargs="*", default=["collocation", "mpc"],
                    choices=("none", "collocation", "mpc"))
    ap.add_argument("--policy", nargs="*", default=[], metavar="RUN_OR_ARTEFACT")
    ap.add_argument("--reward-weights", default="{}", metavar="JSON")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    cfg = FailuresConfig(out=str(Path(args.out).resolve()), episodes=args.episodes,
                         seed=args.seed, controllers=tuple(args.controller),
                         policies=tuple(str(Path(p).resolve()) for p in args.policy),
                         reward_weights=args.reward_weights)
    try:
        if cfg.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {cfg.episodes}")
        if cfg.seed < 0:
            raise ValueError(f"--seed must be a non-negative integer, got {cfg.seed}")
        if not isinstance(json.loads(cfg.reward_weights), dict):
            raise ValueError(f"--reward-weights {cfg.reward_weights!r} must be a JSON object")
        for p in cfg.policies:
            policy_artefact(p)
    except (ValueError, json.JSONDecodeError) as exc:
        print(f"robust_failures: error: {exc}", file=sys.stderr)
        return 2
    from wair_gym.runs.atomic import atomic_write_json

    draws = episode_draws(cfg)
    results = outcomes(cfg)
    print_table(draws, results)
    rows = [{**d, "outcomes": {k: v[i] for k, v in results.items()}} for i, d in enumerate(draws)]
    atomic_write_json(cfg.out, {"config": asdict(cfg), "episodes": rows})
    print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
