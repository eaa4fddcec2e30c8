"""Run controllers through seeded WairHusky episodes and collect their metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from wair_gym.controllers.base import Controller
from wair_gym.evaluation.metrics import EpisodeMetrics, aggregate


@dataclass
class EpisodeTrace:
    """What a plot of one episode needs, sampled every control step."""

    time_s: list[float] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)
    thrust_N: list[list[float]] = field(default_factory=list)
    max_mu_eff: list[float] = field(default_factory=list)


@dataclass
class ControllerResult:
    name: str
    episodes: list[dict[str, float]]
    traces: list[EpisodeTrace]

    @property
    def summary(self) -> dict[str, dict[str, float]]:
        return aggregate(self.episodes)


def run_episodes(
    controller: Controller,
    env_id: str,
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    progress: bool = True,
) -> ControllerResult:
    """Episode ``i`` resets with seed ``seed + i``, so every controller meets the same episodes."""
    env = gym.make(env_id, **env_kwargs)
    base = env.unwrapped
    rows: list[dict[str, float]] = []
    traces: list[EpisodeTrace] = []
    bar = tqdm(range(episodes), desc=f"eval {controller.name}", disable=not progress, leave=False)
    for i in bar:
        obs, info = env.reset(seed=seed + i)
        controller.reset(base)
        m = EpisodeMetrics(dt_s=base.dt)
        m.start(info)
        tr = EpisodeTrace()
        done = False
        while not done:
            action = controller.act(obs, base)
            obs, _, term, trunc, info = env.step(action)
            m.update(info)
            tr.time_s.append(float(info["time_s"]))
            tr.distance_m.append(float(info["distance_along_slope_m"]))
            tr.thrust_N.append(np.asarray(info["thrust_wrench"])[:3].tolist())
            stance = np.asarray(info["stance_feet"], dtype=bool)
            tr.max_mu_eff.append(float(np.max(info["mu_eff"][stance])) if stance.any() else 0.0)
            done = term or trunc
        rows.append(m.summary())
        traces.append(tr)
    env.close()
    return ControllerResult(controller.name, rows, traces)
