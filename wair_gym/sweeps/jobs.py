"""Sweeps: evaluation grids (scenarios x controllers x seeds) and training runs (configs x
seeds), one by one in this process or as Ray tasks.

Every job of a sweep is a plain frozen dataclass and its work a module-level function of it, so
the two backends run exactly the same code and gather the same rows:

* ``local``: the jobs one after the other in this process;
* ``ray``: one Ray task per job (one CPU each), on a local Ray started with this machine's cores,
  or on a running cluster given by ``address`` (whose nodes have wair-gym installed and see the
  same paths). Ray is an optional extra (``pip install wair-gym[ray]``) and is imported only here,
  only for this backend.

Ray core tasks rather than Ray Tune: a job is a whole evaluation or training run with its own
results (a training run has its own folder, checkpoints and resume), which Tune's trial
directories, reporting and stopping would only wrap; a task per job keeps the local and Ray paths
one function.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from wair_gym.core.validation import check_choice

BACKENDS: tuple[str, ...] = ("local", "ray")

J = TypeVar("J")
SWEEP_FILE = "sweep.json"
"""A sweep's settings, how it ran and every row, in its output folder."""

_WORKER_ENV_VARS: tuple[str, ...] = ("NUMBA_CACHE_DIR", "MUJOCO_GL", "WAIR_GYM_NATIVE_STEP")
"""Environment variables a Ray worker takes from the driver: the compiled kernels' cache (so
workers load rather than recompile them), the rendering backend and the step's switch."""


# --------------------------------------------------------------------------------------------
# jobs


@dataclass(frozen=True)
class EvalJob:
    """One controller's seeded episodes on one scenario."""

    scenario: str
    """Name of the scenario (its row label)."""
    env_kwargs: dict[str, Any]
    """Keyword arguments of gymnasium.make for the scenario."""
    controller: str
    """none, collocation, mpc or policy."""
    seed: int
    """First episode seed (episode i uses seed + i)."""
    episodes: int
    """Number of episodes."""
    env_id: str = "WairHusky-v1"
    """Environment id."""
    policy_dir: str | None = None
    """Run folder of the policy controller."""
    policy_kind: str = "final"
    """Which of the run's policies."""


def run_eval_job(job: EvalJob) -> dict[str, Any]:
    """The row of one evaluation job: its settings and the episodes' numbers."""
    from wair_gym.evaluation.controller_episodes import build_controller, controller_episodes

    controller = build_controller(job.controller, policy_dir=job.policy_dir,
                                  policy_kind=job.policy_kind)
    numbers = controller_episodes(controller, job.env_id, dict(job.env_kwargs), job.episodes,
                                  job.seed)
    return {"scenario": job.scenario, "controller": job.controller, "seed": job.seed, **numbers}


@dataclass(frozen=True)
class TrainJob:
    """One training run: a config variant with one seed."""

    variant: str
    """Name of the config variant (its row label)."""
    config: dict[str, Any]
    """The run's TrainConfig as a mapping (seed and out_dir set)."""


def run_train_job(job: TrainJob) -> dict[str, Any]:
    """The row of one training run: where it is and how its policies did."""
    from wair_gym.training.config import TrainConfig
    from wair_gym.training.run import train

    config = TrainConfig.from_dict(job.config)
    t0 = time.perf_counter()
    result = train(config)
    row: dict[str, Any] = {"variant": job.variant, "seed": config.seed,
                           "run_dir": result.run_dir, "num_timesteps": result.num_timesteps,
                           "total_env_steps": result.total_env_steps,
                           "final_policy_steps": result.final_policy_steps}
    for stage in ("bc_eval", "start_eval", "final_eval"):
        values = getattr(result, stage) or {}
        row.update({f"{stage}/{k}": v for k, v in values.items()})
    row["time_s"] = time.perf_counter() - t0
    return row


def eval_jobs(
    scenarios: Mapping[str, Mapping[str, Any]], controllers: Sequence[str], seeds: Sequence[int],
    episodes: int, env_id: str = "WairHusky-v1", policy_dir: str | None = None,
    policy_kind: str = "final",
) -> list[EvalJob]:
    """Every scenario x controller x seed, in that nesting order."""
    return [
        EvalJob(scenario=name, env_kwargs=dict(kwargs), controller=c, seed=int(s),
                episodes=int(episodes), env_id=env_id, policy_dir=policy_dir,
                policy_kind=policy_kind)
        for name, kwargs in scenarios.items() for c in controllers for s in seeds
    ]


def train_jobs(
    variants: Mapping[str, Mapping[str, Any]], seeds: Sequence[int], out: str | os.PathLike[str]
) -> list[TrainJob]:
    """Every variant x seed; run folders ``out/runs/<variant>__seed<s>``. The configs are built
    (and so checked) here, before any run starts, and a folder that already holds a run is
    refused unless the variant resumes it."""
    from wair_gym.runs.run_folder import CONFIG_FILE
    from wair_gym.training.config import TrainConfig

    jobs = []
    for name, base in variants.items():
        for s in seeds:
            run_dir = Path(out) / "runs" / f"{name}__seed{int(s)}"
            config = TrainConfig.from_dict({**base, "seed": int(s), "out_dir": str(run_dir)})
            if (run_dir / CONFIG_FILE).is_file() and not config.resume:
                raise ValueError(
                    f"{run_dir} already holds a run: set resume=true to continue it, or choose "
                    "another output folder"
                )
            jobs.append(TrainJob(variant=name, config=config.to_dict()))
    return jobs


# --------------------------------------------------------------------------------------------
# backends


@dataclass
class SweepRun:
    """The rows of a sweep in job order, and how it ran."""

    rows: list[dict[str, Any]]
    backend: str
    elapsed_s: float
    cluster: dict[str, Any] = field(default_factory=dict)


def run_jobs(
    work: Callable[[J], dict[str, Any]],
    jobs: Sequence[J],
    backend: str = "local",
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = True,
) -> SweepRun:
    """``work(job)`` for every job, by ``backend``; rows in job order whatever order they finish.

    :param address: Ray cluster to connect to (``ray`` backend); None starts a local Ray.
    :param num_cpus: CPUs of a local Ray (default: this machine's); each job takes one.
    """
    check_choice("backend", backend, BACKENDS)
    if backend == "local" and address is not None:
        raise ValueError("address is for the ray backend; the local backend runs in-process")
    if num_cpus is not None and (int(num_cpus) != num_cpus or num_cpus < 1):
        raise ValueError(f"num_cpus must be a positive integer, got {num_cpus!r}")
    from tqdm import tqdm

    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=f"sweep ({backend})", unit="job", disable=not progress)
    try:
        if backend == "local":
            rows = []
            for job in jobs:
                rows.append(work(job))
                bar.update()
            return SweepRun(rows, backend, time.perf_counter() - t0)
        rows, cluster = _run_on_ray(work, jobs, address, num_cpus, bar)
        return SweepRun(rows, backend, time.perf_counter() - t0, cluster)
    finally:
        bar.close()


def ray_available() -> bool:
    """True when the optional ``ray`` extra is installed."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def _run_on_ray(
    work: Callable[[J], dict[str, Any]], jobs: Sequence[J], address: str | None,
    num_cpus: int | None, bar: Any,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    if not ray_available():
        raise RuntimeError(
            "the ray backend needs Ray: pip install 'wair-gym[ray]' (or use --backend local)"
        )
    import ray

    env_vars = {k: os.environ[k] for k in _WORKER_ENV_VARS if k in os.environ}
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env_vars},
                                  "include_dashboard": False, "log_to_driver": False}
        if address is None:
            kwargs["num_cpus"] = int(num_cpus or os.cpu_count() or 1)
        ray.init(address=address, **kwargs)
    try:
        cluster = {"address": address or "local",
                   "cpus": float(ray.cluster_resources().get("CPU", 0.0))}
        remote = ray.remote(num_cpus=1, max_retries=0)(work)
        refs = [remote.remote(job) for job in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        rows: list[dict[str, Any] | None] = [None] * len(refs)
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                rows[index[ref]] = ray.get(ref)
                bar.update()
        return [r for r in rows if r is not None], cluster
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------------------------
# tables


def write_sweep(run: SweepRun, settings: Mapping[str, Any], out: str | os.PathLike[str]) -> Path:
    """``out/sweep.json`` (the settings, how it ran, every row) and ``out/sweep.csv``; the same
    files whichever backend ran the jobs."""
    import csv
    import io

    from wair_gym.runs.atomic import atomic_write_json, atomic_write_text

    folder = Path(out)
    columns: list[str] = []
    for row in run.rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(run.rows)
    atomic_write_text(folder / "sweep.csv", buf.getvalue())
    return atomic_write_json(folder / SWEEP_FILE, {
        "settings": dict(settings), "backend": run.backend, "cluster": run.cluster,
        "elapsed_s": run.elapsed_s, "rows": run.rows,
    })


def job_settings(jobs: Sequence[Any]) -> list[dict[str, Any]]:
    """The jobs as plain mappings, saved beside the rows they made."""
    return [dataclasses.asdict(j) for j in jobs]
