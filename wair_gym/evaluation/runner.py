"""Run controllers through seeded WairHusky episodes and collect their metrics."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections.abc import Callable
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


ControllerFactory = Callable[[], Controller]
"""Makes a controller (picklable, e.g. a ``functools.partial``): what a worker process builds
its own copy from."""


def run_episodes(
    controller: Controller,
    env_id: str,
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    progress: bool = True,
    name: str | None = None,
    video_path: str | Path | None = None,
    workers: int = 1,
    factory: ControllerFactory | None = None,
) -> ControllerResult:
    """Episode ``i`` resets with seed ``seed + i``, so every controller meets the same episodes.

    :param name: the result's name (default: the controller's).
    :param workers: with ``factory``, episodes are spread over that many worker processes, each
        with its own environment and its own controller from ``factory``; an episode depends
        only on its seed and the controller's reset, so the rows are those of one process (in
        episode order). A video is written in this process, so it runs the episodes here.
    :param video_path: an MP4 of the first episode (:class:`~wair_gym.evaluation.video.VideoWriter`):
        the ``rgb_array`` frame after the reset, then one after each control step (episode steps
        + 1 frames). Rendering does not change the episode (the dynamics do not depend on the
        render mode).
    """
    name = controller.name if name is None else name
    n_workers = min(int(workers), episodes)
    if n_workers > 1 and factory is not None and video_path is None:
        return _run_in_workers(factory, env_id, env_kwargs, episodes, seed, progress, name,
                               n_workers)
    if video_path is not None:
        env_kwargs = {**env_kwargs, "render_mode": "rgb_array"}
    env = gym.make(env_id, **env_kwargs)
    base = env.unwrapped
    rows: list[dict[str, float]] = []
    traces: list[EpisodeTrace] = []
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


_WORKER: dict[str, Any] = {}
"""A worker process's environment and controller, made by its first episode and kept for the
next ones (a planner keeps its plan and solver)."""


def _worker_episode(
    task: tuple[ControllerFactory, str, dict[str, Any], int, int],
) -> tuple[int, dict[str, float], EpisodeTrace]:
    factory, env_id, env_kwargs, index, seed = task
    key = repr((factory, env_id, sorted(env_kwargs.items(), key=str)))
    if _WORKER.get("key") != key:
        if "env" in _WORKER:
            _WORKER["env"].close()
        _WORKER.update(key=key, env=gym.make(env_id, **env_kwargs), controller=factory())
    env = _WORKER["env"]
    obs, info = env.reset(seed=seed)
    row, trace = _episode(env, _WORKER["controller"], obs, info, None)
    return index, row, trace


def _run_in_workers(
    factory: ControllerFactory,
    env_id: str,
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    progress: bool,
    name: str,
    workers: int,
) -> ControllerResult:
    """:func:`run_episodes` over ``workers`` processes, forked from a fresh server process (not
    from this one, which may hold threads and simulator state)."""
    tasks = [(factory, env_id, dict(env_kwargs), i, seed + i) for i in range(episodes)]
    rows: dict[int, dict[str, float]] = {}
    traces: dict[int, EpisodeTrace] = {}
    bar = tqdm(total=episodes, desc=f"eval {name}", disable=not progress, leave=False)
    with mp.get_context("forkserver").Pool(workers) as pool:
        for index, row, trace in pool.imap_unordered(_worker_episode, tasks):
            rows[index], traces[index] = row, trace
            bar.update(1)
    bar.close()
    return ControllerResult(name, [rows[i] for i in range(episodes)],
                            [traces[i] for i in range(episodes)])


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
