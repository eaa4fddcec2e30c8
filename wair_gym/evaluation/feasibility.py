"""The feasibility map: where on the slope x friction plane thrust is needed, possible, planned
and walked.

Every cell of a grid of slopes and friction coefficients gets

* the statics (:mod:`wair_gym.core.statics`): the minimum static thrust, whether friction alone holds
  the body (slope <= arctan(mu)) and whether the fans can give that thrust at all;
* the paper's collocation plan of the cell (``CollocationConfig(slope_deg, mu)``, the scenario of
  ``wair-collocate``): found, refused by the statics before solving, or not found by IPOPT;
* optionally K seeded MuJoCo episodes of each controller (trot only, collocation, MPC, a trained
  policy) on the cell's ramp, through :func:`wair_gym.evaluation.runner.run_episodes`.

Each cell is one small JSON file in ``OUT/cells/``, named by the hash of everything that decides
its result (:class:`CellSettings`) and written atomically as soon as it is done, so a rerun reuses
the cells of the same settings, never those of other settings, and an interrupted run continues
where it stopped.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.optimize import brentq

from wair_gym.core.config_hash import config_hash, to_jsonable
from wair_gym.core.params import HuskyParams
from wair_gym.core.quantities import (
    MU_RANGE,
    SLOPE_RANGE_DEG,
    env_kwargs_rule,
    episodes_rule,
    mu_rule,
    seed_rule,
)
from wair_gym.core.statics import friction_shortfall_N, holds_without_thrust, minimum_static_thrust
from wair_gym.core.validation import check_choice, check_range
from wair_gym.envs.registration import wair_env_id_rule
from wair_gym.evaluation.controller_episodes import CONTROLLER_NAMES
from wair_gym.runs.atomic import atomic_write_json, atomic_write_text

if TYPE_CHECKING:
    from wair_gym.controllers.base import Controller

MAP_CONTROLLERS = CONTROLLER_NAMES
"""Controllers a map can run in MuJoCo (``policy`` needs ``policy_dir``)."""

CELL_FORMAT = 1
"""Version of a cell file's contents; part of every cell's hash, so a new format never reads old
cells."""

CELLS_DIR = "cells"


@dataclass(frozen=True)
class FeasibilityConfig:
    """One feasibility map: the grid, what runs in every cell, and where the results go."""

    slope_min_deg: float = 0.0
    """Smallest slope of the grid, degrees."""
    slope_max_deg: float = 45.0
    """Largest slope of the grid, degrees."""
    slope_steps: int = 7
    """Number of slopes, evenly spaced from the smallest to the largest (7: every 7.5 deg)."""
    mu_min: float = 0.2
    """Smallest friction coefficient of the grid."""
    mu_max: float = 0.8
    """Largest friction coefficient of the grid."""
    mu_steps: int = 5
    """Number of friction coefficients, evenly spaced (5: every 0.15)."""
    thrust_to_weight: float | None = None
    """Total fan thrust over weight; None keeps HuskyParams' value (1.0)."""
    controllers: tuple[str, ...] = ("none", "collocation", "mpc")
    """Controllers run in MuJoCo in every cell, from none, collocation, mpc, policy."""
    episodes: int = 1
    """Seeded MuJoCo episodes per controller and cell (episode i uses seed + i)."""
    seed: int = 0
    """Seed of the first episode."""
    mujoco: bool = True
    """Run the MuJoCo episodes; without them a cell holds the statics and the plan only."""
    env_id: str = "WairHusky-v1"
    """Environment the episodes run in."""
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Further environment keyword arguments of the episodes (each cell sets slope_deg, mu and
    thrust_to_weight)."""
    policy_dir: str | None = None
    """Training run folder of the policy controller (``--policy RUN``); adds "policy" to the
    controllers."""
    policy_kind: str = "final"
    """Which of the run's policies: final, bc, dagger, latest or ckpt_<steps> (a checkpoint)."""
    out: str = "results/feasibility"
    """Output folder: cells/, feasibility.json, cells.csv, feasibility.png."""

    def __post_init__(self) -> None:
        from wair_gym.runs.run_folder import check_policy_kind

        check_range("slope_min_deg", self.slope_min_deg, *SLOPE_RANGE_DEG)
        check_range("slope_max_deg", self.slope_max_deg, self.slope_min_deg, SLOPE_RANGE_DEG[1])
        mu_rule("mu_min", self.mu_min)
        mu_rule("mu_max", self.mu_max)
        check_range("mu_max", self.mu_max, self.mu_min, MU_RANGE[1])
        for name in ("slope_steps", "mu_steps"):
            value = getattr(self, name)
            if int(value) != value or not 1 <= value <= 200:
                raise ValueError(f"{name} must be an integer in [1, 200], got {value!r}")
        if self.slope_steps > 1 and self.slope_max_deg == self.slope_min_deg:
            raise ValueError(
                f"slope_steps {self.slope_steps} needs slope_max_deg > slope_min_deg, both are "
                f"{self.slope_min_deg:g}"
            )
        if self.mu_steps > 1 and self.mu_max == self.mu_min:
            raise ValueError(
                f"mu_steps {self.mu_steps} needs mu_max > mu_min, both are {self.mu_min:g}"
            )
        if self.thrust_to_weight is not None:
            check_range("thrust_to_weight", self.thrust_to_weight, 0.0, 10.0, low_inclusive=False)
        for c in self.controllers:
            check_choice("controllers", c, MAP_CONTROLLERS)
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers must not repeat a name, got {list(self.controllers)}")
        if "policy" in self.controllers and self.policy_dir is None:
            raise ValueError("controllers 'policy' needs policy_dir (--policy RUN)")
        episodes_rule("episodes", self.episodes)
        seed_rule("seed", self.seed)
        wair_env_id_rule("env_id", self.env_id)
        env_kwargs_rule("env_kwargs", self.env_kwargs)
        for key in ("slope_deg", "mu", "thrust_to_weight"):
            if key in self.env_kwargs:
                raise ValueError(f"env_kwargs may not set {key!r}: every cell sets it")
        check_policy_kind("policy_kind", self.policy_kind)
        if self.policy_dir is not None and not Path(self.policy_dir).is_dir():
            raise ValueError(f"policy_dir {self.policy_dir!r} is not a folder")

    @property
    def slopes_deg(self) -> np.ndarray:
        return np.linspace(self.slope_min_deg, self.slope_max_deg, int(self.slope_steps))

    @property
    def mus(self) -> np.ndarray:
        return np.linspace(self.mu_min, self.mu_max, int(self.mu_steps))

    @property
    def run_controllers(self) -> tuple[str, ...]:
        """The controllers the episodes run: ``controllers`` plus policy when a run is given."""
        if not self.mujoco:
            return ()
        if self.policy_dir is not None and "policy" not in self.controllers:
            return (*self.controllers, "policy")
        return self.controllers

    def husky_params(self) -> HuskyParams:
        p = HuskyParams()
        if self.thrust_to_weight is not None:
            p = p.replace(thrust_to_weight=self.thrust_to_weight)
        return p

    def cells(self) -> Iterator[tuple[float, float]]:
        """(slope_deg, mu) of every cell, slopes outermost."""
        for slope in self.slopes_deg:
            for mu in self.mus:
                # Rounded so that a grid's values print, hash and compare the same everywhere.
                yield round(float(slope), 6), round(float(mu), 6)


# --------------------------------------------------------------------------------------------
# statics of the plane


def friction_angle_boundary_deg(mu: float) -> float:
    """The slope at which friction alone stops holding the body: the root in alpha of the
    friction shortfall m g (sin alpha - mu cos alpha) (the statics' own rule, solved numerically)."""
    return math.degrees(brentq(lambda a: friction_shortfall_N(1.0, math.degrees(a), mu),
                               0.0, math.pi / 2 - 1e-9, xtol=1e-12))


def thrust_limit_boundary_deg(mu: float, thrust_to_weight: float) -> float | None:
    """The slope above which the minimum static thrust exceeds ``thrust_to_weight`` times the
    weight (what the fans can give), or None if that never happens below 90 deg. Both sides
    scale with the mass, so the robot's own mass stands for any."""
    p = HuskyParams().replace(thrust_to_weight=thrust_to_weight)

    def excess(alpha_rad: float) -> float:
        return minimum_static_thrust(p.total_mass_kg, math.degrees(alpha_rad), mu).norm_N - (
            p.max_total_thrust_N
        )

    lo = math.radians(friction_angle_boundary_deg(mu))
    hi = math.pi / 2 - 1e-9
    if excess(hi) <= 0.0:
        return None
    return math.degrees(brentq(excess, lo, hi, xtol=1e-12))


def minimum_thrust_fraction(slopes_deg: np.ndarray, mus: np.ndarray) -> np.ndarray:
    """Minimum static thrust over weight on a (len(slopes), len(mus)) grid (a ratio that does
    not depend on the mass)."""
    p = HuskyParams()
    out = np.empty((len(slopes_deg), len(mus)))
    for i, s in enumerate(slopes_deg):
        for j, mu in enumerate(mus):
            out[i, j] = minimum_static_thrust(p.total_mass_kg, float(s), float(mu)).norm_N
    return out / p.weight_N


# --------------------------------------------------------------------------------------------
# one cell


@dataclass(frozen=True)
class CellSettings:
    """Everything that decides one cell's result; its hash names the cell's file."""

    slope_deg: float
    """Slope of the cell, degrees."""
    mu: float
    """Ground friction coefficient of the cell."""
    husky_params: dict[str, Any]
    """The robot (``HuskyParams.to_dict``), thrust-to-weight included."""
    collocation: dict[str, Any]
    """The plan's ``CollocationConfig.to_dict``."""
    controllers: tuple[str, ...]
    """Controllers run in MuJoCo (empty: no episodes)."""
    env_id: str
    """Environment of the episodes."""
    episodes: int
    """Episodes per controller."""
    seed: int
    """Seed of the first episode."""
    policy: dict[str, Any] | None
    """Run folder, kind and a hash of the weights and normalisation of the policy, if any."""
    format: int = CELL_FORMAT
    """Cell file format."""
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Further environment keyword arguments of the episodes."""

    def document(self) -> dict[str, Any]:
        """The settings as a cell file stores and hashes them. Without env keyword arguments
        they are those of earlier releases, so that a map made before them is still reused."""
        doc: dict[str, Any] = to_jsonable(self)
        if not self.env_kwargs:
            del doc["env_kwargs"]
        return doc

    def key(self) -> str:
        return config_hash(self.document())


def cell_settings(
    config: FeasibilityConfig, slope_deg: float, mu: float, policy_id: dict[str, Any] | None
) -> CellSettings:
    from wair_gym.collocation.config import CollocationConfig

    params = config.husky_params()
    plan = CollocationConfig(slope_deg=slope_deg, mu=mu, thrust_to_weight=params.thrust_to_weight)
    controllers = config.run_controllers
    return CellSettings(
        slope_deg=slope_deg,
        mu=mu,
        husky_params=params.to_dict(),
        collocation=plan.to_dict(),
        controllers=controllers,
        env_id=config.env_id,
        episodes=int(config.episodes) if controllers else 0,
        seed=int(config.seed) if controllers else 0,
        policy=policy_id if "policy" in controllers else None,
        env_kwargs=dict(config.env_kwargs) if controllers else {},
    )


def cell_statics(slope_deg: float, mu: float, params: HuskyParams) -> dict[str, Any]:
    m = params.total_mass_kg
    thrust = minimum_static_thrust(m, slope_deg, mu)
    return {
        "min_thrust_N": thrust.norm_N,
        "min_thrust_parallel_N": thrust.parallel_N,
        "min_thrust_into_slope_N": thrust.into_slope_N,
        "min_thrust_fraction_of_weight": thrust.norm_N / params.weight_N,
        "holds_without_thrust": holds_without_thrust(slope_deg, mu),
        "max_total_thrust_N": params.max_total_thrust_N,
        "within_thrust_limit": thrust.norm_N <= params.max_total_thrust_N,
    }


def cell_plan(settings: CellSettings) -> dict[str, Any]:
    """The paper's collocation plan of the cell: status found / refused / failed and its thrust."""
    from wair_gym.collocation import (
        CollocationConfig,
        InfeasibleScenarioError,
        solve_collocation,
        summarize,
    )

    config = CollocationConfig.from_dict(settings.collocation)
    params = HuskyParams.from_dict(settings.husky_params)
    t0 = time.perf_counter()
    try:
        result = solve_collocation(config, params=params)
    except InfeasibleScenarioError as exc:
        return {"status": "refused", "reason": str(exc)}
    summary = summarize(result)
    slope = summary["thrust_mean_slope_frame_N"]
    return {
        "status": "found" if result.converged else "failed",
        "reason": None if result.converged else result.message,
        "return_status": result.return_status,
        "iterations": result.iterations,
        "time_s": time.perf_counter() - t0,
        "thrust_mean_slope_parallel_N": slope["parallel"],
        "thrust_mean_slope_into_N": slope["into_slope"],
        "thrust_mean_slope_norm_N": summary["thrust_mean_slope_norm_N"],
        "momentum_term_N": summary["statics_check"]["momentum_term_N"],
        "max_mu_eff": summary["max_mu_eff"],
        "min_normal_force_N": summary["min_normal_force_N"],
        "max_defect": summary["max_defect"],
    }


def cell_episodes(settings: CellSettings, policy: Controller | None) -> dict[str, Any]:
    """Per controller: successes over the cell's seeded episodes and the mean metrics."""
    from wair_gym.evaluation.controller_episodes import build_controller, controller_episodes

    kwargs = {**settings.env_kwargs, "slope_deg": settings.slope_deg, "mu": settings.mu,
              "thrust_to_weight": settings.husky_params["thrust_to_weight"]}
    return {
        name: controller_episodes(build_controller(name, policy), settings.env_id, kwargs,
                                  settings.episodes, settings.seed)
        for name in settings.controllers
    }


def compute_cell(settings: CellSettings, policy: Controller | None = None) -> dict[str, Any]:
    """Statics, plan and episodes of one cell (the ``result`` of its file)."""
    params = HuskyParams.from_dict(settings.husky_params)
    return {
        "statics": cell_statics(settings.slope_deg, settings.mu, params),
        "plan": cell_plan(settings),
        "episodes": cell_episodes(settings, policy) if settings.controllers else {},
    }


# --------------------------------------------------------------------------------------------
# the cache of cells


class CellCache:
    """One JSON file per cell in ``folder``, named by its settings' hash."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def path(self, settings: CellSettings) -> Path:
        return self.folder / f"{settings.key()}.json"

    def load(self, settings: CellSettings) -> tuple[dict[str, Any] | None, str | None]:
        """The cached result of ``settings`` and None, or None and why the file (if any) was
        refused: unreadable, or holding other settings than its name says."""
        path = self.path(settings)
        if not path.is_file():
            return None, None
        try:
            doc = json.loads(path.read_text())
            stored = doc["settings"]
            result = doc["result"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return None, f"{path.name} is unreadable ({type(exc).__name__})"
        if config_hash(stored) != settings.key() or doc.get("settings_hash") != settings.key():
            return None, f"{path.name} holds other settings than its hash names"
        return result, None

    def store(self, settings: CellSettings, result: Mapping[str, Any]) -> Path:
        doc = {"settings_hash": settings.key(), "settings": settings.document(), "result": result}
        return atomic_write_json(self.path(settings), doc)


# --------------------------------------------------------------------------------------------
# the whole map


@dataclass
class MapResult:
    """The cells of one map, in grid order, and what the run did."""

    config: FeasibilityConfig
    cells: list[dict[str, Any]]
    computed: int
    reused: int
    refused_files: list[str]
    interrupted: bool = False
    elapsed_s: float = 0.0

    def counts(self) -> dict[str, Any]:
        """Cells where friction alone holds, where the fans can hold, where a plan was found, and
        where each controller succeeded in every / some of its episodes."""
        done = [c for c in self.cells if c["result"] is not None]
        res = [c["result"] for c in done]
        out: dict[str, Any] = {
            "cells": len(self.cells),
            "cells_done": len(done),
            "holds_without_thrust": sum(r["statics"]["holds_without_thrust"] for r in res),
            "within_thrust_limit": sum(r["statics"]["within_thrust_limit"] for r in res),
            "plan_found": sum(r["plan"]["status"] == "found" for r in res),
            "plan_refused": sum(r["plan"]["status"] == "refused" for r in res),
            "plan_failed": sum(r["plan"]["status"] == "failed" for r in res),
        }
        for name in self.config.run_controllers:
            eps = [r["episodes"][name] for r in res]
            out[f"{name}_all_episodes_succeed"] = sum(e["successes"] == e["episodes"] for e in eps)
            out[f"{name}_some_episodes_succeed"] = sum(e["successes"] > 0 for e in eps)
        return out


def policy_identity(run_dir: str, kind: str) -> tuple[Controller, dict[str, Any]]:
    """The policy controller of a run and what identifies it: its folder, kind and a hash of its
    weights and observation statistics (a retrained run is another policy)."""
    from wair_gym.controllers.policy import PolicyController

    controller = PolicyController(run_dir, which=kind)
    digest = controller.weights_hash()
    return controller, {"run_dir": str(Path(run_dir).resolve()), "kind": kind, "hash": digest}


def run_map(
    config: FeasibilityConfig,
    progress: bool = True,
    should_stop: Callable[[], bool] = lambda: False,
    policy_of_run: tuple[Controller, dict[str, Any]] | None = None,
) -> MapResult:
    """Compute (or reuse) every cell of ``config``'s grid and write the tables; ``should_stop``
    is asked after every computed cell (a stop leaves the done cells cached for a rerun).
    ``policy_of_run``: :func:`policy_identity` of the policy, when the caller loaded it already
    (the command does, before it creates anything)."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    out = Path(config.out)
    cache = CellCache(out / CELLS_DIR)
    policy: Controller | None = None
    policy_id = None
    if "policy" in config.run_controllers:
        assert config.policy_dir is not None
        policy, policy_id = policy_of_run or policy_identity(config.policy_dir,
                                                             config.policy_kind)
    atomic_write_json(out / "config.json", dataclasses.asdict(config))

    grid = list(config.cells())
    rows: list[dict[str, Any]] = []
    computed = reused = 0
    refused: list[str] = []
    interrupted = False
    bar = tqdm(grid, desc="feasibility cells", unit="cell", disable=not progress)
    for slope, mu in bar:
        settings = cell_settings(config, slope, mu, policy_id)
        row: dict[str, Any] = {"slope_deg": slope, "mu": mu, "key": settings.key(),
                               "result": None}
        rows.append(row)
        result, why = cache.load(settings)
        if why is not None:
            refused.append(why)
            bar.write(f"wair-feasibility: not using a cell file: {why}")
        if result is None and interrupted:
            continue
        if result is None:
            result = compute_cell(settings, policy)
            cache.store(settings, result)
            computed += 1
            if progress:
                bar.write(describe_cell(slope, mu, result))
            interrupted = should_stop()
        else:
            reused += 1
        row["result"] = result
        bar.set_postfix(computed=computed, reused=reused)
    bar.close()
    res = MapResult(config, rows, computed, reused, refused, interrupted,
                    time.perf_counter() - t0)
    write_tables(res)
    return res


def describe_cell(slope: float, mu: float, result: Mapping[str, Any]) -> str:
    plan = result["plan"]
    text = f"slope {slope:5.1f} deg, mu {mu:.3f}: plan {plan['status']}"
    for name, e in result["episodes"].items():
        text += f", {name} {e['successes']}/{e['episodes']}"
    return text


# --------------------------------------------------------------------------------------------
# tables


def csv_rows(res: MapResult) -> list[dict[str, Any]]:
    """One flat row per cell (cells not computed yet have only their coordinates)."""
    rows = []
    for cell in res.cells:
        row: dict[str, Any] = {"slope_deg": cell["slope_deg"], "mu": cell["mu"]}
        r = cell["result"]
        if r is not None:
            row.update({f"statics_{k}": v for k, v in r["statics"].items()})
            row.update({f"plan_{k}": r["plan"].get(k) for k in PLAN_COLUMNS})
            for name in res.config.run_controllers:
                e = r["episodes"][name]
                row.update({f"{name}_{k}": e.get(k) for k in EPISODE_COLUMNS})
        rows.append(row)
    return rows


PLAN_COLUMNS: tuple[str, ...] = (
    "status", "iterations", "time_s", "thrust_mean_slope_parallel_N", "thrust_mean_slope_into_N",
    "thrust_mean_slope_norm_N", "momentum_term_N", "max_mu_eff",
)
EPISODE_COLUMNS: tuple[str, ...] = (
    "successes", "episodes", "success_rate", "distance_along_slope_m", "thrust_energy", "falls",
    "error",
)


def write_tables(res: MapResult) -> None:
    """``feasibility.json`` (settings, counts and every cell) and ``cells.csv``."""
    import csv
    import io

    out = Path(res.config.out)
    rows = csv_rows(res)
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "cells.csv", buf.getvalue())
    atomic_write_json(out / "feasibility.json", {
        "config": res.config,
        "complete": not res.interrupted and all(c["result"] is not None for c in res.cells),
        "counts": res.counts(),
        "computed_cells": res.computed,
        "reused_cells": res.reused,
        "elapsed_s": res.elapsed_s,
        "cells": res.cells,
    })
