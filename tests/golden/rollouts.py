"""Golden rollouts: every registered id, single and vector (both autoreset modes), recorded once.

A rollout is 200 steps with fixed seeds and fixed actions; what it gives (observations, rewards,
termination flags and every numeric entry of ``info``) is stored in ``tests/golden/data/``.
A refactoring that changes none of the physics, rewards or observations must reproduce every
array bit for bit (``tests/test_golden_rollouts.py``).

Record anew (only after a deliberate change of behaviour, which then also needs a new env
version): ``python -m tests.golden.rollouts --record``.
"""

from __future__ import annotations

import argparse
import platform
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import wair_gym

DATA_DIR = Path(__file__).parent / "data"
N_STEPS = 200
N_VECTOR_ENVS = 3
SEED = 11
MODES: tuple[str, ...] = ("single", "robust", "NextStep", "SameStep")
"""``single``: ``gym.make``; ``robust``: the same under the robust task's domain randomisation;
the others: ``gym.make_vec`` with that autoreset mode."""


def cpu_name() -> str:
    """The processor's model name, stored beside the goldens (numba compiles for the host CPU)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def actions(n_steps: int, shape: tuple[int, ...], seed: int) -> np.ndarray:
    """Fixed actions: a forward-and-up thrust bias plus noise, so that episodes both climb and
    end (resets are part of what is recorded)."""
    rng = np.random.default_rng(seed)
    a = 0.6 * rng.uniform(-1.0, 1.0, size=(n_steps, *shape))
    a[..., :2] += 0.3
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def flatten_info(info: dict[str, Any], prefix: str = "info") -> dict[str, np.ndarray]:
    """Every numeric entry of ``info`` (nested dicts included) as an array, by dotted key."""
    out: dict[str, np.ndarray] = {}
    for key in sorted(info):
        value = info[key]
        name = f"{prefix}.{key}"
        if isinstance(value, dict):
            out.update(flatten_info(value, name))
            continue
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf":
            out[name] = arr
        elif arr.dtype == object:
            # final_obs / final_info of a vector env: entries are arrays, dicts or None.
            for i, item in enumerate(arr.reshape(-1)):
                if isinstance(item, dict):
                    out.update(flatten_info(item, f"{name}[{i}]"))
                elif item is not None:
                    out[f"{name}[{i}]"] = np.asarray(item)
    return out


def _stack(records: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per-step dicts as one array per key with a leading step axis. A key missing at some
    steps (a vector env's ``final_info`` exists only where an episode ended) is stored with
    zeros there and a ``key#present`` mask, so nothing is dropped or invented."""
    keys = sorted({k for r in records for k in r})
    out: dict[str, np.ndarray] = {}
    for key in keys:
        present = [r.get(key) for r in records]
        found = [v for v in present if v is not None]
        shapes = {(v.shape, v.dtype.str) for v in found}
        if len(shapes) != 1:
            raise ValueError(f"{key} changes shape or dtype during the rollout: {sorted(shapes)}")
        fill = np.zeros_like(found[0])
        out[key] = np.stack([fill if v is None else v for v in present])
        if len(found) != len(present):
            out[f"{key}#present"] = np.array([v is not None for v in present])
    return out


def rollout(env_id: str, mode: str) -> dict[str, np.ndarray]:
    """The arrays of one golden rollout of ``env_id`` in ``mode`` (one of MODES)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    records: list[dict[str, np.ndarray]] = []
    if mode in ("single", "robust"):
        kwargs = {"domain_randomization": "robust"} if mode == "robust" else {}
        env = gym.make(env_id, **kwargs)
        obs, info = env.reset(seed=SEED)
        records.append({"obs": np.asarray(obs), **flatten_info(info, "reset_info")})
        acts = actions(N_STEPS, env.action_space.shape, SEED)
        episode = 0
        for t in range(N_STEPS):
            obs, reward, terminated, truncated, info = env.step(acts[t])
            rec = {
                "obs": np.asarray(obs), "reward": np.asarray(reward, dtype=np.float64),
                "terminated": np.asarray(terminated), "truncated": np.asarray(truncated),
                **flatten_info(info),
            }
            if terminated or truncated:
                episode += 1
                obs, info = env.reset(seed=SEED + 1000 * episode)
                rec["reset_obs"] = np.asarray(obs)
                rec.update(flatten_info(info, "reset_info"))
            records.append(rec)
        env.close()
    else:
        env = gym.make_vec(
            env_id, num_envs=N_VECTOR_ENVS, vectorization_mode="vector_entry_point",
            autoreset_mode=mode, num_threads=1,
        )
        obs, info = env.reset(seed=SEED)
        records.append({"obs": np.asarray(obs), **flatten_info(info, "reset_info")})
        acts = actions(N_STEPS, env.action_space.shape, SEED)
        for t in range(N_STEPS):
            obs, reward, terminated, truncated, info = env.step(acts[t])
            records.append({
                "obs": np.asarray(obs), "reward": np.asarray(reward, dtype=np.float64),
                "terminated": np.asarray(terminated), "truncated": np.asarray(truncated),
                **flatten_info(info),
            })
        env.close()
    return _stack(records)


def golden_path(env_id: str, mode: str) -> Path:
    return DATA_DIR / f"{env_id}__{mode}.npz"


def record(env_ids: list[str]) -> None:
    DATA_DIR.mkdir(parents=True, exist_ok=True)
    (DATA_DIR / "CPU.txt").write_text(cpu_name() + "\n")
    for env_id in env_ids:
        for mode in MODES:
            arrays = rollout(env_id, mode)
            path = golden_path(env_id, mode)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, **arrays)
            tmp.replace(path)
            print(f"{path.name}: {len(arrays)} arrays", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--record", action="store_true", help="write the goldens anew")
    parser.add_argument("--env-id", action="append", help="only these ids (default: every id)")
    args = parser.parse_args()
    if not args.record:
        parser.error("nothing to do: pass --record")
    record(args.env_id or list(wair_gym.ENV_IDS))


if __name__ == "__main__":
    main()
