"""Sweeps: the local backend runs the runner's own episodes, the plain path never imports Ray,
and on Ray (the optional extra; the benchmark step runs those checks) the same sweep gives the
same numbers."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from _tiny_training import TINY_TRAINING

from wair_gym.cli.sweep import main
from wair_gym.sweeps import jobs as sweeps
from wair_gym.sweeps.jobs import eval_jobs, run_eval_job, run_jobs, run_train_job, train_jobs

SCENARIOS = {"slope20": {"slope_deg": 20.0, "mu": 0.35}, "slope30": {"slope_deg": 30.0, "mu": 0.35}}
SEEDS = (0, 7)


def _numbers(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows without what may differ between two runs of the same job (time, run folder)."""
    return [{k: v for k, v in r.items() if k not in ("time_s", "run_dir")} for r in rows]


@pytest.fixture(scope="module")
def local_eval() -> list[dict[str, Any]]:
    jobs = eval_jobs(SCENARIOS, ["collocation"], SEEDS, episodes=1)
    return run_jobs(run_eval_job, jobs, "local", progress=False).rows


def test_local_sweep_rows_are_the_runners_episodes(local_eval: list[dict[str, Any]]) -> None:
    from wair_gym.controllers.collocation import CollocationController
    from wair_gym.evaluation.runner import run_episodes

    assert [(r["scenario"], r["seed"]) for r in local_eval] == [
        (s, seed) for s in SCENARIOS for seed in SEEDS]
    for row in local_eval:
        direct = run_episodes(CollocationController(), "WairHusky-v1", SCENARIOS[row["scenario"]],
                              1, row["seed"], progress=False).episodes[0]
        assert row["error"] is None and row["episodes"] == 1
        assert row["successes"] == direct["success_rate"] == 1.0
        for metric in ("distance_along_slope_m", "thrust_energy", "foot_slip_m", "max_mu_eff"):
            assert row[metric] == direct[metric], metric
    # Different seeds are different episodes (reset noise), and 30 deg needs more thrust.
    energy = {(r["scenario"], r["seed"]): r["thrust_energy"] for r in local_eval}
    assert energy[("slope20", 0)] != energy[("slope20", 7)]
    assert energy[("slope30", 0)] > 2 * energy[("slope20", 0)]


def test_the_plain_path_does_not_import_ray(tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from wair_gym.sweeps import jobs as sweeps\n"
        "from wair_gym.cli import feasibility as feasibility_cli, sweep as sweep_cli\n"
        "from wair_gym.evaluation import feasibility\n"
        "run = sweeps.run_jobs(len, [[1], [1, 2]], 'local', progress=False)\n"
        "assert run.rows == [1, 2], run.rows\n"
        "assert 'ray' not in sys.modules\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr


def test_ray_backend_without_ray_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sweeps, "ray_available", lambda: False)
    with pytest.raises(RuntimeError, match=r"pip install 'wair-gym\[ray\]'"):
        run_jobs(len, [[1]], "ray", progress=False)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["eval", "--address", "127.0.0.1:6379"], "--address is for --backend ray"),
        (["eval", "--mu", "0"], "--mu must be in (0, 2]"),
        (["eval", "--controller", "policy"], "--controller policy needs --policy RUN"),
        (["eval", "--task", "windy"], "--task must be one of"),
        (["eval", "--backend", "dask"], "invalid choice: 'dask'"),
        (["train", "--set", "ppo.total_timesteps"], "--set needs KEY=VALUE"),
        (["train", "--set", "ppo.timesteps=5"], "unknown config field(s) ppo.timesteps"),
    ],
)
def test_bad_flags_exit_2(argv: list[str], message: str, tmp_path: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--out", str(tmp_path / "sweep")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "sweep").exists()


def test_local_cli_writes_the_tables(tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    assert main(["eval", "--slope-deg", "10", "--mu", "0.8", "--controller", "none",
                 "--seeds", "0", "3", "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "sweep.json").read_text())
    assert doc["backend"] == "local" and len(doc["rows"]) == 2
    assert [j["seed"] for j in doc["settings"]["jobs"]] == [0, 3]
    lines = (out / "sweep.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[0].startswith("scenario,controller,seed,successes")


def test_a_training_sweep_never_overwrites_a_run(tmp_path: Path) -> None:
    from wair_gym.training.config import TrainConfig, save_config

    (job,) = train_jobs({"tiny": TINY_TRAINING}, [3], tmp_path)
    assert job.config["seed"] == 3 and job.config["out_dir"].endswith("runs/tiny__seed3")
    save_config(TrainConfig.from_dict(job.config), Path(job.config["out_dir"]) / "config.yaml")
    with pytest.raises(ValueError, match="already holds a run: set resume=true"):
        train_jobs({"tiny": TINY_TRAINING}, [3], tmp_path)
    resumed = train_jobs({"tiny": {**TINY_TRAINING, "resume": True}}, [3], tmp_path)
    assert resumed[0].config["resume"] is True


@pytest.mark.slow
def test_ray_eval_sweep_equals_the_one_by_one_runs(local_eval: list[dict[str, Any]]) -> None:
    if not sweeps.ray_available():
        pytest.skip("ray is not installed: pip install 'wair-gym[ray]' runs this check")
    jobs = eval_jobs(SCENARIOS, ["collocation"], SEEDS, episodes=1)
    run = run_jobs(run_eval_job, jobs, "ray", num_cpus=2, progress=False)
    assert run.cluster["cpus"] == 2.0
    assert _numbers(run.rows) == _numbers(local_eval)


@pytest.mark.slow
def test_ray_training_sweep_equals_the_one_by_one_runs(tmp_path: Path) -> None:
    if not sweeps.ray_available():
        pytest.skip("ray is not installed: pip install 'wair-gym[ray]' runs this check")
    variants = {"tiny": TINY_TRAINING}
    local = run_jobs(run_train_job, train_jobs(variants, [0, 1], tmp_path / "local"), "local",
                     progress=False)
    ray = run_jobs(run_train_job, train_jobs(variants, [0, 1], tmp_path / "ray"), "ray",
                   num_cpus=2, progress=False)
    assert [r["seed"] for r in ray.rows] == [0, 1]
    assert all(r["num_timesteps"] == 256 for r in ray.rows)
    assert _numbers(ray.rows) == _numbers(local.rows)
    # A second sweep into the same folder is refused before it starts.
    with pytest.raises(ValueError, match="already holds a run: set resume=true"):
        train_jobs(variants, [0, 1], tmp_path / "local")
    # Two seeds are two different runs.
    assert local.rows[0]["final_eval/return"] != local.rows[1]["final_eval/return"]
