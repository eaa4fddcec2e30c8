"""Seeded episodes of a trained policy, all at once in the environment's vector env.

Episode ``i`` is robot ``i`` of one vector env reset with seed ``seed + i``: the same episode a
single ``gym.make`` env reset with that seed gives (the vector env is tested to match it), so
these episodes are the ones :func:`wair_gym.evaluation.runner.run_episodes` runs the baselines
on. Each robot runs exactly one episode; the metrics are those of
:mod:`wair_gym.evaluation.metrics`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from wair_gym.evaluation.metrics import BatchEpisodeMetrics

Policy = Callable[[np.ndarray], np.ndarray]
"""(n, obs) raw observations -> (n, act) normalised actions."""


def episodes_env(env_id: str, env_kwargs: dict[str, Any] | None, episodes: int) -> gym.vector.VectorEnv:
    """The vector env :func:`run_policy_episodes` runs ``episodes`` episodes in (one robot each);
    building it costs a model per robot, so callers that evaluate often keep one."""
    if episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    import wair_gym  # noqa: F401  (registers the ids)

    return gym.make_vec(
        env_id, num_envs=episodes, vectorization_mode="vector_entry_point",
        autoreset_mode="SameStep", **dict(env_kwargs or {}),
    )


def run_policy_episodes(
    policy: Policy,
    env_id: str,
    env_kwargs: dict[str, Any] | None,
    episodes: int,
    seed: int,
    venv: gym.vector.VectorEnv | None = None,
) -> list[dict[str, float]]:
    """One episode per robot, robot ``i`` seeded ``seed + i``; per-episode metrics (those of
    :data:`~wair_gym.evaluation.metrics.METRIC_NAMES`, ``return`` and ``reward/<term>``).
    ``venv``: an :func:`episodes_env` of the same id, kwargs and count to reuse (left open)."""
    own = venv is None
    if venv is None:
        venv = episodes_env(env_id, env_kwargs, episodes)
    elif venv.num_envs != episodes:
        raise ValueError(f"venv has {venv.num_envs} robots, {episodes} episodes were asked for")
    try:
        obs, infos = venv.reset(seed=[seed + i for i in range(episodes)])
        dt_s = float(venv.get_attr("dt")[0])
        metrics = BatchEpisodeMetrics(episodes, dt_s)
        metrics.reset(np.ones(episodes, bool), infos)
        running = np.ones(episodes, bool)
        rows: list[dict[str, float] | None] = [None] * episodes
        while running.any():
            # Robots whose episode ended keep stepping (their reset episode is not counted).
            obs, _, terminated, truncated, infos = venv.step(policy(obs))
            ended = running & (terminated | truncated)
            metrics.update(infos, running & ~ended)
            if ended.any():
                metrics.update(infos["final_info"], ended)
                for i in np.flatnonzero(ended):
                    rows[i] = metrics.summary(int(i))
            running &= ~ended
    finally:
        if own:
            venv.close()
    return [r for r in rows if r is not None]

