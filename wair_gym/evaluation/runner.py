"""Run controllers through seeded WairHusky episodes and collect their metrics."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from wair_gym.controllers.base import Controller
from wair_gym.evaluation.metrics import EpisodeMetrics, aggregate
from wair_gym.evaluation.video import VideoWriter


@dataclass
class EpisodeTrace:
    """What a plot of one episode needs, sampled every control step."""

    time_s: list[float] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)
    thrust_N: list[list[float]] = field(default_factory=list)
    max_mu_eff: list[float] = field(default_factory=list)
    """Largest mu_eff over the stance feet (0 with none in stance)."""
    mu: list[float] = field(default_factory=list)
    """The ground's friction coefficient (the cone's edge; drawn per episode by some tasks)."""
    min_normal_force_N: list[float] = field(default_factory=list)
    """Smallest normal force over the stance feet (NaN with none in stance)."""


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
    name: str | None = None,
    video_path: str | Path | None = None,
) -> ControllerResult:
    """Episode ``i`` resets with seed ``seed + i``, so every controller meets the same episodes.

    :param name: the result's name (default: the controller's).
    :param video_path: an MP4 of the first episode (:class:`~wair_gym.evaluation.video.VideoWriter`):
        the ``rgb_array`` frame after the reset, then one after each control step (episode steps
        + 1 frames). Rendering does not change the episode (the dynamics do not depend on the
        render mode).
    """
    if video_path is not None:
        env_kwargs = {**env_kwargs, "render_mode": "rgb_array"}
    env = gym.make(env_id, **env_kwargs)
    base = env.unwrapped
    rows: list[dict[str, float]] = []
    traces: list[EpisodeTrace] = []
    name = controller.name if name is None else name
    bar = tqdm(range(episodes), desc=f"eval {name}", disable=not progress, leave=False)
    for i in bar:
        obs, info = env.reset(seed=seed + i)
        video: VideoWriter | None = None
        with contextlib.ExitStack() as stack:
            if i == 0 and video_path is not None:
                video = stack.enter_context(VideoWriter(video_path, base.metadata["render_fps"]))
                video.append(env.render())
            row, tr = _episode(env, controller, obs, info, video)
        rows.append(row)
        traces.append(tr)
    env.close()
    return ControllerResult(name, rows, traces)


def _episode(
    env: gym.Env, controller: Controller, obs: Any, info: dict[str, Any], video: VideoWriter | None
) -> tuple[dict[str, float], EpisodeTrace]:
    """Run one episode from its reset's ``obs`` and ``info``: its metrics and trace."""
    base = env.unwrapped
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
        tr.mu.append(float(info["mu"]))
        normal = np.asarray(info["normal_force_N"], dtype=float)
        tr.min_normal_force_N.append(float(normal[stance].min()) if stance.any() else np.nan)
        if video is not None:
            video.append(env.render())
        done = term or trunc
    return m.summary(), tr
