"""The README's main job: the pipeline end to end with tiny budgets (its headline preset; the
robust preset's plan is checked apart), and its stage records (what a rerun skips, redoes or
resumes)."""

from __future__ import annotations

import dataclasses
import importlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from wair_gym.cli.pipeline import (
    STAGES_FILE,
    PipelineConfig,
    StageRecord,
    decide,
    load_records,
    main,
    plan,
)

TINY = ["--preset", "headline", "--slope-deg", "10", "--expert-episodes", "2", "--bc-epochs", "2",
        "--ppo-timesteps", "64", "--eval-episodes", "1"]
STAGES = ["collocation", "experts", "train", "baselines", "policies"]
TRAIN_CLI = "wair_gym.cli.train"
EVAL_CLI = "wair_gym.cli.evaluate"


def _argv(out: Path, *changes: str) -> list[str]:
    """The tiny pipeline into ``out``; later flags override earlier ones (argparse)."""
    return ["--out", str(out), *TINY, *changes]


def _headers(stdout: str) -> dict[str, str]:
    """Stage name -> what its '[i/5] name: ...' line says."""
    heads = {}
    for line in stdout.splitlines():
        if line.startswith("[") and "] " in line:
            name, _, said = line.split("] ", 1)[1].partition(": ")
            heads[name] = said
    assert list(heads) == STAGES, stdout
    return heads


def _records(out: Path) -> dict[str, StageRecord]:
    return load_records(out / STAGES_FILE)


def _spy(monkeypatch: pytest.MonkeyPatch, module: str) -> list[list[str]]:
    """Record the argv of every call to ``module.main`` (which still runs)."""
    mod = importlib.import_module(module)
    real, calls = mod.main, []

    def spy(argv: list[str]) -> int:
        calls.append(list(argv))
        return real(argv)

    monkeypatch.setattr(mod, "main", spy)
    return calls


def _patch(monkeypatch: pytest.MonkeyPatch, module: str, fake: Callable[[list[str]], int]) -> None:
    monkeypatch.setattr(importlib.import_module(module), "main", fake)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One complete tiny pipeline; tests that change it work on a copy (``_copy``)."""
    out = tmp_path_factory.mktemp("pipeline") / "pipe"
    assert main(_argv(out)) == 0
    return out


def _copy(finished_run: Path, tmp_path: Path) -> Path:
    out = tmp_path / "pipe"
    shutil.copytree(finished_run, out)
    return out


def test_pipeline_runs_every_stage_and_records_it(finished_run: Path) -> None:
    out = finished_run
    for f in ("collocation/summary.json", "experts.npz", "train/train_summary.json",
              "eval/baselines/metrics.json", "eval/policies/metrics.json", "comparison.json",
              "comparison.md", "comparison.png", "pipeline_config.json", "logs/train.log"):
        assert (out / f).is_file(), f
    metrics = json.loads((out / "eval/policies/metrics.json").read_text())
    assert set(metrics) == {"policy:train:bc", "policy:train:final"}
    records = _records(out)
    stages = plan(PipelineConfig(out=str(out), preset="headline", slope_deg=10, expert_episodes=2,
                                 bc_epochs=2, ppo_timesteps=64, eval_episodes=1))
    assert list(records) == [s.name for s in stages]
    for s in stages:
        rec = records[s.name]
        assert (rec.status, rec.hash, rec.settings) == ("done", s.hash, s.settings), s.name
        assert rec.finished is not None and rec.result_id
    assert records["train"].inputs == {"experts": records["experts"].result_id}
    assert records["policies"].inputs == {"train": records["train"].result_id}
    assert records["baselines"].inputs == {}


def test_unchanged_rerun_skips_every_stage(finished_run: Path, capsys: pytest.CaptureFixture) -> None:
    before = (finished_run / STAGES_FILE).read_bytes()
    capsys.readouterr()
    assert main(_argv(finished_run)) == 0
    assert capsys.readouterr().out.count("skipped") == len(STAGES)
    assert (finished_run / STAGES_FILE).read_bytes() == before
    assert not (finished_run / "stale").exists()


def test_changed_setting_redoes_its_stage_and_those_after(
    finished_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = _copy(finished_run, tmp_path)
    old = _records(out)
    train_calls = _spy(monkeypatch, TRAIN_CLI)
    assert main(_argv(out, "--ppo-timesteps", "128")) == 0
    heads = _headers(capsys.readouterr().out)
    assert heads["collocation"].endswith("skipped (use --force to redo)")
    assert heads["experts"].endswith("skipped (use --force to redo)")
    assert heads["train"] == "settings changed (ppo_timesteps: 64 -> 128), redoing"
    assert heads["baselines"].endswith("skipped (use --force to redo)")
    assert heads["policies"] == (f"settings changed (train stage: {old['train'].hash[:8]} -> "
                                 f"{_records(out)['train'].hash[:8]}), redoing")
    # Changed settings: a fresh training run, the old results kept aside, not mixed in.
    assert len(train_calls) == 1 and "--resume" not in train_calls[0]
    summary = json.loads((out / "train/train_summary.json").read_text())
    assert summary["resumed_from_timesteps"] is None
    assert len(list((out / "stale").glob("train-*/train/train_summary.json"))) == 1
    assert len(list((out / "stale").glob("policies-*/policies/metrics.json"))) == 1
    new = _records(out)
    assert new["collocation"] == old["collocation"] and new["experts"] == old["experts"]
    assert new["baselines"] == old["baselines"]
    assert new["train"].settings["args"]["ppo_timesteps"] == 128
    assert all(r.status == "done" for r in new.values())


def test_failed_stage_is_never_done_and_is_redone(
    finished_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = _copy(finished_run, tmp_path)
    argv = _argv(out, "--eval-episodes", "2")  # a change that affects the evaluations only

    def half_written(argv: list[str]) -> Path:
        folder = Path(argv[argv.index("--out") + 1])
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metrics.json").write_text("{}")  # even a result file does not make it done
        return folder

    def exits_1(argv: list[str]) -> int:
        half_written(argv)
        return 1

    def exits_2(argv: list[str]) -> int:  # argparse's parser.error
        raise SystemExit(2)

    def crashes(argv: list[str]) -> int:
        half_written(argv)
        raise RuntimeError("evaluation crashed")

    for fake, code in ((exits_1, 1), (exits_2, 2)):
        _patch(monkeypatch, EVAL_CLI, fake)
        assert main(argv) == code
        rec = _records(out)["baselines"]
        assert (rec.status, rec.exit_code, rec.result_id) == ("failed", code, None)
    _patch(monkeypatch, EVAL_CLI, crashes)
    with pytest.raises(RuntimeError, match="evaluation crashed"):
        main(argv)
    rec = _records(out)["baselines"]
    assert (rec.status, rec.exit_code, rec.result_id) == ("failed", None, None)

    monkeypatch.undo()
    capsys.readouterr()
    assert main(argv) == 0
    heads = _headers(capsys.readouterr().out)
    assert heads["baselines"] == "its last run did not finish (failed), redoing"
    assert heads["policies"].startswith("settings changed (episodes: 1 -> 2")
    assert [h.endswith("skipped (use --force to redo)") for h in heads.values()] == [True] * 3 + [False] * 2
    assert _records(out)["baselines"].status == "done"
    metrics = json.loads((out / "eval/baselines/metrics.json").read_text())
    assert set(metrics) == {"none", "collocation", "mpc"}  # the real result, not the stub
    policies = json.loads((out / "eval/policies/metrics.json").read_text())
    assert set(policies) == {"policy:train:bc", "policy:train:final"}
    table = json.loads((out / "comparison.json").read_text())["scenarios"]["headline"]
    assert list(table) == ["none", "collocation", "mpc", "cloned", "fine-tuned"]


def test_interrupted_stage_is_not_done_and_training_resumes(
    finished_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = _copy(finished_run, tmp_path)
    argv = _argv(out, "--ppo-timesteps", "128")

    def interrupted(argv: list[str]) -> int:
        Path(argv[argv.index("--out") + 1]).mkdir(parents=True)
        raise KeyboardInterrupt

    _patch(monkeypatch, TRAIN_CLI, interrupted)
    with pytest.raises(KeyboardInterrupt):
        main(argv)
    rec = _records(out)["train"]
    assert (rec.status, rec.result_id) == ("interrupted", None)
    assert rec.settings["args"]["ppo_timesteps"] == 128

    monkeypatch.undo()
    train_calls = _spy(monkeypatch, TRAIN_CLI)
    capsys.readouterr()
    assert main(argv) == 0
    heads = _headers(capsys.readouterr().out)
    assert heads["train"] == "its last run did not finish (interrupted), resuming it"
    assert heads["policies"].startswith("settings changed (train stage: ")
    assert len(train_calls) == 1 and train_calls[0][-1] == "--resume"
    assert all(r.status == "done" for r in _records(out).values())


# Each PipelineConfig field but those of where and how, with a valid value other than the default.
CHANGED = {"slope_deg": 31.0, "mu": 0.4, "expert_episodes": 7, "bc_epochs": 31,
           "dagger_rounds": 1, "ppo_timesteps": 4097, "eval_episodes": 4, "seed": 1,
           "env_id": "WairHusky-v0", "env_kwargs": {"frame_skip": 20}, "preset": "headline"}
NOT_SETTINGS = {"out", "force", "workers", "verbose", "baselines_from"}


def test_every_config_field_reaches_a_stage_hash() -> None:
    # A new field must be given a changed value here, and then must reach some stage's settings.
    fields = {f.name for f in dataclasses.fields(PipelineConfig)}
    assert set(CHANGED) == fields - NOT_SETTINGS
    for preset in ("robust", "headline"):
        base = {s.name: s.hash for s in plan(PipelineConfig(preset=preset))}
        for name, value in CHANGED.items():
            if name == "preset":
                value = "robust" if preset == "headline" else "headline"
            changed = {s.name: s.hash for s in plan(PipelineConfig(**{"preset": preset, name: value}))}
            assert changed != base, f"{name} changes no stage's settings ({preset})"
        # Where the results live, --force, the processes and the terminal are no settings.
        how = PipelineConfig(preset=preset, out="elsewhere", force=True, workers=1, verbose=True)
        assert {s.name: s.hash for s in plan(how)} == base


def test_the_default_is_the_robust_comparison() -> None:
    """The main job trains on the robust task (DAgger, keep_best by success) and compares every
    controller on the comparison suite's episodes, the same for every training seed."""
    stages = {s.name: s for s in plan(PipelineConfig())}
    train = stages["train"].argv()
    assert train[train.index("--env-kwargs") + 1] == (
        '{"domain_randomization": "robust", "reward_weights": {"thrust_effort": -60.0}}')
    assert train[train.index("--dagger-rounds") + 1] == "2"
    assert train[train.index("--ppo-keep-best-by") + 1] == "success"
    for name in ("baselines", "policies"):
        argv = stages[name].argv()
        assert argv[argv.index("--suite") + 1] == "comparison"
        assert "--seed" not in argv  # the suite's seeds
    policies = stages["policies"].argv()
    assert [Path(p).name for p in policies[policies.index("--policy") + 1:][:2]] == [
        "dagger_policy.json", "final_policy.json"]
    other_seed = {s.name: s.hash for s in plan(PipelineConfig(seed=3))}
    assert other_seed["baselines"] == stages["baselines"].hash  # not redone for another seed


def test_a_change_redoes_every_stage_after_it(tmp_path: Path) -> None:
    old = {s.name: s for s in plan(PipelineConfig(out=str(tmp_path)))}
    new = {s.name: s for s in plan(PipelineConfig(out=str(tmp_path), bc_epochs=40))}
    assert [n for n in old if old[n].hash != new[n].hash] == ["train", "policies"]
    record = StageRecord(status="done", hash=old["train"].hash, settings=old["train"].settings,
                         inputs={"experts": "e1"}, result_id="t1")
    said = decide(new["train"], record, {"experts": "e1"}, force=False)
    assert (said.run, said.resume) == (True, False)
    assert said.message == f"settings changed (bc_epochs: {PipelineConfig().resolved.bc_epochs} -> 40), redoing"
    # Same settings, but the experts were redone since (another result id): redo, never resume.
    for status in ("done", "interrupted"):
        rec = dataclasses.replace(record, hash=new["train"].hash, settings=new["train"].settings,
                                  status=status)
        said = decide(new["train"], rec, {"experts": "e2"}, force=False)
        assert (said.run, said.resume) == (True, False), status
        assert "experts stage's result was redone" in said.message


def test_results_without_a_record_or_a_result_are_redone(tmp_path: Path) -> None:
    stage = plan(PipelineConfig(out=str(tmp_path)))[4]
    assert decide(stage, None, {"train": "t1"}, force=False).message == stage.title
    (tmp_path / "eval/policies").mkdir(parents=True)
    (tmp_path / "eval/policies/metrics.json").write_text("{}")
    said = decide(stage, None, {"train": "t1"}, force=False)
    assert said.run and "holds results with no stage record" in said.message
    done = StageRecord(status="done", hash=stage.hash, settings=stage.settings,
                       inputs={"train": "t1"}, result_id="v1")
    assert not decide(stage, done, {"train": "t1"}, force=False).run
    assert decide(stage, done, {"train": "t1"}, force=True).run
    (tmp_path / "eval/policies/metrics.json").unlink()
    said = decide(stage, done, {"train": "t1"}, force=False)
    assert said.run and said.message.endswith("metrics.json is missing, redoing")


@pytest.mark.parametrize(
    ("text", "expected"),
    [("{", "is not readable JSON"), ('{"policies": {"status": "ok", "hash": "x", "settings": {}}}',
                                     "status 'ok' is not one of started, done, failed, interrupted")],
)
def test_a_broken_stages_file_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture, text: str, expected: str
) -> None:
    (tmp_path / STAGES_FILE).write_text(text)
    assert main(["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / STAGES_FILE) in err and expected in err and len(err.splitlines()) == 1


def test_bad_flags_are_refused(capsys: pytest.CaptureFixture) -> None:
    assert main(["--eval-episodes", "0"]) == 2
    assert "--eval-episodes" in capsys.readouterr().err


def test_too_few_expert_episodes_for_cloning_are_refused_before_any_stage(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "pipe"
    assert main(["--expert-episodes", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--expert-episodes must be at least 2" in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_baselines_from_another_seed_are_copied_not_evaluated(
    finished_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A run whose baselines are another's (a suite's episodes are the same for every training
    seed; here another PPO budget): --baselines-from copies them, and refuses a folder whose
    baselines ran with other settings before any work."""
    evals = _spy(monkeypatch, EVAL_CLI)
    out = tmp_path / "longer"
    capsys.readouterr()
    assert main(_argv(out, "--ppo-timesteps", "128", "--baselines-from", str(finished_run))) == 0
    said = capsys.readouterr().out
    assert "copied from" in said
    assert [a for a in evals if a[a.index("--out") + 1].endswith("baselines")] == []
    src, got = _records(finished_run)["baselines"], _records(out)["baselines"]
    assert (got.status, got.hash, got.result_id) == ("done", src.hash, src.result_id)
    assert (out / "eval/baselines/metrics.json").read_bytes() == (
        finished_run / "eval/baselines/metrics.json").read_bytes()
    assert (out / "comparison.json").is_file()
    # The headline preset's evaluation seeds follow the training seed: other settings, refused.
    other = tmp_path / "other"
    evals.clear()
    assert main(_argv(other, "--seed", "1", "--baselines-from", str(finished_run))) == 2
    err = capsys.readouterr().err
    assert "ran its baselines with other settings (seed: 10000 -> 10001)" in err
    assert evals == [] and not (other / STAGES_FILE).exists()
