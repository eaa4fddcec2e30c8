"""The feasibility map: its analytic boundaries against closed forms, its collocation cells
against the statics, the cell cache (reuse, refusal of other settings) and resuming after a real
interrupt."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _tiny_training import train_tiny

from wair_gym.cli.feasibility import main
from wair_gym.core.params import HuskyParams
from wair_gym.evaluation.feasibility import (
    CELLS_DIR,
    FeasibilityConfig,
    MapResult,
    friction_angle_boundary_deg,
    run_map,
    thrust_limit_boundary_deg,
)

G = 9.81
THRUST_TO_WEIGHT = 0.3
"""Low enough that the fans' limit crosses the grid: at mu 0.2 it lies at 28.8 deg."""


def _grid(out: Path, **changes: object) -> FeasibilityConfig:
    """Slopes 10, 22.5, 35 deg x mu 0.2, 0.6 without MuJoCo episodes: cells that hold on
    friction alone, that need thrust within the fans' limit, and one beyond it (35 deg, 0.2)."""
    values: dict[str, object] = dict(
        slope_min_deg=10.0, slope_max_deg=35.0, slope_steps=3, mu_min=0.2, mu_max=0.6,
        mu_steps=2, thrust_to_weight=THRUST_TO_WEIGHT, mujoco=False, out=str(out),
    )
    values.update(changes)
    return FeasibilityConfig(**values)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def plan_map(tmp_path_factory: pytest.TempPathFactory) -> MapResult:
    return run_map(_grid(tmp_path_factory.mktemp("map")), progress=False)


def _min_thrust_closed_form(slope_deg: float, mu: float, weight_N: float) -> tuple[float, float]:
    """Norm and up-slope part of the smallest thrust with a + mu b >= W (sin a - mu cos a): the
    point of that half-plane nearest the origin, along (1, mu)."""
    a = math.radians(slope_deg)
    short = weight_N * (math.sin(a) - mu * math.cos(a))
    if short <= 0.0:
        return 0.0, 0.0
    return short / math.sqrt(1.0 + mu * mu), short / (1.0 + mu * mu)


@pytest.mark.parametrize("mu", [0.05, 0.2, 0.35, 0.6, 0.8, 1.5])
def test_friction_angle_boundary_is_arctan_mu(mu: float) -> None:
    assert friction_angle_boundary_deg(mu) == pytest.approx(math.degrees(math.atan(mu)), abs=1e-7)


@pytest.mark.parametrize(("mu", "tw"), [(0.2, 0.3), (0.35, 0.5), (0.8, 0.1), (0.6, 0.7)])
def test_thrust_limit_boundary_closed_form(mu: float, tw: float) -> None:
    # sin a - mu cos a = sqrt(1 + mu^2) sin(a - arctan mu), so the minimum thrust norm
    # W sin(a - arctan mu) reaches tw W at a = arctan(mu) + arcsin(tw).
    expected = math.degrees(math.atan(mu) + math.asin(tw))
    assert thrust_limit_boundary_deg(mu, tw) == pytest.approx(expected, abs=1e-7)


def test_no_thrust_limit_boundary_when_the_fans_lift_the_weight() -> None:
    # The minimum thrust is below the weight on every slope under 90 deg.
    assert thrust_limit_boundary_deg(0.2, 1.0) is None
    assert thrust_limit_boundary_deg(0.5, 2.0) is None
    # arctan(0.6) + arcsin(0.9) = 95 deg: not below 90 either.
    assert thrust_limit_boundary_deg(0.6, 0.9) is None


def test_cells_statics_follow_the_friction_angle(plan_map: MapResult) -> None:
    weight = HuskyParams().total_mass_kg * G
    assert len(plan_map.cells) == 6
    for cell in plan_map.cells:
        s, mu = cell["slope_deg"], cell["mu"]
        statics = cell["result"]["statics"]
        below = s <= math.degrees(math.atan(mu))
        assert statics["holds_without_thrust"] is below
        norm, par = _min_thrust_closed_form(s, mu, weight)
        assert statics["min_thrust_N"] == pytest.approx(norm, abs=1e-9)
        assert statics["min_thrust_parallel_N"] == pytest.approx(par, abs=1e-9)
        assert statics["within_thrust_limit"] is (norm <= THRUST_TO_WEIGHT * weight)


def test_collocation_cells_agree_with_statics(plan_map: MapResult) -> None:
    weight = HuskyParams().total_mass_kg * G
    statuses = {}
    for cell in plan_map.cells:
        s, mu = cell["slope_deg"], cell["mu"]
        plan = cell["result"]["plan"]
        norm, par = _min_thrust_closed_form(s, mu, weight)
        statuses[(s, mu)] = plan["status"]
        if norm > THRUST_TO_WEIGHT * weight:
            assert plan["status"] == "refused", (s, mu)
            assert "exceeds" in plan["reason"]
            continue
        assert plan["status"] == "found", (s, mu, plan)
        # The mean over the incline is below the static minimum only by the momentum the body
        # loses there (a few tenths of a newton): 3 % covers it.
        assert plan["thrust_mean_slope_parallel_N"] >= 0.97 * par - 1e-3
        assert plan["thrust_mean_slope_norm_N"] >= 0.97 * norm
        if norm == 0.0:
            assert plan["thrust_mean_slope_norm_N"] < 0.02 * weight
        else:
            # And it stays close to the minimum: the plan is the smallest admissible thrust.
            assert plan["thrust_mean_slope_norm_N"] <= 1.1 * norm
        assert plan["max_mu_eff"] <= mu + 1e-6
    # The grid holds cells of every kind, so each branch above ran.
    assert statuses[(35.0, 0.2)] == "refused"
    assert sum(v == "found" for v in statuses.values()) == 5


def test_a_rerun_reuses_every_cell(plan_map: MapResult) -> None:
    cells = Path(plan_map.config.out) / CELLS_DIR
    stamps = {p.name: p.stat().st_mtime_ns for p in cells.iterdir()}
    again = run_map(plan_map.config, progress=False)
    assert (again.computed, again.reused, again.refused_files) == (0, 6, [])
    assert {p.name: p.stat().st_mtime_ns for p in cells.iterdir()} == stamps
    assert [c["result"] for c in again.cells] == [c["result"] for c in plan_map.cells]
    table = json.loads((Path(plan_map.config.out) / "feasibility.json").read_text())
    assert table["complete"] is True and table["counts"]["plan_found"] == 5
    assert len((Path(plan_map.config.out) / "cells.csv").read_text().splitlines()) == 7


def test_other_settings_never_reuse_a_cell(plan_map: MapResult, tmp_path: Path) -> None:
    out = tmp_path / "map"
    shutil.copytree(plan_map.config.out, out)
    one = {"slope_min_deg": 35.0, "slope_max_deg": 35.0, "slope_steps": 1, "mu_min": 0.6,
           "mu_max": 0.6, "mu_steps": 1}
    same = run_map(_grid(out, **one), progress=False)
    assert (same.computed, same.reused) == (0, 1)
    other = run_map(_grid(out, thrust_to_weight=0.31, **one), progress=False)
    assert (other.computed, other.reused) == (1, 0)
    assert other.cells[0]["key"] != same.cells[0]["key"]
    assert other.cells[0]["result"]["statics"]["max_total_thrust_N"] == pytest.approx(
        0.31 * HuskyParams().total_mass_kg * G)
    # The old cell is left as it was, under its own key.
    assert (out / CELLS_DIR / f"{same.cells[0]['key']}.json").is_file()


def test_a_cell_file_holding_other_settings_is_refused(plan_map: MapResult,
                                                       tmp_path: Path) -> None:
    out = tmp_path / "map"
    shutil.copytree(plan_map.config.out, out)
    refused_cell = next(c for c in plan_map.cells if c["result"]["plan"]["status"] == "refused")
    path = out / CELLS_DIR / f"{refused_cell['key']}.json"
    doc = json.loads(path.read_text())
    doc["settings"]["mu"] = 0.5
    doc["result"]["plan"]["status"] = "found"
    path.write_text(json.dumps(doc))
    res = run_map(_grid(out), progress=False)
    assert res.computed == 1 and res.reused == 5
    assert len(res.refused_files) == 1 and "other settings" in res.refused_files[0]
    redone = next(c for c in res.cells if c["key"] == refused_cell["key"])
    assert redone["result"]["plan"]["status"] == "refused"
    assert json.loads(path.read_text())["settings"]["mu"] == refused_cell["mu"]


def _command() -> list[str]:
    script = Path(sys.executable).with_name("wair-feasibility")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "wair_gym.cli.feasibility"]


def _flags(out: Path) -> list[str]:
    """The mu = 0.6 column of :func:`_grid`, whose three cells all need a solve."""
    return ["--slope-min-deg", "10", "--slope-max-deg", "35", "--slope-steps", "3",
            "--mu-min", "0.6", "--mu-max", "0.6", "--mu-steps", "1",
            "--thrust-to-weight", str(THRUST_TO_WEIGHT), "--no-mujoco", "--out", str(out)]


def test_interrupted_map_resumes_where_it_stopped(plan_map: MapResult, tmp_path: Path) -> None:
    out = tmp_path / "map"
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.Popen(_command() + _flags(out), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    cells = out / CELLS_DIR
    deadline = time.monotonic() + 240
    while not (cells.is_dir() and any(p.suffix == ".json" for p in cells.iterdir())):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=240)
    assert proc.returncode == 128 + signal.SIGINT, stderr
    assert "rerun" in stderr
    done = len(list(cells.glob("*.json")))
    assert 1 <= done < 3
    assert json.loads((out / "feasibility.json").read_text())["complete"] is False

    # The same map in-process continues from the cells the interrupted run left.
    resumed = run_map(_grid(out, mu_min=0.6, mu_steps=1), progress=False)
    assert (resumed.computed, resumed.reused) == (3 - done, done)
    table = json.loads((out / "feasibility.json").read_text())
    assert table["complete"] is True
    # The resumed cells are the uninterrupted map's (the solver is deterministic).
    whole = {c["key"]: c["result"]["plan"] for c in plan_map.cells}
    for cell in resumed.cells:
        a, b = cell["result"]["plan"], whole[cell["key"]]
        assert a["status"] == b["status"] == "found"
        assert a["thrust_mean_slope_norm_N"] == pytest.approx(b["thrust_mean_slope_norm_N"],
                                                              rel=1e-6)


def test_mujoco_cells_the_trot_alone_cannot_climb_above_the_friction_angle(
    tmp_path: Path,
) -> None:
    # arctan(0.8) = 38.7 deg lies between the two slopes.
    cfg = FeasibilityConfig(slope_min_deg=10.0, slope_max_deg=40.0, slope_steps=2, mu_min=0.8,
                            mu_max=0.8, mu_steps=1, controllers=("none",), episodes=1,
                            out=str(tmp_path / "map"))
    res = run_map(cfg, progress=False)
    for cell in res.cells:
        e = cell["result"]["episodes"]["none"]
        assert e["episodes"] == 1 and e["error"] is None
        assert e["thrust_energy"] == 0.0
        if cell["slope_deg"] > math.degrees(math.atan(cell["mu"])):
            assert e["successes"] == 0, cell
    steep = res.cells[1]
    assert steep["slope_deg"] == 40.0 and steep["result"]["statics"]["holds_without_thrust"] is False
    # 10 deg at mu 0.8 is far inside the friction cone: the scripted trot walks it.
    assert res.cells[0]["result"]["episodes"]["none"]["successes"] == 1
    assert res.counts()["none_all_episodes_succeed"] == 1


def test_a_policy_cell_is_keyed_by_the_policys_weights(tmp_path: Path) -> None:
    from wair_gym.runs.run_folder import policy_files

    run_a = train_tiny(tmp_path / "a", seed=0)
    run_b = train_tiny(tmp_path / "b", seed=1)
    cfg = FeasibilityConfig(slope_min_deg=10.0, slope_max_deg=10.0, slope_steps=1, mu_min=0.5,
                            mu_max=0.5, mu_steps=1, controllers=(), policy_dir=str(run_a),
                            out=str(tmp_path / "map"))
    first = run_map(cfg, progress=False)
    episodes = first.cells[0]["result"]["episodes"]
    assert list(episodes) == ["policy"] and episodes["policy"]["error"] is None
    assert run_map(cfg, progress=False).reused == 1
    # The same folder holding another run's weights is another policy: the cell is redone.
    a, b = policy_files(run_a), policy_files(run_b)
    for src, dst in ((b.model, a.model), (b.normalizer, a.normalizer), (b.artefact, a.artefact),
                     (b.artefact.with_suffix(".safetensors"), a.artefact.with_suffix(".safetensors"))):
        shutil.copyfile(src, dst)
    again = run_map(cfg, progress=False)
    assert (again.computed, again.reused) == (1, 0)
    assert again.cells[0]["key"] != first.cells[0]["key"]


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--mu-min", "0.9", "--mu-max", "0.5"], "--mu-max must be in [0.9, 2]"),
        (["--slope-max-deg", "85"], "--slope-max-deg must be in"),
        (["--controller", "policy"], "needs policy_dir (--policy RUN)"),
        (["--episodes", "0"], "--episodes must be an integer"),
    ],
)
def test_bad_flags_exit_2_naming_the_flag(
    flags: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*flags, "--out", str(tmp_path / "map")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "map").exists()
