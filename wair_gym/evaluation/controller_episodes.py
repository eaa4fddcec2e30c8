"""One controller's seeded episodes on one scenario, as one row of numbers: what the feasibility
map puts in a cell and what an evaluation sweep gathers per task."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from wair_gym.controllers import BASELINES, make_baseline
from wair_gym.evaluation.metrics import METRIC_NAMES

if TYPE_CHECKING:
    from wair_gym.controllers.base import Controller

CONTROLLER_NAMES: tuple[str, ...] = (*BASELINES, "policy")
"""Controllers by name: the trot alone, the open-loop plan, the MPC, a trained policy."""


def build_controller(
    name: str, policy: Controller | None = None, policy_dir: str | None = None,
    policy_kind: str = "final",
) -> Controller:
    """The controller ``name``; the planners plan for the episode's nominal ramp and robot. A
    policy is ``policy`` if given, else loaded from ``policy_dir``."""
    if name in BASELINES:
        return make_baseline(name)
    if name == "policy":
        if policy is not None:
            return policy
        if policy_dir is not None:
            from wair_gym.controllers.policy import PolicyController

            return PolicyController(policy_dir, which=policy_kind)
        raise ValueError("controller 'policy' needs a policy run folder")
    raise ValueError(f"controller must be one of {', '.join(CONTROLLER_NAMES)}; got {name!r}")


def controller_episodes(
    controller: Controller, env_id: str, env_kwargs: dict[str, Any], episodes: int, seed: int
) -> dict[str, Any]:
    """Successes over the seeded episodes ``seed`` .. ``seed + episodes - 1`` and the mean of
    every metric. A planner that cannot plan the scenario (refused by the statics or not
    converged) fails every episode, and ``error`` says why."""
    from wair_gym.collocation import InfeasibleScenarioError
    from wair_gym.evaluation.runner import run_episodes

    t0 = time.perf_counter()
    try:
        res = run_episodes(controller, env_id, env_kwargs, episodes, seed, progress=False)
    except (InfeasibleScenarioError, RuntimeError) as exc:
        # What plan_for raises for a refused or unsolved plan.
        return {"successes": 0, "episodes": episodes, "success_rate": 0.0,
                **{m: None for m in METRIC_NAMES if m != "success_rate"},
                "error": f"{type(exc).__name__}: {exc}", "time_s": time.perf_counter() - t0}
    successes = round(sum(e["success_rate"] for e in res.episodes))
    summary = res.summary
    return {"successes": successes, "episodes": episodes, "success_rate": successes / episodes,
            **{m: summary[m]["mean"] for m in METRIC_NAMES if m != "success_rate"},
            "error": None, "time_s": time.perf_counter() - t0}
