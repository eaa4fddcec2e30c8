"""keep_best's candidates on disk (wair_gym.training.candidates): written as the best changes,
read back up to a step, set aside past it."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from wair_gym.runs.run_folder import silent_logger
from wair_gym.training.candidates import (
    load_candidate,
    save_candidate,
    set_aside_candidates,
)
from wair_gym.training.monitoring import SeededEvalCallback, Snapshot
from wair_gym.training.pendulum_expert import PENDULUM_ID


def _rms(value: float) -> RunningMeanStd:
    rms = RunningMeanStd(shape=(3,))
    rms.mean, rms.var, rms.count = np.full(3, value), np.full(3, 2 * value), 7.5
    return rms


def _weights(value: float) -> dict[str, torch.Tensor]:
    return {"a.weight": torch.full((2, 3), value), "a.bias": torch.full((2,), -value)}


def test_a_candidate_reads_back_as_written(tmp_path: Path) -> None:
    save_candidate(tmp_path, 64, {"return": -3.5, "success_rate": 0.25}, _weights(1.5), _rms(0.5))
    step, metrics, weights, rms = load_candidate(tmp_path, 64)  # type: ignore[misc]
    assert (step, metrics) == (64, {"return": -3.5, "success_rate": 0.25})
    assert all(torch.equal(weights[k], v) for k, v in _weights(1.5).items())
    assert np.array_equal(rms.mean, np.full(3, 0.5)) and np.array_equal(rms.var, np.full(3, 1.0))
    assert rms.count == 7.5


def test_the_last_candidate_up_to_a_step_is_read_and_later_ones_are_set_aside(
    tmp_path: Path,
) -> None:
    for step in (64, 192, 320):
        save_candidate(tmp_path, step, {"return": float(step)}, _weights(step), _rms(1.0))
    assert load_candidate(tmp_path, 63) is None
    assert load_candidate(tmp_path, 200)[0] == 192  # type: ignore[index]
    assert load_candidate(tmp_path, 10**9)[0] == 320  # type: ignore[index]

    aside = set_aside_candidates(tmp_path, 192)
    assert aside is not None and aside.parent == tmp_path and aside.name.startswith("aborted-")
    assert [p.name for p in aside.iterdir()] == ["best_0000000320.pt"]
    assert load_candidate(tmp_path, 10**9)[0] == 192  # type: ignore[index]
    assert set_aside_candidates(tmp_path, 192) is None
    set_aside_candidates(tmp_path, None)  # a restart: none of them is a candidate
    assert load_candidate(tmp_path, 10**9) is None


class _Returns:
    """An evaluator whose evaluations return the given returns in turn."""

    def __init__(self, returns: list[float]) -> None:
        self.returns = list(returns)

    def __call__(self, model: PPO, normalizer: VecNormalize) -> dict[str, float]:
        return {"return": self.returns.pop(0)}


@pytest.mark.parametrize("restored", [False, True])
def test_each_new_best_is_written_and_nothing_else(tmp_path: Path, restored: bool) -> None:
    venv = VecNormalize(DummyVecEnv([lambda: gym.make(PENDULUM_ID)]), norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0,
                policy_kwargs={"net_arch": [8]})
    model.set_logger(silent_logger())  # SB3's configure(None) makes a folder in the temp dir
    start = Snapshot(0, {"return": -10.0}, model.policy.state_dict(), venv.obs_rms.copy())
    # A resumed run's earlier best (return -4) must be beaten, not merely the start's -10.
    earlier = Snapshot(32, {"return": -4.0}, _weights(9.0), _rms(3.0)) if restored else None
    callback = SeededEvalCallback(
        _Returns([-8.0, -12.0, -3.0, -5.0]), venv, 0,  # type: ignore[arg-type]
        start=start, best=earlier, candidates_dir=tmp_path,
    )
    callback.init_callback(model)
    for step in (64, 128, 192, 256):
        model.num_timesteps = callback.num_timesteps = step
        with torch.no_grad():
            for p in model.policy.parameters():
                p.fill_(step)  # weights that say which evaluation they were
        callback.evaluate()
    written = sorted(p.name for p in tmp_path.glob("best_*.pt"))
    if restored:
        assert written == ["best_0000000192.pt"]
    else:
        assert written == ["best_0000000064.pt", "best_0000000192.pt"]
    step, metrics, weights, _ = load_candidate(tmp_path, 10**9)  # type: ignore[misc]
    assert (step, metrics, callback.best.step) == (192, {"return": -3.0}, 192)  # type: ignore[union-attr]
    assert all(bool((w == 192).all()) for w in weights.values())
    venv.close()
