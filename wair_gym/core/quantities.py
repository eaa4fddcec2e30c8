"""The rule of each quantity that several commands and configs take (one rule, one place).

A slope, a friction coefficient, a seed, an episode count, an environment id and environment
keyword arguments are checked by the same rule wherever they are given: a command-line flag, a
config field, a suite file.
"""

from __future__ import annotations

import json
import os
from typing import Any

from wair_gym.core.validation import Rule, integer_rule, mapping_rule, real_rule

MAX_SEED = 2**31 - 1
"""Largest seed (numpy and torch both take any value up to it)."""
SLOPE_RANGE_DEG = (0.0, 80.0)
"""Incline angles, degrees: flat ground to beyond where the fans could hold the body."""
MU_RANGE = (0.0, 2.0)
"""Friction coefficients, (0, 2]: no friction is no contact model, and 2 is beyond rubber."""
MAX_EPISODES = 100_000
"""Most episodes one run may ask for."""

seed_rule: Rule = integer_rule(0, MAX_SEED)
"""A seed: an integer in [0, MAX_SEED]."""
slope_deg_rule: Rule = real_rule(*SLOPE_RANGE_DEG)
"""An incline angle in SLOPE_RANGE_DEG."""
mu_rule: Rule = real_rule(*MU_RANGE, low_inclusive=False)
"""A friction coefficient in (0, 2]."""
episodes_rule: Rule = integer_rule(1, MAX_EPISODES)
"""A number of episodes, at least one."""
MAX_WORKERS = 256
workers_rule: Rule = integer_rule(0, MAX_WORKERS)
"""A number of worker processes: 0 for every core this process may use (:func:`resolve_workers`)."""


def available_cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int) -> int:
    """``workers`` (a :data:`workers_rule` value) as a number of processes: 0 is every core."""
    return int(workers) or available_cores()


def env_kwargs_rule(name: str, value: Any) -> dict[str, Any]:
    """Keyword arguments of ``gymnasium.make``: a mapping, or the text of a JSON object (as a
    command line gives it)."""
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{name} must be a JSON object, got {value!r}: {exc}") from None
    return mapping_rule(name, value)




