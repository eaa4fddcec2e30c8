"""The exploration noise PPO starts with after cloning, chosen by measurement.

A cloned policy is a deterministic expert's imitation: its Gaussian's ``log_std`` says nothing
about how much noise the task tolerates. Too much and PPO's first rollouts fail (a cloned policy
that succeeds in every deterministic episode can fail every stochastic one at the noisiest
candidate) and PPO learns from failures the policy would never make; too little and it explores
nothing. :func:`choose_log_std` tries the candidates from the noisiest down and keeps the first
whose stochastic episodes succeed at least as often as the deterministic ones minus ``margin``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from wair_gym.evaluation.policy_eval import run_policy_episodes
from wair_gym.training.monitoring import policy_function

log = logging.getLogger("wair_gym.training")

LOG_STD_CANDIDATES: tuple[float, ...] = (-1.0, -1.5, -2.0, -2.5, -3.0, -3.5)
"""Tried in this order (std 0.37 down to 0.03 in normalised action units)."""


@dataclass(frozen=True)
class ExplorationChoice:
    """The measurement behind the chosen ``log_std``."""

    log_std: float
    deterministic_success: float
    stochastic_success: dict[float, float]
    """Success rate of the stochastic policy at every candidate tried."""
    margin: float


def set_log_std(model: PPO, value: float) -> None:
    """Set every entry of the policy's state-independent log_std."""
    with th.no_grad():
        model.policy.log_std.fill_(value)  # type: ignore[operator]


def choose_log_std(
    model: PPO,
    normalizer: VecNormalize,
    env_id: str,
    env_kwargs: dict[str, Any],
    *,
    deterministic_success: float,
    episodes: int,
    seed: int,
    margin: float,
    candidates: Sequence[float] = LOG_STD_CANDIDATES,
) -> ExplorationChoice:
    """Set (and return) the noisiest candidate log_std whose stochastic episodes succeed at least
    ``deterministic_success - margin``; the quietest candidate when none does."""
    tried: dict[float, float] = {}
    chosen = float(candidates[-1])
    for value in candidates:
        set_log_std(model, value)
        policy = policy_function(model, normalizer, deterministic=False)
        rows = run_policy_episodes(policy, env_id, env_kwargs, episodes, seed)
        tried[float(value)] = float(np.mean([r["success_rate"] for r in rows]))
        log.info("exploration: log_std %.1f succeeds %.0f%% of %d stochastic episodes",
                 value, 100 * tried[float(value)], episodes)
        if tried[float(value)] >= deterministic_success - margin:
            chosen = float(value)
            break
    set_log_std(model, chosen)
    return ExplorationChoice(chosen, float(deterministic_success), tried, float(margin))
