"""Fault injection: ``wair-train`` SIGKILLed at a point (during cloning, during the exploration
sweep, mid-PPO, while writing a checkpoint), then ``--resume``d, ends where the run that was never
interrupted ends: the same final policy bit for bit, the same step count, the same TensorBoard
steps (none repeated, none skipped) and no partial file.

A tiny WairHusky-v1 run on a made-up dataset: 3 cloning epochs, the start's evaluation and the
exploration sweep (one episode per candidate), 4 PPO rollouts of 4 x 32 steps with a checkpoint
after each.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from _tb import assert_steps_increase

from wair_gym.experts.dataset import ExpertDataset, dataset_metadata

ENV_KWARGS = {"slope_deg": 10.0}
KILLER = Path(__file__).with_name("_kill_train.py")
TOTAL = 512
ROLLOUT = 128
RUN = [
    "--env", "WairHusky-v1", "--env-kwargs", json.dumps(ENV_KWARGS), "--seed", "11",
    "--bc-epochs", "3", "--bc-batch-size", "32", "--bc-eval-episodes", "0",
    "--bc-exploration-episodes", "1", "--ppo-timesteps", str(TOTAL), "--ppo-n-envs", "4",
    "--ppo-n-steps", "32", "--ppo-batch-size", "64", "--ppo-n-epochs", "1",
    "--ppo-net-arch", "16", "16", "--ppo-checkpoint-every-steps", str(ROLLOUT),
    "--ppo-eval-every-steps", "256", "--ppo-eval-episodes", "1",
    "--ppo-reference-controllers", "--ppo-progress-every-steps", "0", "--quiet",
]


def made_up_dataset(path: Path) -> Path:
    """Two episodes of the env's own observations with random actions in [-1, 1]."""
    env = gym.make("WairHusky-v1", **ENV_KWARGS)
    rng = np.random.default_rng(0)
    obs_rows, actions, rewards, starts = [], [], [], []
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        for k in range(40):
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            obs_rows.append(obs)
            actions.append(action)
            starts.append(k == 0)
            obs, reward, term, trunc, _ = env.step(action)
            rewards.append(reward)
            if term or trunc:
                obs, _ = env.reset(seed=100 + episode)
    ds = ExpertDataset(np.array(obs_rows, np.float32), np.array(actions, np.float32),
                       np.array(rewards, np.float32), np.array(starts),
                       dataset_metadata(env, experts=["random"]))
    env.close()
    return ds.save(path)


def run_train(
    point: str, experts: Path, out: Path, *extra: str
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(KILLER), point, "--experts", str(experts), "--out", str(out), *RUN,
         *extra],
        capture_output=True, text=True, timeout=600,
    )


@pytest.fixture(scope="module")
def experts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return made_up_dataset(tmp_path_factory.mktemp("experts") / "random.npz")


@pytest.fixture(scope="module")
def uninterrupted(experts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("uninterrupted") / "run"
    proc = run_train("none", experts, out)
    assert proc.returncode == 0, proc.stderr
    return out


def final_weights(run: Path) -> dict[str, torch.Tensor]:
    from stable_baselines3 import PPO

    return PPO.load(run / "final_policy.zip", device="cpu").policy.state_dict()


def leftovers(run: Path) -> list[str]:
    """What a finished run folder must not hold: temporaries, staging, locks."""
    return sorted(str(p.relative_to(run)) for p in run.rglob(".*"))


KILL_POINTS = [
    pytest.param("mid_ppo", id="mid-PPO"),
    pytest.param("bc", id="during-BC"),
    pytest.param("exploration", id="during-exploration"),
    # About 30 s on two shared cores: with the benchmarks (-m slow).
    pytest.param("checkpoint", id="writing-a-checkpoint", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("point", KILL_POINTS)
def test_a_run_killed_and_resumed_ends_as_the_uninterrupted_run(
    point: str, experts: Path, uninterrupted: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    t0 = time.perf_counter()
    killed = run_train(point, experts, out)
    assert killed.returncode == -9, (killed.returncode, killed.stderr[-2000:])
    assert not (out / "train_summary.json").exists()
    resumed = run_train("none", experts, out, "--resume")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    elapsed = time.perf_counter() - t0

    summary = json.loads((out / "train_summary.json").read_text())
    reference = json.loads((uninterrupted / "train_summary.json").read_text())
    assert summary["num_timesteps"] == reference["num_timesteps"] == TOTAL
    assert summary["final_policy_steps"] == reference["final_policy_steps"]
    ours, theirs = final_weights(out), final_weights(uninterrupted)
    assert ours.keys() == theirs.keys()
    different = [k for k in ours if not torch.equal(ours[k], theirs[k])]
    assert not different, f"{point}: final weights differ in {different}"
    steps = assert_steps_increase(out / "tb")  # no step of a tag twice
    assert steps == assert_steps_increase(uninterrupted / "tb")  # none skipped either
    assert steps["charts/fps"] == list(range(ROLLOUT, TOTAL + 1, ROLLOUT))
    assert leftovers(out) == [], leftovers(out)
    print(f"{point}: killed and resumed in {elapsed:.1f} s")
