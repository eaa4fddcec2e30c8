"""Stable hashes of configurations, so saved data can be matched to the setup that made it."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import gymnasium as gym
import numpy as np


def to_jsonable(value: Any) -> Any:
    """Plain-JSON form of configs: dataclasses, numpy values, tuples and mappings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def config_hash(config: Any) -> str:
    """SHA-256 (first 16 hex digits) of the canonical JSON of ``config``."""
    text = json.dumps(to_jsonable(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def env_config(env: gym.Env) -> dict[str, Any]:
    """What defines an environment's dynamics and interface: its id and full configuration.

    Environments of this package report every resolved argument (``config_dict``); others fall back
    to their registration id and keyword arguments.
    """
    base = env.unwrapped
    if hasattr(base, "config_dict"):
        cfg = base.config_dict()
    else:
        spec = env.spec if env.spec is not None else base.spec
        cfg = dict(spec.kwargs) if spec is not None else {}
    spec = env.spec if env.spec is not None else base.spec
    env_id = spec.id if spec is not None else type(base).__name__
    return {"env_id": env_id, "config": to_jsonable(cfg)}


def env_config_hash(env: gym.Env) -> str:
    return config_hash(env_config(env))
