"""``keep_best``'s candidates on disk, so that an interrupted run still chooses among them.

With ``ppo.keep_best`` the final policy is the best evaluated weights no worse than the policy PPO
started from (:class:`~wair_gym.training.monitoring.SeededEvalCallback`). Those weights live in
memory; a run interrupted after its best evaluation and resumed from a later checkpoint would lose
them and end with a worse policy. So every evaluated policy that becomes the best is also written
to ``<run>/best_evaluations/best_<step>.pt``: its weights, observation statistics and result, in
torch's weights-only format (loading it runs no code).

A session resumed at N steps redoes what came after N, as its TensorBoard log does
(:mod:`wair_gym.training.tb_events`): it starts from the last candidate at or before N, and the
candidates after N (evaluations of weights that training is about to replace) are moved to
``best_evaluations/aborted-<UTC time>/``, kept but no longer candidates.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.running_mean_std import RunningMeanStd

from wair_gym.runs.atomic import atomic_write
from wair_gym.training.tb_events import aborted_dir

CANDIDATES_DIR = "best_evaluations"
_NAME = re.compile(r"best_(\d+)\.pt")


def candidate_path(folder: str | Path, step: int) -> Path:
    return Path(folder) / f"best_{int(step):010d}.pt"


def save_candidate(
    folder: str | Path, step: int, metrics: dict[str, float], policy_state: dict[str, Any],
    obs_rms: RunningMeanStd,
) -> Path:
    """Write one evaluated policy, atomically."""
    record = {
        "step": int(step),
        "metrics": {k: float(v) for k, v in metrics.items()},
        "policy_state": {k: v.detach().cpu() for k, v in policy_state.items()},
        "obs_mean": torch.from_numpy(np.asarray(obs_rms.mean, np.float64).copy()),
        "obs_var": torch.from_numpy(np.asarray(obs_rms.var, np.float64).copy()),
        "obs_count": float(obs_rms.count),
    }
    return atomic_write(candidate_path(folder, step), lambda tmp: torch.save(record, tmp))


def _steps(folder: Path) -> list[int]:
    found = (_NAME.fullmatch(p.name) for p in folder.glob("best_*.pt")) if folder.is_dir() else ()
    return sorted(int(m.group(1)) for m in found if m is not None)


def load_candidate(
    folder: str | Path, up_to_step: int
) -> tuple[int, dict[str, float], dict[str, Any], RunningMeanStd] | None:
    """(step, metrics, policy weights, observation statistics) of the last candidate at or before
    ``up_to_step``: the best evaluation up to there, since each candidate beat the one before."""
    steps = [s for s in _steps(Path(folder)) if s <= up_to_step]
    if not steps:
        return None
    record = torch.load(candidate_path(folder, steps[-1]), weights_only=True)
    mean = record["obs_mean"].numpy()
    obs_rms = RunningMeanStd(shape=mean.shape)
    obs_rms.mean, obs_rms.var = mean, record["obs_var"].numpy()
    obs_rms.count = record["obs_count"]
    return int(record["step"]), dict(record["metrics"]), dict(record["policy_state"]), obs_rms


def set_aside_candidates(folder: str | Path, after_step: int | None) -> Path | None:
    """Move the candidates after ``after_step`` (None: all) into a new ``aborted-*`` folder;
    return it, or None if none had to move."""
    root = Path(folder)
    later = [s for s in _steps(root) if after_step is None or s > after_step]
    if not later:
        return None
    aside = aborted_dir(root)
    aside.mkdir(parents=True)
    for step in later:
        path = candidate_path(root, step)
        path.replace(aside / path.name)
    return aside
