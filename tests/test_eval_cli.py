"""wair-eval: seeded baseline episodes and the metrics file."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from wair_gym.cli.evaluate import main
from wair_gym.evaluation.metrics import METRIC_NAMES


def test_eval_writes_metrics_for_every_controller(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    proc = subprocess.run(
        [sys.executable, "-m", "wair_gym.cli.evaluate", "--controller", "none", "collocation",
         "--slope-deg", "10", "--episodes", "2", "--seed", "0", "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"none", "collocation"}
    for name in ("none", "collocation"):
        assert set(METRIC_NAMES) | {"return"} <= set(metrics[name])
        for m in (*METRIC_NAMES, "return"):
            assert {"mean", "std"} <= set(metrics[name][m])
    # 10 degrees, mu 0.35: friction alone holds, both succeed; only collocation spends thrust.
    assert metrics["none"]["success_rate"]["mean"] == 1.0
    assert metrics["none"]["thrust_energy"]["mean"] == 0.0
    assert (out / "comparison.png").stat().st_size > 10_000
    assert "success_rate" in proc.stdout


def test_same_seed_same_metrics(tmp_path: Path) -> None:
    args = ["--controller", "none", "--slope-deg", "30", "--episodes", "2", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "episodes.json").read_text())
    b = json.loads((tmp_path / "b" / "episodes.json").read_text())
    assert a == b


@pytest.mark.parametrize(
    ("argv", "name"),
    [(["--controller", "oracle"], "oracle"), (["--episodes", "0"], "--episodes"),
     (["--mu", "-1"], "--mu"), (["--controller", "policy"], "--policy"),
     (["--slope-deg", "90"], "--slope-deg"), (["--ground-mu", "0"], "--ground-mu")],
)
def test_bad_flags_exit_2(argv: list[str], name: str, tmp_path: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*argv, "--out", str(tmp_path)]) == 2
    assert name in capsys.readouterr().err


def test_ground_mu_is_hidden_from_the_planners() -> None:
    from wair_gym.evaluation.suites import Scenario

    kw = Scenario(mu=0.35, ground_mu=0.3).env_kwargs_resolved()
    assert kw["mu"] == 0.35  # what the controllers plan with
    assert kw["domain_randomization"]["friction_mu"] == (0.3, 0.3)  # what the ground has


def test_policy_kind_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--policy-kind", "best", "--out", str(tmp_path)]) == 2
    assert ("--policy-kind must be one of final, bc, dagger, latest or ckpt_<steps> (a "
            "checkpoint); got 'best'") in capsys.readouterr().err


def test_task_robust_randomises_every_controllers_episodes_alike(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from wair_gym.envs.randomization import ROBUST
    from wair_gym.evaluation.suites import Scenario

    kw = Scenario(task="robust").env_kwargs_resolved()
    assert kw["domain_randomization"] == ROBUST.as_dict()
    # A named disturbance replaces the task's range for it alone.
    kw = Scenario(task="robust", ground_mu=0.3).env_kwargs_resolved()
    assert kw["domain_randomization"]["friction_mu"] == (0.3, 0.3)
    assert kw["domain_randomization"]["slope_deg"] == ROBUST.slope_deg
    assert "domain_randomization" not in Scenario().env_kwargs_resolved()
    assert main(["--task", "windy", "--out", str(tmp_path)]) == 2
    assert "--task must be one of 'nominal', 'robust', 'robust3d'; got 'windy'" in capsys.readouterr().err


def test_episodes_spread_over_workers_give_the_rows_of_one_process() -> None:
    """Every episode depends only on its seed and the controller's reset: two workers give the
    rows and traces one process gives, in episode order."""
    from functools import partial

    from wair_gym.controllers import make_baseline
    from wair_gym.evaluation.runner import run_episodes

    for name, kwargs, episodes in (("none", {"domain_randomization": "robust"}, 4),
                                   ("collocation", {"slope_deg": 20.0}, 2)):
        serial = run_episodes(make_baseline(name), "WairHusky-v1", kwargs, episodes, 3,
                              progress=False)
        spread = run_episodes(make_baseline(name), "WairHusky-v1", kwargs, episodes, 3,
                              progress=False, workers=2, factory=partial(make_baseline, name))
        assert spread.episodes == serial.episodes, name
        assert [t.distance_m for t in spread.traces] == [t.distance_m for t in serial.traces]
