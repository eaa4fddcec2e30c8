"""The README's main job: the quick default pipeline, end to end with tiny budgets."""

from __future__ import annotations

import json
from pathlib import Path

from wair_gym.pipeline import main


def test_pipeline_runs_every_stage_and_resumes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "pipe"
    argv = ["--out", str(out), "--slope-deg", "10", "--expert-episodes", "2", "--bc-epochs", "2",
            "--ppo-timesteps", "64", "--eval-episodes", "1"]
    assert main(argv) == 0
    for f in ("collocation/summary.json", "experts.npz", "train/train_summary.json",
              "eval/metrics.json", "eval/comparison.png", "pipeline_config.json"):
        assert (out / f).is_file(), f
    metrics = json.loads((out / "eval/metrics.json").read_text())
    assert set(metrics) == {"none", "collocation", "policy"}
    capsys.readouterr()
    # A second run finds every result and redoes nothing.
    assert main(argv) == 0
    assert capsys.readouterr().out.count("skipped") == 4


def test_bad_flags_are_refused(capsys) -> None:
    assert main(["--eval-episodes", "0"]) == 2
    assert "--eval-episodes" in capsys.readouterr().err
