"""Seeded episodes of trained policies, all at once in the environment's vector env.

Episode ``i`` is robot ``i`` of one vector env reset with seed ``seed + i``: the same episode a
single ``gym.make`` env reset with that seed gives (the vector env is tested to match it), so
these episodes are the ones :func:`wair_gym.evaluation.runner.run_episodes` runs the baselines
on. Each robot runs exactly one episode; the metrics are those of
:mod:`wair_gym.evaluation.metrics`. :func:`run_policies_episodes` gives several policies the
same episodes in one vector env (a block of robots each), so a training run's checkpoints are
evaluated in one pass instead of one pass each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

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
        autoreset_mode="Disabled", **dict(env_kwargs or {}),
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
    return run_policies_episodes([policy], env_id, env_kwargs, episodes, seed, venv)[0]


def run_policies_episodes(
    policies: Sequence[Policy],
    env_id: str,
    env_kwargs: dict[str, Any] | None,
    episodes: int,
    seed: int,
    venv: gym.vector.VectorEnv | None = None,
) -> list[list[dict[str, float]]]:
    """The episodes of :func:`run_policy_episodes` for every policy, in one vector env of
    ``len(policies) * episodes`` robots: robot ``k * episodes + i`` is policy ``k``'s episode
    seeded ``seed + i``. Per policy, its per-episode metrics. ``venv``: an :func:`episodes_env`
    of that many robots to reuse (left open)."""
    if not policies:
        raise ValueError("policies must hold at least one policy, got none")
    if episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    robots = len(policies) * episodes
    own = venv is None
    if venv is None:
        venv = episodes_env(env_id, env_kwargs, robots)
    elif venv.num_envs != robots:
        raise ValueError(f"venv has {venv.num_envs} robots, {episodes} episodes x "
                         f"{len(policies)} policies = {robots} robots were asked for")

    def act(obs: np.ndarray) -> np.ndarray:
        return np.concatenate([
            np.asarray(policy(obs[k * episodes:(k + 1) * episodes]), dtype=np.float32)
            for k, policy in enumerate(policies)
        ])

    try:
        rows = _seeded_episodes(act, venv, [seed + i for _ in policies for i in range(episodes)])
    finally:
        if own:
            venv.close()
    return [rows[k * episodes:(k + 1) * episodes] for k in range(len(policies))]


def _seeded_episodes(
    policy: Policy, venv: gym.vector.VectorEnv, seeds: list[int]
) -> list[dict[str, float]]:
    """Robot ``i`` runs one episode seeded ``seeds[i]``; its metrics, in robot order."""
    if venv.metadata.get("autoreset_mode") != AutoresetMode.DISABLED:
        raise ValueError("venv must not reset robots by itself (autoreset_mode 'Disabled', as "
                         f"episodes_env makes it), got {venv.metadata.get('autoreset_mode')!r}")
    n = venv.num_envs
    obs, infos = venv.reset(seed=seeds)
    dt_s = float(venv.get_attr("dt")[0])
    metrics = BatchEpisodeMetrics(n, dt_s)
    metrics.reset(np.ones(n, bool), infos)
    running = np.ones(n, bool)
    rows: list[dict[str, float] | None] = [None] * n
    while running.any():
        # Robots whose episode ended are not stepped again (Disabled autoreset); the policy
        # still sees their last observation, so every call has the same batch shape.
        obs, _, terminated, truncated, infos = venv.step(policy(obs))
        metrics.update(infos, running)
        ended = running & (terminated | truncated)
        for i in np.flatnonzero(ended):
            rows[i] = metrics.summary(int(i))
        running &= ~ended
    return [r for r in rows if r is not None]
