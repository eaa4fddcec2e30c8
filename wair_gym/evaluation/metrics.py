"""Per-episode metrics from the environment's ``info``, and their mean and spread over episodes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

METRIC_NAMES: tuple[str, ...] = (
    "success_rate",
    "distance_along_slope_m",
    "foot_slip_m",
    "max_mu_eff",
    "cone_saturation_frac",
    "min_normal_force_N",
    "thrust_energy",
    "falls",
)
"""Keys of every controller's entry in ``metrics.json``."""

CONE_SATURATION_LEVEL = 0.95
"""A stance foot counts as saturating its cone when mu_eff exceeds this fraction of mu."""


@dataclass
class EpisodeMetrics:
    """Accumulates one episode's metrics step by step."""

    dt_s: float
    success: bool = False
    fell: bool = False
    physics_error: bool = False
    distance_along_slope_m: float = float("nan")
    start_distance_m: float = float("nan")
    foot_slip_m: float = 0.0
    max_mu_eff: float = 0.0
    stance_foot_steps: int = 0
    saturated_foot_steps: int = 0
    min_normal_force_N: float = float("inf")
    thrust_energy: float = 0.0
    """Integral of |f_t|^2 dt over the episode, N^2 s."""
    steps: int = 0
    distances_m: list[float] = field(default_factory=list)

    def start(self, info: dict[str, Any]) -> None:
        self.start_distance_m = float(info["distance_along_slope_m"])
        self.distance_along_slope_m = self.start_distance_m

    def update(self, info: dict[str, Any]) -> None:
        self.steps += 1
        if info.get("physics_error", False):
            self.physics_error = True
            return
        self.distance_along_slope_m = float(info["distance_along_slope_m"])
        self.distances_m.append(self.distance_along_slope_m)
        self.foot_slip_m = float(info["foot_slip_m"])
        stance = np.asarray(info["stance_feet"], dtype=bool)
        if stance.any():
            mu_eff = np.asarray(info["mu_eff"])[stance]
            self.max_mu_eff = max(self.max_mu_eff, float(mu_eff.max()))
            self.stance_foot_steps += int(stance.sum())
            self.saturated_foot_steps += int(np.sum(mu_eff > CONE_SATURATION_LEVEL * info["mu"]))
            fn = np.asarray(info["normal_force_N"])[stance]
            self.min_normal_force_N = min(self.min_normal_force_N, float(fn.min()))
        f_t = np.asarray(info["thrust_wrench"])[:3]
        self.thrust_energy += float(f_t @ f_t) * self.dt_s
        self.success = self.success or bool(info.get("is_success", False))
        self.fell = self.fell or bool(info.get("fell", False))

    def summary(self) -> dict[str, float]:
        frac = self.saturated_foot_steps / self.stance_foot_steps if self.stance_foot_steps else 0.0
        return {
            "success_rate": float(self.success),
            "distance_along_slope_m": self.distance_along_slope_m,
            "foot_slip_m": self.foot_slip_m,
            "max_mu_eff": self.max_mu_eff,
            "cone_saturation_frac": frac,
            "min_normal_force_N": (
                self.min_normal_force_N if np.isfinite(self.min_normal_force_N) else 0.0
            ),
            "thrust_energy": self.thrust_energy,
            "falls": float(self.fell),
        }


def aggregate(episodes: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """Mean, standard deviation, min and max of every metric over episodes."""
    out: dict[str, dict[str, float]] = {}
    for name in METRIC_NAMES:
        vals = np.array([e[name] for e in episodes], dtype=float)
        out[name] = {
            "mean": float(np.mean(vals)),
            "std": float(np.std(vals)),
            "min": float(np.min(vals)),
            "max": float(np.max(vals)),
        }
    out["episodes"] = {"count": float(len(episodes))}
    return out

