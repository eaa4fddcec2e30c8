"""Gymnasium ids of the WairHusky environments (registered on ``import wair_gym``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from wair_gym.core.validation import check_choice
from wair_gym.gait.schedule import TrotConfig

CONTROL_HZ = 50
EPISODE_S = 8.0
"""The paper's plan takes 6 s to climb 1.5 m along the slope; 2 s more leaves room to finish."""
MAX_EPISODE_STEPS = int(EPISODE_S * CONTROL_HZ)
FOOTHOLD_SPACING_3D_V2_M = 0.01
"""WairHusky3D-v2's foothold grid: the 5 cm grid of the earlier ids rounds the trot's foothold,
which follows its hip when the hip trails the reference, to whole 5 cm steps from the plan's,
so the feet of a lagging body land off where the open-loop plan assumes them and that plan
climbs less often; the 1 cm grid keeps them near the plan's."""

ENV_IDS: dict[str, dict[str, object]] = {
    # The paper's task: sagittal-plane robot, the policy commands the COM thrust wrench (fx, fz, my).
    "WairHusky-v0": {"body_mode": "sagittal", "action_mode": "wrench", "leg_mode": "trot"},
    # Full 3-D body and 6-D wrench.
    "WairHusky3D-v0": {"body_mode": "3d", "action_mode": "wrench", "leg_mode": "trot"},
    # Thrust wrench plus bounded residuals on the trot's joint targets.
    "WairHuskyResidual-v0": {
        "body_mode": "sagittal", "action_mode": "wrench", "leg_mode": "trot_residual"
    },
    # One thrust vector per EDF instead of a wrench.
    "WairHuskyEDF-v0": {"body_mode": "sagittal", "action_mode": "edf", "leg_mode": "trot"},
}


# -v1: the same tasks with the reward of version v1 (``REWARD_VERSIONS`` in
# wair_gym.envs.reward_config; the env's Version History says why).
ENV_IDS.update({
    env_id.replace("-v0", "-v1"): {**kwargs, "reward_version": "v1"}
    for env_id, kwargs in list(ENV_IDS.items())
})


# -v2 of the 3-D body: v1's reward, and a trot that steps on the footholds the collocation plan
# assumes, on a 1 cm grid (the env's Version History says why).
ENV_IDS["WairHusky3D-v2"] = {
    **ENV_IDS["WairHusky3D-v1"], "centre_footholds_on_com": False,
    "trot": TrotConfig(foothold_spacing_m=FOOTHOLD_SPACING_3D_V2_M),
}


# -v3 of the 3-D body: v2's robot and the reward of version v3 (more weight on roll, fans kept
# inside their limits), for the 3-D robust task (domain_randomization="robust3d").
ENV_IDS["WairHusky3D-v3"] = {**ENV_IDS["WairHusky3D-v2"], "reward_version": "v3"}


def register_envs() -> None:
    """Register every id once (importing twice is harmless)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="wair_gym.envs.wair_husky:WairHuskyEnv",
            vector_entry_point="wair_gym.envs.vector:WairHuskyVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=dict(kwargs),
        )


def wair_env_id_rule(name: str, value: Any) -> str:
    """A WairHusky environment id (the model-based controllers and experts need one)."""
    return str(check_choice(name, value, tuple(ENV_IDS)))


def gym_env_id_rule(name: str, value: Any) -> str:
    """Any registered Gymnasium id (training also works on other continuous-action envs)."""
    register_envs()
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name} must be a non-empty string, got {value!r}")
    if value not in gym.registry:
        raise ValueError(
            f"{name} {value!r} is not a registered Gymnasium id (the WairHusky ids: "
            f"{', '.join(ENV_IDS)})"
        )
    return value


def check_env_kwargs(name: str, env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` if a WairHusky ``env_id`` accepts them (its config's rules, the same the
    environment and every command apply); else a one-line ValueError naming ``name``. Nothing is
    built, so a command checks them before it creates anything. Other ids are not checked."""
    if env_id not in ENV_IDS:
        return env_kwargs
    import inspect

    from wair_gym.envs.config import WairHuskyConfig

    # gymnasium.make's own arguments (max_episode_steps, ...) are not the environment's.
    own = set(inspect.signature(gym.make).parameters)
    env_only = {k: v for k, v in env_kwargs.items() if k not in own}
    try:
        WairHuskyConfig.from_kwargs(kwargs={**ENV_IDS[env_id], **env_only})
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{name} {' '.join(str(exc).split())}") from None
    return env_kwargs
