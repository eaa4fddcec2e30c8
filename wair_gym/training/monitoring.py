"""What a training run tells its researcher: episode metrics, seeded evaluations, reference lines.

- :class:`EpisodeMetricsCallback`: the training episodes' metrics (those ``wair-eval`` reports:
  success, thrust energy, smallest normal force, cone saturation) and every weighted reward term
  summed per episode, averaged over the episodes that ended in a rollout, written as
  ``episodes/<metric>`` and ``reward/<term>`` at that rollout's step.
- :class:`SeededEvalCallback`: the deterministic policy on the same seeded episodes every time
  (:func:`~wair_gym.evaluation.policy_eval.run_policy_episodes`), written as ``eval/<metric>``.
- :func:`reference_metrics` and :func:`log_reference_lines`: the model-based controllers on those
  same episodes, written as ``reference/<controller>/<metric>`` at the first and last step, with a
  TensorBoard custom-scalars layout that draws each next to the policy's ``eval/<metric>``.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecNormalize

from wair_gym.evaluation.metrics import BatchEpisodeMetrics, aggregate
from wair_gym.evaluation.policy_eval import episodes_env, run_policy_episodes
from wair_gym.training.candidates import save_candidate
from wair_gym.training.vec_adapter import GymVectorAdapter

log = logging.getLogger("wair_gym.training")

LOGGED_METRICS: tuple[str, ...] = (
    "success_rate", "thrust_energy", "min_normal_force_N", "cone_saturation_frac",
    "distance_along_slope_m", "return",
)
"""The metrics written for training episodes, evaluations and references."""

REFERENCE_CONTROLLERS: tuple[str, ...] = ("collocation", "mpc")


def policy_function(model: PPO, normalizer: VecNormalize, deterministic: bool = True) -> Callable[
    [np.ndarray], np.ndarray
]:
    """Raw observations -> the policy's actions, normalised with the run's statistics."""

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(normalizer.normalize_obs(obs), deterministic=deterministic)
        return action

    return act


def _adapter(venv: VecEnv) -> GymVectorAdapter | None:
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return venv if isinstance(venv, GymVectorAdapter) else None


def mean_metrics(episodes: Sequence[dict[str, float]]) -> dict[str, float]:
    """Mean of every key over episodes (the keys of the first)."""
    return {k: float(np.mean([e[k] for e in episodes])) for k in episodes[0]} if episodes else {}


class EpisodeMetricsCallback(BaseCallback):
    """Accumulates every training robot's episode from the batched env's stacked infos and
    records the means over the episodes that ended in the rollout (nothing for envs without a
    native vector env)."""

    def __init__(self) -> None:
        super().__init__()
        self._metrics: BatchEpisodeMetrics | None = None
        self._adapter: GymVectorAdapter | None = None
        self._ended: list[dict[str, float]] = []
        self.history: list[tuple[int, dict[str, float]]] = []
        """(step, means) of every rollout with ended episodes."""

    def _on_training_start(self) -> None:
        self._adapter = _adapter(self.training_env)
        if self._adapter is None:
            return
        n = self._adapter.num_envs
        self._metrics = BatchEpisodeMetrics(n, float(self._adapter.get_attr("dt")[0]))
        # Episodes under way when training (re)starts are counted from their next step on.
        self._metrics.reset(np.ones(n, bool), self._adapter.last_infos or None)

    def _on_step(self) -> bool:
        if self._metrics is None or self._adapter is None:
            return True
        infos = self._adapter.last_infos
        dones = np.asarray(self.locals["dones"], bool)
        self._metrics.update(infos, ~dones)
        if dones.any():
            self._metrics.update(infos["final_info"], dones)
            self._ended.extend(self._metrics.summary(int(i)) for i in np.flatnonzero(dones))
            self._metrics.reset(dones, infos)
        return True

    def _on_rollout_end(self) -> None:
        if not self._ended:
            return
        means = mean_metrics(self._ended)
        for key, value in means.items():
            tag = key if key.startswith("reward/") else f"episodes/{key}"
            if key.startswith("reward/") or key in LOGGED_METRICS:
                self.logger.record(tag, value)
        self.logger.record("episodes/count", len(self._ended))
        self.history.append((int(self.num_timesteps), means))
        self._ended = []


class Evaluator:
    """The deterministic policy on the seeded episodes ``seed + i``, the same every call.

    For the WairHusky ids (native vector env) every metric of ``wair-eval`` and the return
    (:func:`~wair_gym.evaluation.policy_eval.run_policy_episodes`); for any other env the mean
    return and its spread (SB3's ``evaluate_policy`` on envs re-seeded every call).
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], episodes: int, seed: int) -> None:
        from wair_gym.envs.registration import ENV_IDS

        self.env_id, self.env_kwargs = env_id, dict(env_kwargs)
        self.episodes, self.seed = episodes, seed
        self.native = env_id in ENV_IDS
        self._venvs: dict[int, Any] = {}
        """One vector env per episode count, kept for every evaluation of the run."""

    def __call__(
        self, model: PPO, normalizer: VecNormalize, episodes: int | None = None
    ) -> dict[str, float]:
        n = self.episodes if episodes is None else episodes
        if self.native:
            if n not in self._venvs:
                self._venvs[n] = episodes_env(self.env_id, self.env_kwargs, n)
            rows = run_policy_episodes(
                policy_function(model, normalizer), self.env_id, self.env_kwargs, n, self.seed,
                venv=self._venvs[n],
            )
            means = mean_metrics(rows)
            means["return_std"] = float(np.std([r["return"] for r in rows]))
            return means
        from stable_baselines3.common.evaluation import evaluate_policy

        from wair_gym.training.envs import frozen_normalizer, make_vec_env

        venv = frozen_normalizer(make_vec_env(self.env_id, self.env_kwargs, n, "dummy"),
                                 normalizer.obs_rms, 0.99)
        try:
            venv.seed(self.seed)
            mean, std = evaluate_policy(model, venv, n_eval_episodes=n, deterministic=True)
        finally:
            venv.close()
        return {"return": float(mean), "return_std": float(std)}

    def close(self) -> None:
        for venv in self._venvs.values():
            venv.close()
        self._venvs.clear()


def no_worse(candidate: dict[str, float], start: dict[str, float]) -> bool:
    """Whether an evaluation is no worse than the starting policy's: more successes, or as many
    with no more thrust energy and no smaller smallest normal force (no smaller return, for envs
    without those metrics)."""
    if "success_rate" not in start:
        return candidate["return"] >= start["return"]
    if candidate["success_rate"] != start["success_rate"]:
        return candidate["success_rate"] > start["success_rate"]
    return (
        candidate["thrust_energy"] <= start["thrust_energy"]
        and candidate["min_normal_force_N"] >= start["min_normal_force_N"]
    )


def better(candidate: dict[str, float], best: dict[str, float], by: str = "return") -> bool:
    """Whether an evaluation ranks above the best so far: by its return (``by="return"``), or
    (``by="success"``) by its successes, then by less thrust energy; the return where the env
    reports no success rate."""
    if by == "success" and "success_rate" in candidate:
        if candidate["success_rate"] != best["success_rate"]:
            return candidate["success_rate"] > best["success_rate"]
        return candidate["thrust_energy"] < best["thrust_energy"]
    return candidate["return"] > best["return"]


@dataclass
class Snapshot:
    """A policy's weights and observation statistics at an evaluation, with its result."""

    step: int
    metrics: dict[str, float]
    policy_state: dict[str, Any]
    obs_rms: Any


class SeededEvalCallback(BaseCallback):
    """At the first rollout start (i.e. after the last update) past every multiple of
    ``every_steps`` env steps, the :class:`Evaluator`'s episodes, written as ``eval/<metric>``,
    and once more at the end. The multiples are of the run's step count, not of the session's,
    so a run resumed from a checkpoint evaluates where the uninterrupted run did. With
    ``start`` (the starting policy, evaluated) :attr:`best` is the best of it and the evaluated
    weights that are :func:`no_worse` than it, ranked by :func:`better` with ``keep_best_by``.

    :param best: the best an earlier session of the run found (a resumed run), if better than
        ``start``.
    :param candidates_dir: where each new best is also written
        (:mod:`wair_gym.training.candidates`), so that a later session can start from it.
    """

    def __init__(
        self,
        evaluator: Evaluator,
        normalizer: VecNormalize,
        every_steps: int,
        start: Snapshot | None = None,
        best: Snapshot | None = None,
        candidates_dir: Path | None = None,
        keep_best_by: str = "return",
    ) -> None:
        super().__init__()
        self.evaluator, self.normalizer, self.every_steps = evaluator, normalizer, every_steps
        self.keep_best_by = keep_best_by
        self.start = start
        self.candidates_dir = candidates_dir
        self._last = -1
        self.history: list[tuple[int, dict[str, float]]] = []
        self.best: Snapshot | None = start if best is None else best

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps

    def _on_rollout_start(self) -> None:
        if self.every_steps > 0 and (
            self.num_timesteps // self.every_steps > self._last // self.every_steps
        ):
            self.evaluate()

    def _on_training_end(self) -> None:
        if self.num_timesteps != self._last:
            self.evaluate()

    def _on_step(self) -> bool:
        return True

    def evaluate(self) -> dict[str, float]:
        means = self.evaluator(self.model, self.normalizer)  # type: ignore[arg-type]
        self._last = int(self.num_timesteps)
        record_metrics(self.logger, "eval/", means, step=self._last)
        self.history.append((self._last, means))
        if (
            self.start is not None and self.best is not None
            and no_worse(means, self.start.metrics)
            and better(means, self.best.metrics, self.keep_best_by)
        ):
            self.best = Snapshot(
                self._last, means, copy.deepcopy(self.model.policy.state_dict()),
                self.normalizer.obs_rms.copy(),
            )
            if self.candidates_dir is not None:
                save_candidate(self.candidates_dir, self.best.step, means, self.best.policy_state,
                               self.best.obs_rms)
        log.info("eval at %d steps: %s", self._last, format_metrics(means))
        return means


def record_metrics(logger: Logger, prefix: str, metrics: dict[str, float], step: int) -> None:
    """Write an evaluation's metrics as ``<prefix><metric>`` at ``step``."""
    for key in (*LOGGED_METRICS, "return_std"):
        if key in metrics:
            logger.record(f"{prefix}{key}", metrics[key])
    logger.dump(step=step)


def format_metrics(m: dict[str, float]) -> str:
    """One line of an evaluation's headline numbers."""
    if "success_rate" not in m:
        return f"return {m['return']:.2f} +- {m.get('return_std', 0.0):.2f}"
    return (
        f"success {100 * m['success_rate']:.0f}%, thrust energy {m['thrust_energy']:.0f} N^2 s, "
        f"min normal force {m['min_normal_force_N']:.2f} N, return {m['return']:.2f}"
    )


def reference_metrics(
    env_id: str,
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int,
    controllers: Sequence[str] = REFERENCE_CONTROLLERS,
) -> dict[str, dict[str, float]]:
    """Mean metrics of the model-based controllers on the seeded episodes ``seed + i``."""
    from wair_gym.controllers import make_baseline
    from wair_gym.evaluation.runner import run_episodes

    out: dict[str, dict[str, float]] = {}
    # A bar per controller while progress lines are on: the 3-D MPC's episodes are slow enough
    # that a silent wait would look hung.
    progress = log.isEnabledFor(logging.INFO)
    for name in controllers:
        controller = make_baseline(name)
        result = run_episodes(controller, env_id, env_kwargs, episodes, seed, progress=progress)
        out[name] = {k: v["mean"] for k, v in aggregate(result.episodes).items() if k != "episodes"}
    return out


def log_reference_lines(
    logger: Logger, references: dict[str, dict[str, float]], steps: Sequence[int]
) -> None:
    """Write every reference value at ``steps`` (a flat line across the run's plots) and a
    custom-scalars layout that puts each next to the policy's evaluation."""
    for step in steps:
        for name, metrics in references.items():
            for key in LOGGED_METRICS:
                if key in metrics:
                    logger.record(f"reference/{name}/{key}", metrics[key])
        logger.dump(step=step)
    layout = {
        "policy against the baselines (same seeded episodes)": {
            key: ["Multiline", [f"eval/{key}", *(f"reference/{n}/{key}" for n in references)]]
            for key in LOGGED_METRICS
        }
    }
    for fmt in logger.output_formats:
        if isinstance(fmt, TensorBoardOutputFormat):
            fmt.writer.add_custom_scalars(layout)
