"""The expert dataset: observations, clean expert actions, rewards, episode boundaries, metadata.

Saved as one ``.npz`` written atomically. Loading checks the schema (every array present, one
length, finite values, actions inside [-1, 1]) and, given the environment it will be used with,
that the spaces and the configuration hash match; anything else is a ValueError that says what is
wrong, never a crash later in training.
"""

from __future__ import annotations

import itertools
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from wair_gym.core.config_hash import env_config_hash, to_jsonable
from wair_gym.core.validation import check_range
from wair_gym.runs.atomic import atomic_write

SCHEMA_VERSION = 1
DEFAULT_EXPERTS_PATH = "results/experts.npz"
"""Where wair-experts writes its dataset and wair-train reads it, unless told otherwise."""
MIN_SPLIT_EPISODES = 2
"""Episodes a dataset needs to be split into training and validation (one in each part)."""
_ARRAYS = ("observations", "actions", "rewards", "episode_starts")


def _space_summary(space: gym.Space) -> dict[str, Any]:
    if isinstance(space, gym.spaces.Box):
        return {
            "type": "Box",
            "shape": list(space.shape),
            "low": float(np.min(space.low)),
            "high": float(np.max(space.high)),
        }
    return {"type": type(space).__name__, "repr": repr(space)}


def dataset_metadata(env: gym.Env, **extra: Any) -> dict[str, Any]:
    """Metadata that ties a dataset to the environment that produced it."""
    from wair_gym.core.config_hash import env_config

    cfg = env_config(env)
    return {
        "schema_version": SCHEMA_VERSION,
        "env_id": cfg["env_id"],
        "env_kwargs": cfg["config"],
        "env_config_hash": env_config_hash(env),
        "observation_space": _space_summary(env.observation_space),
        "action_space": _space_summary(env.action_space),
        **to_jsonable(extra),
    }


@dataclass(frozen=True)
class ExpertDataset:
    """Expert transitions, in the order they were collected."""

    observations: np.ndarray
    """(N, obs_dim) float32: what the environment returned before each action."""
    actions: np.ndarray
    """(N, act_dim) float32: the expert's clean label in the env's normalised action space, even
    where a noisy action was executed."""
    rewards: np.ndarray
    """(N,) float32: reward of the executed action."""
    episode_starts: np.ndarray
    """(N,) bool: True at the first step of every episode."""
    metadata: dict[str, Any] = field(default_factory=dict)
    """Environment id and kwargs, config hash, spaces, expert and solver settings, version."""
    executed_actions: np.ndarray | None = None
    """(N, act_dim) float32: the action actually executed (label plus exploration noise);
    None means the labels were executed. Replaying these reproduces the observations."""

    def __post_init__(self) -> None:
        n = len(self.observations)
        for name in _ARRAYS:
            arr = getattr(self, name)
            if not isinstance(arr, np.ndarray):
                raise ValueError(f"dataset field {name} must be a numpy array")
            if len(arr) != n:
                raise ValueError(
                    f"dataset field {name} has {len(arr)} rows, observations have {n}"
                )
        if self.executed_actions is not None and self.executed_actions.shape != self.actions.shape:
            raise ValueError(
                f"dataset executed_actions has shape {self.executed_actions.shape}, actions "
                f"{self.actions.shape}"
            )
        if self.observations.ndim != 2 or self.actions.ndim != 2:
            raise ValueError("dataset observations and actions must be 2-D (N, dim)")
        if n and not self.episode_starts[0]:
            raise ValueError("dataset episode_starts[0] must be True")
        for name in ("observations", "actions", "rewards"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"dataset field {name} contains NaN or infinite values")
        if n and np.max(np.abs(self.actions)) > 1.0 + 1e-6:
            raise ValueError(
                f"dataset actions must lie in [-1, 1] (normalised), max |a| = "
                f"{float(np.max(np.abs(self.actions))):.3g}"
            )

    def __len__(self) -> int:
        return len(self.observations)

    @property
    def n_episodes(self) -> int:
        return int(np.sum(self.episode_starts))

    def episode_slices(self) -> list[slice]:
        starts = [*np.flatnonzero(self.episode_starts).tolist(), len(self)]
        return [slice(int(a), int(b)) for a, b in itertools.pairwise(starts)]

    def select_episodes(self, episodes: list[int] | np.ndarray) -> ExpertDataset:
        slices = self.episode_slices()
        idx = np.concatenate([np.arange(slices[e].start, slices[e].stop) for e in episodes])
        return ExpertDataset(
            self.observations[idx],
            self.actions[idx],
            self.rewards[idx],
            self.episode_starts[idx],
            dict(self.metadata),
            None if self.executed_actions is None else self.executed_actions[idx],
        )

    @property
    def actions_executed(self) -> np.ndarray:
        """The actions the environment received."""
        return self.actions if self.executed_actions is None else self.executed_actions

    def split(self, val_fraction: float, seed: int) -> tuple[ExpertDataset, ExpertDataset]:
        """Split by whole episodes (at least one in each part)."""
        check_range("val_fraction", val_fraction, 0.0, 1.0, low_inclusive=False,
                    high_inclusive=False)
        n = self.n_episodes
        if n < MIN_SPLIT_EPISODES:
            raise ValueError(
                f"split needs at least {MIN_SPLIT_EPISODES} episodes, the dataset has {n}"
            )
        order = np.random.default_rng(seed).permutation(n)
        n_val = min(n - 1, max(1, round(val_fraction * n)))
        return self.select_episodes(np.sort(order[n_val:])), self.select_episodes(
            np.sort(order[:n_val])
        )

    @staticmethod
    def concatenate(parts: list[ExpertDataset], metadata: dict[str, Any]) -> ExpertDataset:
        return ExpertDataset(
            np.concatenate([p.observations for p in parts]).astype(np.float32),
            np.concatenate([p.actions for p in parts]).astype(np.float32),
            np.concatenate([p.rewards for p in parts]).astype(np.float32),
            np.concatenate([p.episode_starts for p in parts]).astype(bool),
            metadata,
            np.concatenate([p.actions_executed for p in parts]).astype(np.float32),
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write atomically as ``.npz``."""
        meta = json.dumps(to_jsonable({"schema_version": SCHEMA_VERSION, **self.metadata}))

        def write(tmp: Path) -> None:
            with tmp.open("wb") as f:
                np.savez_compressed(
                    f,
                    observations=self.observations.astype(np.float32),
                    actions=self.actions.astype(np.float32),
                    rewards=self.rewards.astype(np.float32),
                    episode_starts=self.episode_starts.astype(bool),
                    executed_actions=self.actions_executed.astype(np.float32),
                    metadata=np.array(meta),
                )

        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | os.PathLike[str], env: gym.Env | None = None) -> ExpertDataset:
        """Read and validate a dataset; with ``env``, also check it was made for that env."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"expert dataset {str(p)!r} does not exist")
        try:
            with np.load(p, allow_pickle=False) as z:
                missing = [k for k in (*_ARRAYS, "metadata") if k not in z.files]
                if missing:
                    raise ValueError(f"expert dataset {str(p)!r} lacks arrays {missing}")
                arrays = {k: z[k] for k in _ARRAYS}
                executed = z["executed_actions"] if "executed_actions" in z.files else None
                meta = json.loads(str(z["metadata"]))
        except (zipfile.BadZipFile, EOFError, OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"expert dataset {str(p)!r} is truncated or corrupt: {exc}") from exc
        except ValueError as exc:
            if "lacks arrays" in str(exc):
                raise
            raise ValueError(f"expert dataset {str(p)!r} is truncated or corrupt: {exc}") from exc
        version = meta.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ValueError(
                f"expert dataset {str(p)!r} has schema_version {version!r}; this version of "
                f"wair-gym reads {SCHEMA_VERSION}"
            )
        ds = cls(metadata=meta, executed_actions=executed, **arrays)
        if env is not None:
            ds.check_matches(env)
        return ds

    def check_matches(self, env: gym.Env) -> None:
        """Raise ValueError unless the dataset's spaces and config hash match ``env``."""
        obs_space = _space_summary(env.observation_space)
        act_space = _space_summary(env.action_space)
        if self.metadata.get("observation_space", obs_space)["shape"] != obs_space.get("shape"):
            raise ValueError(
                f"dataset observation shape {self.metadata['observation_space']['shape']} does "
                f"not match the environment's {obs_space.get('shape')}"
            )
        if self.metadata.get("action_space", act_space)["shape"] != act_space.get("shape"):
            raise ValueError(
                f"dataset action shape {self.metadata['action_space']['shape']} does not match "
                f"the environment's {act_space.get('shape')}"
            )
        if self.observations.shape[1:] != tuple(obs_space.get("shape", ())):
            raise ValueError(
                f"dataset observations have shape {self.observations.shape[1:]}, the environment "
                f"observes {tuple(obs_space.get('shape', ()))}"
            )
        want = self.metadata.get("env_config_hash")
        have = env_config_hash(env)
        if want is not None and want != have:
            raise ValueError(
                f"dataset was made for an environment with config hash {want}, this one has "
                f"{have} (env_kwargs differ: slope, friction, modes or rewards); regenerate the "
                "dataset or build the environment with the dataset's metadata['env_kwargs']"
            )
