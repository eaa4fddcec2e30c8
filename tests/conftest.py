"""Shared test set-up: headless rendering, and the tiny training run several tests read."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from _policy_run import PolicyRun

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def policy_run(tmp_path_factory: pytest.TempPathFactory) -> PolicyRun:
    """A tiny WairHusky-v1 run with 1,000 observations of its policy (tests/_policy_run.py)."""
    from _policy_run import make_policy_run

    return make_policy_run(tmp_path_factory.mktemp("policy_run") / "run")
