"""Per-episode metrics from the environment's ``info``, and their mean and spread over episodes.

:class:`BatchEpisodeMetrics` accumulates the episodes of many robots at once from a vector
env's stacked infos (training logs and policy evaluation use it); :class:`EpisodeMetrics` is a
batch of one fed with a single env's info (the evaluation runner). Both apply the same rules.
"""

from __future__ import annotations

from collections.abc import Mapping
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
    "edf_peak_command_frac",
    "thrust_saturation_frac",
    "falls",
)
"""Keys of every controller's entry in ``metrics.json``."""

CONE_SATURATION_LEVEL = 0.95
"""A stance foot counts as saturating its cone when mu_eff exceeds this fraction of mu."""


class BatchEpisodeMetrics:
    """The running episode of each of ``n`` robots, updated from stacked infos (dicts of arrays
    with a leading robot axis, Gymnasium's vector-env form).

    - ``thrust_energy``: integral of |f_t|^2 dt over the episode, N^2 s (the paper's force cost).
    - ``max_mu_eff``, ``min_normal_force_N``, ``cone_saturation_frac``: over the stance feet of
      every step (saturating: mu_eff above ``CONE_SATURATION_LEVEL`` mu).
    - ``edf_peak_command_frac``: the largest thrust any EDF was commanded, over its limit (1: an
      EDF ran at its limit).
    - ``thrust_saturation_frac``: fraction of the steps whose thrust command the EDFs could not
      follow (``info["thrust_saturated"]``: an EDF's command beyond its limit was cut to it).
    - ``reward_terms``: each weighted reward term summed over the episode (they sum to its return).
    After a physics error a robot's episode takes no further steps into account.
    """

    def __init__(self, n: int, dt_s: float) -> None:
        self.n, self.dt_s = n, float(dt_s)
        self.success, self.fell, self.physics_error = (np.zeros(n, bool) for _ in range(3))
        self.distance_m, self.start_distance_m = np.full(n, np.nan), np.full(n, np.nan)
        self.foot_slip_m, self.max_mu_eff, self.thrust_energy = (np.zeros(n) for _ in range(3))
        self.edf_peak_command_frac = np.zeros(n)
        self.saturated_steps = np.zeros(n, np.int64)
        self.min_normal_force_N = np.full(n, np.inf)
        self.stance_foot_steps, self.saturated_foot_steps, self.steps = (
            np.zeros(n, np.int64) for _ in range(3)
        )
        self.term_sums: dict[str, np.ndarray] = {}

    def reset(self, rows: np.ndarray, infos: Mapping[str, Any] | None = None) -> None:
        """Start new episodes in ``rows`` (bool (n,)); ``infos`` (the reset infos) give their
        starting distance."""
        for arr in (self.success, self.fell, self.physics_error):
            arr[rows] = False
        for arr in (self.foot_slip_m, self.max_mu_eff, self.thrust_energy,
                    self.stance_foot_steps, self.saturated_foot_steps, self.steps,
                    self.edf_peak_command_frac, self.saturated_steps):
            arr[rows] = 0
        self.min_normal_force_N[rows] = np.inf
        for sums in self.term_sums.values():
            sums[rows] = 0.0
        start = np.nan if infos is None else np.asarray(infos["distance_along_slope_m"], float)
        self.start_distance_m[rows] = start if np.ndim(start) == 0 else start[rows]
        self.distance_m[rows] = self.start_distance_m[rows]

    def update(self, infos: Mapping[str, Any], rows: np.ndarray) -> None:
        """Add one step of the robots in ``rows`` (bool (n,)) from the step's stacked infos."""
        self.steps[rows] += 1
        error = rows & np.asarray(infos["physics_error"], bool)
        self.physics_error |= error
        ok = rows & ~self.physics_error
        if not ok.any():
            return
        self.distance_m[ok] = np.asarray(infos["distance_along_slope_m"], float)[ok]
        self.foot_slip_m[ok] = np.asarray(infos["foot_slip_m"], float)[ok]
        stance = np.asarray(infos["stance_feet"], bool) & ok[:, None]
        mu_eff = np.asarray(infos["mu_eff"], float)
        normal = np.asarray(infos["normal_force_N"], float)
        mu = np.asarray(infos["mu"], float).reshape(-1)
        self.max_mu_eff = np.maximum(self.max_mu_eff, np.where(stance, mu_eff, 0.0).max(axis=1))
        self.stance_foot_steps += stance.sum(axis=1)
        self.saturated_foot_steps += (stance & (mu_eff > CONE_SATURATION_LEVEL * mu[:, None])).sum(axis=1)
        self.min_normal_force_N = np.minimum(
            self.min_normal_force_N, np.where(stance, normal, np.inf).min(axis=1)
        )
        f_t = np.asarray(infos["thrust_wrench"], float)[:, :3]
        self.thrust_energy[ok] += np.einsum("ij,ij->i", f_t, f_t)[ok] * self.dt_s
        edf = np.asarray(infos["edf_command_fraction"], float).max(axis=1)
        self.edf_peak_command_frac[ok] = np.maximum(self.edf_peak_command_frac, edf)[ok]
        self.saturated_steps += ok & np.asarray(infos["thrust_saturated"], bool)
        self.success |= ok & np.asarray(infos["is_success"], bool)
        self.fell |= ok & np.asarray(infos["fell"], bool)
        for name, values in infos.get("reward_terms", {}).items():
            if name.startswith("_"):
                continue
            sums = self.term_sums.setdefault(name, np.zeros(self.n))
            sums[ok] += np.asarray(values, float)[ok]

    def summary(self, i: int) -> dict[str, float]:
        """Robot ``i``'s episode so far: every metric of :data:`METRIC_NAMES`, and ``return``
        and ``reward/<term>`` when the infos held reward terms."""
        stance_steps = int(self.stance_foot_steps[i])
        frac = self.saturated_foot_steps[i] / stance_steps if stance_steps else 0.0
        min_fn = self.min_normal_force_N[i]
        out = {
            "success_rate": float(self.success[i]),
            "distance_along_slope_m": float(self.distance_m[i]),
            "foot_slip_m": float(self.foot_slip_m[i]),
            "max_mu_eff": float(self.max_mu_eff[i]),
            "cone_saturation_frac": float(frac),
            "min_normal_force_N": float(min_fn) if np.isfinite(min_fn) else 0.0,
            "thrust_energy": float(self.thrust_energy[i]),
            "edf_peak_command_frac": float(self.edf_peak_command_frac[i]),
            "thrust_saturation_frac": (
                float(self.saturated_steps[i] / self.steps[i]) if self.steps[i] else 0.0
            ),
            "falls": float(self.fell[i]),
        }
        if self.term_sums:
            out["return"] = float(sum(s[i] for s in self.term_sums.values()))
            out.update({f"reward/{k}": float(s[i]) for k, s in self.term_sums.items()})
        return out


class EpisodeMetrics:
    """One episode of a single env (:class:`BatchEpisodeMetrics` of one robot)."""

    def __init__(self, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self._batch = BatchEpisodeMetrics(1, dt_s)

    @staticmethod
    def _stacked(info: Mapping[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in info.items():
            out[key] = (
                {k: np.asarray([v]) for k, v in value.items()} if isinstance(value, Mapping)
                else np.asarray([value])
            )
        return out

    def start(self, info: Mapping[str, Any]) -> None:
        self._batch.reset(np.ones(1, bool), self._stacked(info))

    def update(self, info: Mapping[str, Any]) -> None:
        self._batch.update(self._stacked(info), np.ones(1, bool))

    def summary(self) -> dict[str, float]:
        """The metrics of :data:`METRIC_NAMES`, the return and every reward term's sum."""
        return self._batch.summary(0)


def aggregate(
    episodes: list[dict[str, float]], extra: tuple[str, ...] = ()
) -> dict[str, dict[str, float]]:
    """Mean, standard deviation, min and max over episodes of every metric of
    :data:`METRIC_NAMES`, of the return when the episodes have one (envs with reward terms) and
    of the ``extra`` keys of the episodes' rows."""
    names = METRIC_NAMES + (("return",) if episodes and "return" in episodes[0] else ()) + extra
    out: dict[str, dict[str, float]] = {}
    for name in names:
        vals = np.array([e[name] for e in episodes], dtype=float)
        out[name] = {
            "mean": float(np.mean(vals)),
            "std": float(np.std(vals)),
            "min": float(np.min(vals)),
            "max": float(np.max(vals)),
        }
    out["episodes"] = {"count": float(len(episodes))}
    return out
