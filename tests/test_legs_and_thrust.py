"""eval/legs_and_thrust.py: the planners are the same thrust-only controllers on the residual env,
and the legs' statistics measure the residuals the env executed."""

from __future__ import annotations

from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _scripts import load_script

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.controllers import make_baseline


def _script() -> ModuleType:
    return load_script("eval/legs_and_thrust.py")


class _WithResidual:
    """The collocation plan's thrust with a constant offset on every leg target."""

    name = "collocation+residual"

    def __init__(self, residual: float) -> None:
        self.plan = make_baseline("collocation")
        self.residual = residual

    def reset(self, env: Any) -> None:
        self.plan.reset(env)

    def act(self, obs: np.ndarray, env: Any) -> np.ndarray:
        a = np.asarray(self.plan.act(obs, env), dtype=np.float32).copy()
        a[env.n_thrust_actions:] = self.residual
        return a


def test_planners_on_the_residual_env_are_the_thrust_only_episodes() -> None:
    script = _script()
    rows = {}
    for env_id in ("WairHusky-v1", "WairHuskyResidual-v1"):
        env = gym.make(env_id)
        rows[env_id] = script.episode(env, make_baseline("collocation"), seed=3)
        env.close()
    a, b = rows["WairHusky-v1"], rows["WairHuskyResidual-v1"]
    assert a["success_rate"] == b["success_rate"] == 1.0
    for key in ("thrust_energy", "min_normal_force_N", "bound_N2s", "body_height_m"):
        assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12), key
    assert b["mean_abs_residual_rad"] == 0.0
    # The torso's COM rides about a leg's length above the incline, body parallel to it.
    assert 0.2 < b["body_height_m"] < 0.5
    assert abs(b["pitch_error_deg"]) < 3.0


def test_residual_statistics_are_the_executed_offsets() -> None:
    script = _script()
    env = gym.make("WairHuskyResidual-v1")
    # 1.5 is clipped to the Box: every executed offset is the full residual_limit_rad (0.2).
    row = script.episode(env, _WithResidual(1.5), seed=0)
    env.close()
    assert env.unwrapped.n_residual_actions == 8 and env.unwrapped.n_thrust_actions == 3
    assert row["mean_abs_residual_rad"] == pytest.approx(0.2)
    assert row["max_abs_residual_rad"] == pytest.approx(0.2)
