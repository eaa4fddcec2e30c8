"""Is a fixed thrust schedule enough? One episode's actions, replayed open loop on other episodes.

    python eval/open_loop_replay.py --env WairHusky3D-v0 --controller mpc --out FILE.json
        [--record-seed 0] [--episodes 5] [--seed 0] [--slope-deg 30] [--mu 0.35]
        [--env-kwargs JSON] [--no-closed-loop]

The controller runs closed loop on the episode seeded ``--record-seed``; every action it took is
recorded and then replayed, step by step and without looking at the state, on the episodes
seeded ``seed .. seed + episodes - 1`` (the last action held if an episode outlasts the record).
The actions are the env's own (normalised, body-frame thrust wrench: the EDFs turn with the
torso, as they do for every controller). The episodes differ only in what their seeds draw: the
reset's joint noise (``reset_noise_scale``, 0.01 rad by default) and, with domain
randomisation, the draws. Closed loop, the controller also meets the same episodes (unless
``--no-closed-loop``), so the table says what feedback buys: a schedule that climbs from every
start is one an open-loop plan could give; one that climbs only from its own start needs
feedback.

Writes the per-episode rows (``wair-eval``'s metrics) and the settings to ``--out``
(atomically) and prints the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from wair_gym.cli.flags import Flags, command_summary, report
from wair_gym.core.quantities import (
    env_kwargs_rule,
    episodes_rule,
    mu_rule,
    seed_rule,
    slope_deg_rule,
)
from wair_gym.core.validation import Rule, boolean_rule, choice_rule
from wair_gym.envs.registration import gym_env_id_rule

CONTROLLERS = ("collocation", "mpc")


@dataclass(frozen=True)
class ReplayConfig:
    """One recording and its replays."""

    out: str
    """JSON file of the rows and these settings (written atomically)."""
    env: str = "WairHusky3D-v0"
    """Environment id."""
    controller: str = "mpc"
    """The controller whose actions are recorded."""
    record_seed: int = 0
    """Seed of the episode the actions are recorded on."""
    episodes: int = 5
    """Episodes the recording is replayed on (seeds seed .. seed + episodes - 1)."""
    seed: int = 0
    """Seed of the first replayed episode."""
    slope_deg: float = 30.0
    """Inclination of the ramp (deg)."""
    mu: float = 0.35
    """Friction coefficient of the ramp."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Further keyword arguments of the env (a JSON object)."""
    closed_loop: bool = True
    """Also run the controller itself on the replayed episodes."""

    RULES: ClassVar[dict[str, Rule]] = {
        "env": gym_env_id_rule, "controller": choice_rule(CONTROLLERS), "record_seed": seed_rule,
        "episodes": episodes_rule, "seed": seed_rule, "slope_deg": slope_deg_rule, "mu": mu_rule,
        "env_kwargs": env_kwargs_rule, "closed_loop": boolean_rule,
    }
    """The project's rule of each quantity (:mod:`wair_gym.core.quantities`), by field."""

    def __post_init__(self) -> None:
        for name, rule in self.RULES.items():
            object.__setattr__(self, name, rule(name, getattr(self, name)))

    def make_kwargs(self) -> dict[str, Any]:
        return {**self.env_kwargs, "slope_deg": self.slope_deg, "mu": self.mu}


FLAGS = Flags(ReplayConfig, choices={"controller": CONTROLLERS},
              metavars={"out": "FILE", "env": "ID", "env_kwargs": "JSON"})
"""The config's flags (``record_seed`` -> ``--record-seed``)."""


class RecordingController:
    """Runs ``inner`` and keeps a copy of every action it returns."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = inner.name
        self.actions: list[np.ndarray] = []

    def reset(self, env: Any) -> None:
        self.actions.clear()
        self.inner.reset(env)

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        action = np.array(self.inner.act(obs, env), dtype=np.float32, copy=True)
        self.actions.append(action)
        return action


class ReplayController:
    """The recorded actions in order, whatever the state (the last one held after their end)."""

    def __init__(self, actions: np.ndarray, name: str) -> None:
        if len(actions) == 0:
            raise ValueError("a replay needs at least one recorded action, got none")
        self.actions = np.asarray(actions, dtype=np.float32)
        self.name = name
        self._step = 0

    def reset(self, env: Any) -> None:
        self._step = 0

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        action = self.actions[min(self._step, len(self.actions) - 1)]
        self._step += 1
        return action.copy()


def check(cfg: ReplayConfig) -> None:
    """Refuse an environment its arguments do not make, before any work (the config checked
    each value)."""
    import gymnasium as gym

    gym.make(cfg.env, **cfg.make_kwargs()).close()  # the env's own checks of its arguments


def run(cfg: ReplayConfig) -> dict[str, Any]:
    from wair_gym.controllers import make_baseline
    from wair_gym.evaluation.runner import run_episodes

    kwargs = cfg.make_kwargs()
    recorder = RecordingController(make_baseline(cfg.controller))
    print(f"open_loop_replay: recording {cfg.controller} on {cfg.env}, seed {cfg.record_seed} "
          "(a 3-D MPC episode takes 30-50 s on 2 cores)", flush=True)
    recorded = run_episodes(recorder, cfg.env, kwargs, 1, cfg.record_seed)
    actions = np.array(recorder.actions)
    replay = ReplayController(actions, f"{cfg.controller} replayed")
    results = {"replayed": run_episodes(replay, cfg.env, kwargs, cfg.episodes, cfg.seed).episodes}
    if cfg.closed_loop:
        results["closed loop"] = run_episodes(
            make_baseline(cfg.controller), cfg.env, kwargs, cfg.episodes, cfg.seed
        ).episodes
    return {"config": asdict(cfg), "recorded": {"seed": cfg.record_seed,
                                                "steps": len(actions), **recorded.episodes[0]},
            "episodes": results}


def print_table(result: dict[str, Any]) -> None:
    cfg, rec = result["config"], result["recorded"]
    print(f"{cfg['controller']} on {cfg['env']}, {cfg['slope_deg']} deg, mu {cfg['mu']}: recorded "
          f"on seed {rec['seed']} ({rec['steps']} steps, success {rec['success_rate']:.0f}, "
          f"{rec['distance_along_slope_m']:.2f} m)")
    print(f"{'seed':>4}  " + "  ".join(f"{k:>26}" for k in result["episodes"]))
    for i in range(cfg["episodes"]):
        cells = []
        for rows in result["episodes"].values():
            r = rows[i]
            mark = "climbs" if r["success_rate"] >= 1.0 else ("falls" if r["falls"] else "short")
            cells.append(f"{mark:>6} {r['distance_along_slope_m']:5.2f} m {r['thrust_energy']:7.0f} N2s")
        print(f"{cfg['seed'] + i:>4}  " + "  ".join(f"{c:>26}" for c in cells))
    for name, rows in result["episodes"].items():
        print(f"  {name}: {sum(r['success_rate'] >= 1.0 for r in rows)}/{len(rows)} climb")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="open_loop_replay", description=command_summary(__doc__))
    FLAGS.add_to(ap)
    args = ap.parse_args(argv)
    try:
        cfg = FLAGS.build(args)
        cfg = dataclasses.replace(cfg, out=str(Path(cfg.out).resolve()))
        check(cfg)
    except ValueError as exc:
        return report("open_loop_replay", str(exc))
    from wair_gym.runs.atomic import atomic_write_json

    result = run(cfg)
    print_table(result)
    atomic_write_json(cfg.out, result)
    print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
