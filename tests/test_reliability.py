"""Nothing lost, nothing left behind, nothing read from outside a run: one test per defect found by
trying the commands as a new user would (each failed before the fix)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _policy_run import PolicyRun, copy_run, malicious_pickle
from stable_baselines3.common.callbacks import BaseCallback

from wair_gym.cli import evaluate as eval_cli
from wair_gym.cli import experts as experts_cli
from wair_gym.cli import export as export_cli
from wair_gym.cli import train as train_cli

ENV_ID = "WairHusky-v1"


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


# --- a manifest that names files outside its run -------------------------------------------


@pytest.mark.parametrize("where", ["../ up", "absolute", "a link out"])
def test_resume_refuses_a_manifest_naming_a_pickle_outside_the_run(
    where: str, policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: the pickle outside ran (its marker appeared) and the run's TensorBoard events were
    moved to tb/aborted-... before the refusal."""
    run = copy_run(policy_run, tmp_path / "runs" / "run")
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(malicious_pickle(marker))
    latest = run / "checkpoints" / "latest.json"
    manifest = json.loads(latest.read_text())
    if where == "../ up":
        manifest["vecnormalize"] = "../../../evil.pkl"
    elif where == "absolute":
        manifest["vecnormalize"] = str(evil)
    else:  # a bare name, but a symbolic link to the pickle outside
        (run / "checkpoints" / "linked.pkl").symlink_to(evil)
        manifest["vecnormalize"] = "linked.pkl"
    latest.write_text(json.dumps(manifest))
    tb_before = sorted(p.name for p in (run / "tb").iterdir())

    assert train_cli.main(["--out", str(run), "--resume", "--ppo-timesteps", "512"]) == 2
    err = _one_line_error(capsys)
    assert "checkpoint manifest" in err and "refused" in err, err
    assert not marker.exists()  # nothing was unpickled
    assert sorted(p.name for p in (run / "tb").iterdir()) == tb_before  # nothing was moved
    assert not (run / ".lock").exists()


def test_evaluation_refuses_a_manifest_naming_another_runs_policy(
    policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: the other run's policy was evaluated (rc 0) under this run's name."""
    run = copy_run(policy_run, tmp_path / "run")
    copy_run(policy_run, tmp_path / "other")
    latest = run / "checkpoints" / "latest.json"
    manifest = json.loads(latest.read_text())
    manifest["model"] = "../../other/final_policy.zip"
    latest.write_text(json.dumps(manifest))
    out = tmp_path / "eval"
    for flags in ([], ["--trust-pickle"]):
        assert eval_cli.main(["--controller", "policy", "--policy", str(latest), *flags,
                              "--episodes", "1", "--out", str(out)]) == 2
        err = _one_line_error(capsys)
        assert "must be a bare file name" in err, err
        assert not out.exists()


# --- replacing a file the command did not write ----------------------------------------------


def test_export_does_not_replace_a_file_it_did_not_write(
    policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: --out notes.txt was replaced by the export (rc 0, no warning)."""
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes")
    run = str(policy_run.run_dir)
    assert export_cli.main([run, "--format", "torchscript", "--out", str(notes)]) == 2
    err = _one_line_error(capsys)
    assert "already exists and is not a file wair-export wrote; pass --overwrite" in err
    assert notes.read_text() == "my notes"
    # Its own export of the same settings is replaced on a rerun; other settings need the flag.
    policy = tmp_path / "policy.pt"
    assert export_cli.main([run, "--format", "torchscript", "--out", str(policy), "--quiet"]) == 0
    assert export_cli.main([run, "--format", "torchscript", "--out", str(policy), "--quiet"]) == 0
    assert export_cli.main([run, "--format", "torchscript", "--policy-kind", "latest",
                            "--out", str(policy)]) == 2
    assert "was exported with other settings" in _one_line_error(capsys)
    assert export_cli.main([run, "--format", "torchscript", "--out", str(notes), "--overwrite",
                            "--quiet"]) == 0
    assert notes.read_bytes()[:2] == b"PK"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "policy.pt"]


def test_experts_do_not_replace_a_file_they_did_not_write(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before: --out precious.npz was replaced by the new dataset."""
    precious = tmp_path / "precious.npz"
    np.savez(precious, data=np.arange(3))
    before = precious.read_bytes()
    monkeypatch.setattr(experts_cli, "generate", lambda *a, **k: pytest.fail("work started"))
    assert experts_cli.main(["--episodes", "1", "--out", str(precious)]) == 2
    err = _one_line_error(capsys)
    assert "is not an expert dataset wair-experts wrote; pass --overwrite" in err
    assert precious.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["precious.npz"]


def test_a_dataset_of_the_same_settings_is_recognised_by_its_metadata(tmp_path: Path) -> None:
    from wair_gym.experts.dataset import ExpertDataset, dataset_metadata

    cfg = experts_cli.config_from_args(
        experts_cli.build_parser().parse_args(["--episodes", "1", "--out", str(tmp_path / "d.npz")])
    )
    env = gym.make(ENV_ID)
    rows = np.zeros((2, env.observation_space.shape[0]), np.float32)
    ds = ExpertDataset(rows, np.zeros((2, env.action_space.shape[0]), np.float32),
                       np.zeros(2, np.float32), np.array([True, False]),
                       dataset_metadata(env, generator=cfg))
    ds.save(cfg.out)
    assert experts_cli.recognise_dataset(cfg)(Path(cfg.out)) is None
    other = experts_cli.config_from_args(experts_cli.build_parser().parse_args(
        ["--episodes", "2", "--out", cfg.out]))
    assert experts_cli.recognise_dataset(other)(Path(cfg.out)) == (
        "is an expert dataset of other settings")


# --- a refused run creates nothing ----------------------------------------------------------


def test_a_refused_training_run_creates_nothing_and_the_corrected_one_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before: the refused run wrote DIR/config.yaml and a lock, and the corrected command was
    then refused ("already holds a run")."""
    out = tmp_path / "DIR"
    with pytest.raises(SystemExit) as exc:
        train_cli.main(["--env-kwargs", '{"slope_deg": 95}', "--bc-epochs", "0",
                        "--out", str(out)])
    assert exc.value.code == 2
    assert "--env-kwargs slope_deg must be in [0, 80], got 95" in _one_line_error(capsys)
    assert not out.exists()
    started: list[Any] = []
    monkeypatch.setattr(train_cli, "_train_and_report", lambda config, args: started.append(1)
                        or 0)
    assert train_cli.main(["--env-kwargs", '{"slope_deg": 25}', "--bc-epochs", "0",
                           "--out", str(out)]) == 0
    assert started == [1]
    assert not out.exists()  # the stand-in wrote nothing, and the empty folder went with the lock


def test_one_rule_per_quantity_in_the_env_the_flags_and_env_kwargs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: gym.make accepted slope 85 deg and mu 5 while every command refused them."""
    for kwargs, text in (({"slope_deg": 85.0}, "slope_deg must be in [0, 80], got 85.0"),
                         ({"mu": 5.0}, "mu must be in (0, 2], got 5.0")):
        with pytest.raises(ValueError) as env_error:
            gym.make(ENV_ID, **kwargs)
        assert str(env_error.value) == text
        (name, value), = kwargs.items()
        flag = f"--{name.replace('_', '-')}"
        assert eval_cli.main([flag, str(value), "--out", str(tmp_path / "e")]) == 2
        assert f"{flag} {text.split(' ', 1)[1]}" in _one_line_error(capsys)
        with pytest.raises(SystemExit):
            train_cli.main(["--env-kwargs", json.dumps(kwargs), "--bc-epochs", "0",
                            "--out", str(tmp_path / "t")])
        assert f"--env-kwargs {text}" in _one_line_error(capsys)
    assert not list(tmp_path.iterdir())


# --- locks -------------------------------------------------------------------------------


def test_no_lock_is_left_beside_an_export_that_failed_or_in_an_output_folder(
    policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Before: .lock stayed in every output folder and .policy.onnx.lock beside the export."""
    from wair_gym.runs.output_dir import OutputDir, file_lock_path

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise ValueError("the exporter broke")

    monkeypatch.setattr(export_cli, "export_torchscript", broken)
    out = tmp_path / "exports" / "policy.pt"
    assert export_cli.main([str(policy_run.run_dir), "--format", "torchscript",
                            "--out", str(out), "--quiet"]) == 2
    assert "the exporter broke" in _one_line_error(capsys)
    assert not (tmp_path / "exports").exists()  # the folder it made, empty, went too
    assert not file_lock_path(out).exists()
    folder = tmp_path / "results"
    with OutputDir(folder, command="wair-eval") as held:
        assert (folder / ".lock").is_file()
        (held.staging / "a.json").parent.mkdir()
        (held.staging / "a.json").write_text("{}")
        held.commit({"x": 1})
    assert sorted(p.name for p in folder.iterdir()) == ["a.json", "config.json", "outputs.json"]


KILLED_HOLDER = textwrap.dedent("""
    import os, signal, sys
    from wair_gym.runs.output_dir import OutputDir
    OutputDir(sys.argv[1]).open()
    os.kill(os.getpid(), signal.SIGKILL)
""")


def test_a_killed_run_leaves_no_staging_folder_and_its_stale_lock_is_taken_over(
    tmp_path: Path,
) -> None:
    """Before: an empty .staging/ stayed after a SIGKILL."""
    from wair_gym.runs.output_dir import OutputDir

    folder = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", KILLED_HOLDER, str(folder)], timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert [p.name for p in folder.iterdir()] == [".lock"]  # the stale lock, nothing else
    with OutputDir(folder, command="wair-eval"):
        assert (folder / ".lock").read_text().strip() == str(os.getpid())
    assert list(folder.iterdir()) == []  # the next run took it over and removed it


# --- resume skips what is done --------------------------------------------------------------


class StopAtFirstStep(BaseCallback):
    def _on_step(self) -> bool:
        raise KeyboardInterrupt


def test_a_resumed_run_reuses_its_exploration_choice_and_reference_evaluations(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Before: the resumed run chose the exploration noise again (15 s) and ran the reference
    controllers again (61 s)."""
    from test_train_faults import made_up_dataset

    from wair_gym.training import run as training
    from wair_gym.training.config import TrainConfig

    calls = {"exploration": 0, "references": 0}
    choose = training.choose_log_std

    def counted_choice(*args: Any, **kwargs: Any) -> Any:
        calls["exploration"] += 1
        return choose(*args, **kwargs)

    def references(env_id: str, env_kwargs: Any, episodes: int, seed: int,
                   names: Any) -> dict[str, dict[str, float]]:
        calls["references"] += len(names)  # controllers measured
        metrics = {"success_rate": 0.5, "thrust_energy": 1.0, "min_normal_force_N": 2.0,
                   "cone_saturation_frac": 0.0, "return": 1.0}
        return {n: dict(metrics) for n in names}

    monkeypatch.setattr(training, "choose_log_std", counted_choice)
    monkeypatch.setattr(training, "reference_metrics", references)
    experts = made_up_dataset(tmp_path / "random.npz")
    config = TrainConfig.from_dict({
        "env_id": ENV_ID, "env_kwargs": {"slope_deg": 10.0}, "experts_path": str(experts),
        "out_dir": str(tmp_path / "run"), "seed": 3,
        "bc": {"epochs": 1, "eval_episodes": 0, "exploration_episodes": 1},
        "ppo": {"total_timesteps": 128, "n_envs": 2, "n_steps": 64, "batch_size": 64,
                "n_epochs": 1, "net_arch": [16], "eval_episodes": 1, "eval_every_steps": 0,
                "reference_controllers": ["collocation", "mpc"], "progress_every_steps": 0},
    })
    with pytest.raises(KeyboardInterrupt):
        training.train(config, extra_callbacks=[StopAtFirstStep()])
    assert calls == {"exploration": 1, "references": 2}
    start = json.loads((tmp_path / "run" / training.START_FILE).read_text())
    result = training.train(config.replace(resume=True))
    assert calls == {"exploration": 1, "references": 2}  # nothing measured again
    assert result.exploration == start["exploration"] and result.num_timesteps == 128
    assert set(result.references) == {"collocation", "mpc"}


# --- messages -------------------------------------------------------------------------------


def test_a_corrupt_pickle_is_named_and_called_corrupt(
    policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: the message was only 'could not find MARK'."""
    run = copy_run(policy_run, tmp_path / "run")
    (run / "vecnormalize.pkl").write_bytes(b"\x80\x04garbage, not a pickle")
    assert eval_cli.main(["--controller", "policy", "--policy", str(run), "--trust-pickle",
                          "--episodes", "1", "--out", str(tmp_path / "out")]) == 2
    err = _one_line_error(capsys)
    assert f"{str(run / 'vecnormalize.pkl')!r} is corrupt or not an SB3 VecNormalize pickle" in err


def test_an_unknown_policy_file_is_one_short_sentence_pointing_to_help(
    policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: a 400-character line listing twelve file names."""
    run = copy_run(policy_run, tmp_path / "run")
    notes = run / "notes.txt"
    notes.write_text("x")
    assert eval_cli.main(["--policy", str(notes), "--out", str(tmp_path / "out")]) == 2
    err = _one_line_error(capsys)
    assert "see --help" in err and len(err) - len(str(notes)) < 140, err


# --- the default export on the main install, the human render without a display -----------


def test_the_default_export_format_needs_only_the_main_install() -> None:
    """Before: the default, onnx, needed the export extra."""
    import tomllib

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    main = {d.split(">")[0].split("=")[0] for d in project["project"]["dependencies"]}
    assert export_cli.ExportConfig(run_dir=".", out="p.onnx").format == "onnx"
    assert {"onnx", "onnxscript", "onnxruntime"} <= main


def test_a_human_render_without_a_display_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: the process aborted inside GLFW at the first frame."""
    if not sys.platform.startswith("linux"):
        pytest.skip("only Linux names its display in the environment")
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(ValueError, match="render_mode 'human' needs a display, and neither "
                       "DISPLAY nor WAYLAND_DISPLAY is set"):
        gym.make(ENV_ID, render_mode="human")

