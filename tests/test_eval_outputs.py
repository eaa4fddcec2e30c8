"""wair-eval's outputs through the real command line: per-scenario and combined tables, plots,
videos, identical reruns, and the output folder's lock and refusals."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.cli import evaluate as cli
from wair_gym.cli.evaluate import main
from wair_gym.evaluation.video import read_video
from wair_gym.runs.output_dir import LOCK_FILE, MANIFEST, STAGING_DIR

TWO_RAMPS = """\
name: two-ramps
defaults: {episodes: 1, seed: 3}
scenarios:
  - {name: flat, slope_deg: 0, mu: 0.5}
  - {name: gentle, slope_deg: 10, mu: 0.5, episodes: 2}
"""


def _suite(tmp_path: Path, text: str = TWO_RAMPS, name: str = "suite.yaml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


@pytest.fixture(scope="module")
def two_ramps(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("suite")
    out = tmp / "out"
    assert main(["--suite", _suite(tmp), "--controller", "none", "--out", str(out), "--quiet"]) == 0
    return out


def test_a_suite_writes_every_scenario_and_the_combined_tables(two_ramps: Path) -> None:
    for scenario, episodes in (("flat", 1), ("gentle", 2)):
        folder = two_ramps / scenario
        for f in ("metrics.json", "episodes.json", "metrics.csv", "metrics.md", "comparison.png"):
            assert (folder / f).is_file(), (scenario, f)
        metrics = json.loads((folder / "metrics.json").read_text())
        assert metrics["none"]["episodes"]["count"] == episodes
        # No thrust is no thrust energy; friction alone holds at 0 and 10 deg with mu 0.5.
        assert metrics["none"]["thrust_energy"]["max"] == 0.0
        assert metrics["none"]["success_rate"]["mean"] == 1.0
        assert "return" in metrics["none"]
    combined = json.loads((two_ramps / "metrics.json").read_text())
    assert combined == {s: json.loads((two_ramps / s / "metrics.json").read_text())
                        for s in ("flat", "gentle")}
    rows = list(csv.DictReader(io.StringIO((two_ramps / "metrics.csv").read_text())))
    assert [(r["scenario"], r["controller"], r["episodes"], r["first_seed"]) for r in rows] == [
        ("flat", "none", "1", "3"), ("gentle", "none", "2", "3")]
    assert float(rows[1]["distance_along_slope_m_mean"]) == (
        combined["gentle"]["none"]["distance_along_slope_m"]["mean"])
    md = (two_ramps / "metrics.md").read_text()
    caption, _, header, rule, *body = md.splitlines()
    assert rule.count("---") == header.count("|") - 1
    assert caption.startswith("Table: two-ramps: 2 scenarios, the episodes and seeds of each")
    assert header.startswith("| scenario | episodes (seeds) | controller | success |")
    assert "thrust energy" in header
    assert [line.split(" | ")[:4] for line in body] == [["| flat", "1 (3-3)", "none", "1/1"],
                                                        ["| gentle", "2 (3-4)", "none", "2/2"]]
    single = (two_ramps / "gentle" / "metrics.md").read_text()
    assert single.startswith("Table: 10 deg, mu 0.5, nominal task: 2 seeded episodes")
    manifest = json.loads((two_ramps / MANIFEST).read_text())["files"]
    assert "config.json" in manifest and "gentle/comparison.png" in manifest
    assert not (two_ramps / STAGING_DIR).exists()


def test_the_same_command_twice_gives_identical_metrics(tmp_path: Path) -> None:
    # The robust task draws friction, mass, pushes and noise from each episode's seed.
    argv = ["--controller", "none", "--task", "robust", "--slope-deg", "20", "--episodes", "2",
            "--seed", "5", "--out", str(tmp_path / "out"), "--quiet"]
    assert main(argv) == 0
    first = (tmp_path / "out" / "metrics.json").read_bytes()
    episodes = json.loads((tmp_path / "out" / "episodes.json").read_text())["none"]
    assert episodes[0] != episodes[1]  # two different seeded episodes
    assert main(argv) == 0  # the same configuration may rerun into its own folder
    assert (tmp_path / "out" / "metrics.json").read_bytes() == first


def test_another_configuration_is_refused_unless_overwrite_and_then_replaces_everything(
    two_ramps: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(two_ramps, out)
    (out / "notes.txt").write_text("mine")  # not the run's: never touched
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    argv = ["--controller", "none", "--slope-deg", "0", "--mu", "0.5", "--episodes", "1",
            "--out", str(out), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "holds the results of another configuration (suite.name: 'two-ramps' -> 'custom')" in err
    assert "--overwrite" in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert main([*argv, "--overwrite"]) == 0
    # The suite's scenario folders and combined tables are gone with its config.
    assert not (out / "flat").exists() and not (out / "gentle").exists()
    config = json.loads((out / "config.json").read_text())
    assert config["suite"]["name"] == "custom"
    assert set(json.loads((out / "metrics.json").read_text())) == {"none"}
    assert (out / "notes.txt").read_text() == "mine"


def test_a_failed_run_leaves_the_previous_results_alone(
    two_ramps: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(two_ramps, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    calls = []

    def interrupted(*args: object, **kwargs: object) -> None:
        calls.append(kwargs["name"])
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run_episodes", interrupted)
    with pytest.raises(KeyboardInterrupt):
        main(["--suite", _suite(tmp_path), "--controller", "none", "--out", str(out),
              "--overwrite", "--quiet"])
    assert calls == ["none"]
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert not (out / STAGING_DIR).exists()


def test_a_second_process_on_the_same_folder_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from wair_gym.runs.output_dir import OutputDir
            with OutputDir({str(out)!r}):
                print("locked", flush=True)
                sys.stdin.read()
            """)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        assert main(["--controller", "none", "--episodes", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"is in use by another process (pid {holder.pid})" in err
        assert len(err.strip().splitlines()) == 1
    finally:
        holder.communicate("", timeout=60)
    assert holder.returncode == 0
    # Released with its holder: the folder takes a run again, and its lock goes with it.
    assert main(["--controller", "none", "--slope-deg", "0", "--episodes", "1", "--out", str(out),
                 "--quiet"]) == 0
    assert not (out / LOCK_FILE).exists()


@pytest.mark.parametrize(("make", "message"), [
    (lambda p: p.write_text("x") and p, "is a file, not a folder"),
    (lambda p: p.write_text("x") and p / "sub", "cannot be created"),
])
def test_an_out_that_is_no_folder_is_refused_before_any_work(
    make, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],  # type: ignore[no-untyped-def]
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = make(tmp_path / "taken")
    monkeypatch.setattr(cli, "run_episodes", lambda *a, **k: pytest.fail("work started"))
    assert main(["--controller", "none", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(out) in err


def test_the_video_has_one_frame_per_control_step_and_the_reset_frame(tmp_path: Path) -> None:
    # Without thrust on a steep, slippery ramp the robot falls soon after the run-up: a short
    # episode; a control step of 0.04 s (frame_skip 20) makes it shorter and the video 25 fps.
    # Small frames keep the software rendering cheap.
    kwargs = {"slope_deg": 80.0, "mu": 0.05, "frame_skip": 20}
    suite = _suite(tmp_path, "scenarios:\n  - {name: steep, slope_deg: 80, mu: 0.05, episodes: 1, "
                             "seed: 2, env_kwargs: {frame_skip: 20, width: 96, height: 64}}\n")
    out = tmp_path / "out"
    assert main(["--suite", suite, "--controller", "none", "--video", "--out", str(out),
                 "--quiet"]) == 0
    env = gym.make("WairHusky-v1", **kwargs)
    env.reset(seed=2)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
        steps, done = steps + 1, term or trunc
    frames, fps = read_video(out / "video_none.mp4")
    assert len(frames) == steps + 1
    assert fps == pytest.approx(1.0 / env.unwrapped.dt) == 25.0  # a frame per step: real time
    assert frames[0].shape == (64, 96, 3)
    assert not np.array_equal(frames[0], frames[-1])  # the robot moved
    assert json.loads((out / "episodes.json").read_text())["none"][0]["falls"] == 1.0


def test_video_writer_round_trip(tmp_path: Path) -> None:
    from wair_gym.evaluation.video import VideoWriter

    rng = np.random.default_rng(0)
    frames = [np.full((64, 96, 3), 40 * k, np.uint8) for k in range(5)]
    with VideoWriter(tmp_path / "v.mp4", fps=50) as w:
        for f in frames:
            w.append(f)
    back, fps = read_video(tmp_path / "v.mp4")
    assert (len(back), fps) == (5, 50.0)
    for a, b in zip(frames, back, strict=True):  # lossy, but flat frames stay close
        assert np.abs(a.astype(int) - b.astype(int)).mean() < 4
    with pytest.raises(RuntimeError), VideoWriter(tmp_path / "w.mp4", fps=50) as w:
        w.append(rng.integers(0, 255, (64, 96, 3), dtype=np.uint8))
        raise RuntimeError("stopped")
    assert list(tmp_path.iterdir()) == [tmp_path / "v.mp4"]  # no half-written video


def test_each_scenario_reaches_its_own_ramp(tmp_path: Path) -> None:
    # Statics: the trot alone (no thrust) holds on a slope only where tan(slope) < mu. Each pair
    # sits on one side of that line, so a scenario run on another's ramp fails the check.
    cells = {"a": (10.0, 0.25), "b": (20.0, 0.35), "c": (20.0, 0.5), "d": (30.0, 0.5)}
    lines = "".join(f"  - {{name: {n}, slope_deg: {s}, mu: {m}, episodes: 1}}\n"
                    for n, (s, m) in cells.items())
    out = tmp_path / "out"
    assert main(["--suite", _suite(tmp_path, "scenarios:\n" + lines), "--controller", "none",
                 "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    for name, (slope_deg, mu) in cells.items():
        holds = np.tan(np.radians(slope_deg)) < mu
        assert metrics[name]["none"]["success_rate"]["mean"] == float(holds), name
        assert metrics[name]["none"]["max_mu_eff"]["max"] <= mu + 1e-6, name  # inside the cone


def test_every_metric_has_a_table_column() -> None:
    from wair_gym.evaluation.metrics import METRIC_NAMES
    from wair_gym.evaluation.reports import COLUMNS

    assert set(COLUMNS) == {*METRIC_NAMES, "return"}
