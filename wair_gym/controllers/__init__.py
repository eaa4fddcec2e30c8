"""Controllers that drive a WairHusky environment: observation or state in, env action out."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from wair_gym.controllers.base import Controller

BASELINES: tuple[str, ...] = ("none", "collocation", "mpc")
"""The model-based controllers by name: the trot alone, the open-loop plan, the MPC."""


def make_baseline(name: str) -> Controller:
    """A baseline by name (the planners plan for the episode's nominal ramp and robot)."""
    if name == "none":
        from wair_gym.controllers.base import NoThrustController

        return NoThrustController()
    if name == "collocation":
        from wair_gym.controllers.collocation import CollocationController

        return CollocationController()
    if name == "mpc":
        from wair_gym.controllers.mpc import MPCController

        return MPCController()
    raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(BASELINES)}")
