"""The wair-collocate command line: the real command in a subprocess, and its failure modes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wair_gym.cli.collocate import EXIT_BAD_INPUT, EXIT_REFUSED, EXIT_SOLVER_FAILED, main
from wair_gym.runs.output_dir import LOCK_FILE


def _command() -> list[str]:
    script = Path(sys.executable).with_name("wair-collocate")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "wair_gym.cli.collocate"]


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(
        _command() + args, capture_output=True, text=True, timeout=300, env=env, check=False
    )


def test_cli_solves_a_small_scenario_and_writes_everything(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _run(["--slope-deg", "30", "--mu", "0.35", "--n-intervals", "36", "--out", str(out)])
    assert proc.returncode == 0, proc.stderr
    # Progress: IPOPT's iteration lines and the final line.
    assert "iter" in proc.stdout and "Optimal Solution Found" in proc.stdout
    assert "results in" in proc.stdout
    for name in ("solution.npz", "summary.json", "config.json", "snapshots.png", "body_states.png",
                 "grfs.png", "thrust_body_frame.png", "mu_eff.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True
    assert summary["max_defect"] <= 1e-6
    assert summary["max_mu_eff"] <= 0.35 + 1e-6
    assert summary["slope_deg"] == 30.0 and summary["mu"] == 0.35
    config = json.loads((out / "config.json").read_text())
    assert config["collocation"]["n_intervals"] == 36
    assert config["ramp"]["slope_deg"] == 30.0
    with np.load(out / "solution.npz") as sol:
        n = sol["times_s"].size
        assert sol["states"].shape == (n, 6)
        assert sol["thrust_wrench_world"].shape == (n, 3)
        assert sol["grf_N"].shape == (n, 4, 2)
        assert sol["interval_stance"].shape == (n - 1, 4)
        assert "footholds_FR_m" in sol and "gait_stance" in sol
    # No temporary files are left behind by the atomic writes.
    assert not [p for p in out.iterdir() if p.name.startswith(".") and p.name != LOCK_FILE]


def test_cli_refuses_a_statically_impossible_slope(tmp_path: Path) -> None:
    out = tmp_path / "refused"
    proc = _run(["--slope-deg", "60", "--mu", "0.1", "--thrust-to-weight", "0.2",
                 "--out", str(out)])
    assert proc.returncode == EXIT_REFUSED
    assert "short by" in proc.stderr and "Traceback" not in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is False and summary["refused"] is True
    assert "friction shortfall" in summary["reason"] and " N" in summary["reason"]
    assert not (out / "solution.npz").exists()


@pytest.mark.parametrize(
    ("flag", "value", "expected"),
    [
        ("--slope-deg", "95", "--slope-deg must be in [0, 80]"),
        ("--mu", "-1", "--mu must be in (0, 2]"),
        ("--n-intervals", "1", "--n-intervals must be in [4, 5000]"),
        ("--f-min-N", "-3", "--f-min-N must be in [0, 1000]"),
    ],
)
def test_cli_bad_flag_values_name_the_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str, expected: str
) -> None:
    with pytest.raises(SystemExit) as info:
        main([flag, value, "--out", str(tmp_path / "x")])
    assert info.value.code == EXIT_BAD_INPUT
    assert expected in capsys.readouterr().err


def test_cli_solver_failure_exits_non_zero_with_a_summary(tmp_path: Path) -> None:
    out = tmp_path / "fail"
    code = main(["--n-intervals", "24", "--ipopt-max-iter", "2", "--print-level", "0",
                 "--no-figures", "--out", str(out)])
    assert code == EXIT_SOLVER_FAILED
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is False
    assert "Maximum_Iterations_Exceeded" in summary["return_status"]
    assert "did not converge" in summary["reason"]


def test_cli_help_lists_every_config_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--slope-deg", "--mu", "--flat-duration-s", "--slope-duration-s",
                 "--slope-distance-m", "--f-min-N", "--w-force", "--w-moment", "--n-intervals",
                 "--free-final-time", "--thrust-to-weight", "--start-time-s", "--horizon-s"):
        assert flag in text
    assert "Incline angle" in text  # field docstrings become the help


def test_cli_3d_on_a_yawed_ramp_writes_the_frontal_plane(tmp_path: Path) -> None:
    out = tmp_path / "run3d"
    proc = _run(["--body", "3d", "--slope-deg", "30", "--mu", "0.35", "--ramp-yaw-deg", "20",
                 "--n-intervals", "36", "--out", str(out)])
    assert proc.returncode == 0, proc.stderr
    assert "3d HROM" in proc.stdout and "fall line 20 deg" in proc.stdout
    assert "lateral" in proc.stdout and "results in" in proc.stdout
    for name in ("solution.npz", "summary.json", "config.json", "snapshots.png", "body_states.png",
                 "grfs.png", "thrust_body_frame.png", "mu_eff.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True and summary["body"] == "3d"
    assert summary["max_defect"] <= 1e-6 and summary["grf_within_cone"] is True
    assert summary["ramp_yaw_deg"] == 20.0 and summary["cross_slope_deg"] > 10.0
    for key in ("grf_lateral_range_N", "thrust_roll_moment_range_Nm",
                "thrust_yaw_moment_range_Nm", "hip_frontal_stance_range_deg"):
        assert len(summary[key]) == 2
    body = summary["thrust_mean_slope_body_frame_N"]
    assert {"lateral", "roll_moment_Nm", "yaw_moment_Nm"} <= set(body)
    config = json.loads((out / "config.json").read_text())
    assert config["collocation"]["body"] == "3d" and config["ramp_yaw_deg"] == 20.0
    with np.load(out / "solution.npz") as sol:
        n = sol["times_s"].size
        assert str(sol["body"]) == "3d"
        assert sol["states"].shape == (n, 12)
        assert sol["thrust_wrench_world"].shape == (n, 6)
        assert sol["thrust_wrench_body"].shape == (n, 6)
        assert sol["grf_N"].shape == (n, 4, 3)
        assert "no_thrust_grf_N" not in sol


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--body", "2d"], "--body must be one of 'sagittal', '3d'; got '2d'"),
        (["--ramp-yaw-deg", "20"], "--ramp-yaw-deg must be 0 with body 'sagittal'"),
        (["--body", "3d", "--ramp-yaw-deg", "50"], "--ramp-yaw-deg must be in [-45, 45]"),
        (["--lateral-foothold-range-m", "0.02"],
         "--lateral-foothold-range-m must be 0 with body 'sagittal'"),
    ],
)
def test_cli_bad_body_and_ramp_yaw_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], expected: str
) -> None:
    with pytest.raises(SystemExit) as info:
        main([*args, "--out", str(tmp_path / "x")])
    assert info.value.code == EXIT_BAD_INPUT
    assert expected in capsys.readouterr().err
