"""benchmarks/bench_training.py's cache: each run, dataset and evaluation is reused for exactly the
settings it depends on, and a folder written before per-artefact stamps is read by its one
settings.json."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from _scripts import load_script

from wair_gym.core.config_hash import config_hash
from wair_gym.runs.atomic import atomic_write_json
from wair_gym.runs.settings_stamp import read_stamp, stamp_path, write_stamp

LEGACY = {"checkpoint_every": 8192, "dagger_rounds": 2, "expert_episodes": 30,
          "ppo_timesteps": 150000, "reward_weights": {"thrust_effort": -60}, "suite_episodes": 50}


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return load_script("benchmarks/bench_training.py")


def namespace(**changes: Any) -> argparse.Namespace:
    values = {k: v for k, v in LEGACY.items() if k != "reward_weights"}
    values.update(out="unused", seeds=5, methods=["bc_ppo"], dagger_episodes_per_round=4,
                  reward_weights=json.dumps(LEGACY["reward_weights"]))
    values.update(changes)
    return argparse.Namespace(**values)


def make_cache(bench: ModuleType, out: Path, **changes: Any) -> Any:
    args = namespace(**changes)
    return bench.BenchCache(out, args, args.expert_episodes)


def argv(out: Path, *extra: str) -> list[str]:
    return ["--out", str(out), "--ppo-timesteps", "150000", "--checkpoint-every", "8192",
            "--reward-weights", '{"thrust_effort": -60}', *extra]


def legacy_folder(out: Path) -> Path:
    """A folder as the benchmark wrote it before stamps: one settings.json, names without the
    expert-episode count."""
    atomic_write_json(out / "settings.json", {"settings": LEGACY, "hash": config_hash(LEGACY)})
    for name in ("bc_ppo_seed0", "bc_dagger_ppo_seed0", "scratch_seed0"):
        (out / "runs" / name).mkdir(parents=True)
    (out / "experts.npz").write_bytes(b"")
    return out


def finished_run(run: Path, expert_steps: int, success_by_ppo_steps: dict[int, float]) -> None:
    """A run's results as the benchmark reads them: its summary and its cached suite curve."""
    run.mkdir(parents=True, exist_ok=True)
    atomic_write_json(run / "train_summary.json",
                      {"expert_env_steps": expert_steps, "dagger_env_steps": 0, "dagger": False})
    atomic_write_json(run / "suite_curve.json", {
        str(k): {"success_rate": v, "thrust_energy": 300.0} for k, v in success_by_ppo_steps.items()
    })


def test_legacy_folder_is_read_with_its_settings(bench: ModuleType, tmp_path: Path) -> None:
    out = legacy_folder(tmp_path)
    same = make_cache(bench, out)
    assert same.run("bc_ppo", 0) == out / "runs" / "bc_ppo_seed0"
    assert same.run("bc_dagger_ppo", 0) == out / "runs" / "bc_dagger_ppo_seed0"
    assert same.run("scratch", 0) == out / "runs" / "scratch_seed0"
    assert same.experts() == out / "experts.npz"
    # Seeds the old folder does not hold get the names that carry the count.
    assert same.run("bc_dagger_ppo", 3) == out / "runs" / "bc_dagger_ppo_30ep_seed3"

    fewer = make_cache(bench, out, expert_episodes=16)
    assert fewer.run("scratch", 0) == out / "runs" / "scratch_seed0"
    assert fewer.run("bc_ppo", 0) == out / "runs" / "bc_ppo_16ep_seed0"
    assert fewer.experts() == out / "experts_16ep.npz"


def test_settings_a_run_depends_on_refuse_it(bench: ModuleType, tmp_path: Path) -> None:
    out = legacy_folder(tmp_path)
    cache = make_cache(bench, out, ppo_timesteps=100000)
    with pytest.raises(SystemExit, match="ppo_timesteps: 150000 -> 100000"):
        cache.run("scratch", 0)
    # The DAgger rounds are no setting of a run without DAgger.
    assert make_cache(bench, out, dagger_rounds=3).run("bc_ppo", 0) \
        == out / "runs" / "bc_ppo_seed0"
    with pytest.raises(SystemExit, match="dagger_rounds: 2 -> 3"):
        make_cache(bench, out, dagger_rounds=3).run("bc_dagger_ppo", 0)


def test_a_runs_own_stamp_wins_over_the_folders(bench: ModuleType, tmp_path: Path) -> None:
    out = legacy_folder(tmp_path)
    run = out / "runs" / "bc_ppo_16ep_seed0"
    run.mkdir()
    write_stamp(run, {**bench.settings_of("bc_ppo", LEGACY), "expert_episodes": 16,
                      "checkpoint_every": 4096})
    with pytest.raises(SystemExit, match="checkpoint_every: 4096 -> 8192"):
        make_cache(bench, out, expert_episodes=16).run("bc_ppo", 0)
    assert make_cache(bench, out, expert_episodes=16, checkpoint_every=4096).run(
        "bc_ppo", 0) == run


def test_an_unrecorded_artefact_is_refused(bench: ModuleType, tmp_path: Path) -> None:
    (tmp_path / "runs" / "scratch_seed0").mkdir(parents=True)
    with pytest.raises(SystemExit, match="holds no record of the settings"):
        make_cache(bench, tmp_path).run("scratch", 0)


def test_a_stale_evaluation_is_removed_and_redone(bench: ModuleType, tmp_path: Path) -> None:
    out = legacy_folder(tmp_path)
    curve = out / "runs" / "scratch_seed0" / "suite_curve.json"
    curve.write_text("{}")
    assert make_cache(bench, out).fresh(curve, "suite_curve")
    assert not make_cache(bench, out, suite_episodes=20).fresh(curve, "suite_curve")
    assert not curve.exists()
    assert read_stamp(stamp_path(curve)) == {"suite_episodes": 20, "reward_weights": LEGACY[
        "reward_weights"]}
    curve.write_text("{}")
    assert make_cache(bench, out, suite_episodes=20).fresh(curve, "suite_curve")


def test_a_tampered_stamp_is_an_error(bench: ModuleType, tmp_path: Path) -> None:
    atomic_write_json(tmp_path / "settings.json", {"settings": LEGACY, "hash": "0" * 16})
    assert bench.main(argv(tmp_path, "--methods", "scratch")) == 2


def test_fewer_expert_episodes_reuse_scratch_and_keep_both_counts(
        bench: ModuleType, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Whole command lines over finished runs: scratch's runs and every evaluation are reused at
    another expert-episode count, and each count's BC+PPO runs are reported with their own steps."""
    out = legacy_folder(tmp_path)
    atomic_write_json(out / "baselines.json", {
        "collocation": {"success_rate": 0.76, "thrust_energy": 186.0},
        "mpc": {"success_rate": 0.8, "thrust_energy": 291.0},
    })
    finished_run(out / "runs" / "scratch_seed0", 0, {8192: 0.5, 16384: 0.75})
    finished_run(out / "runs" / "bc_ppo_seed0", 8000, {0: 0.74, 8192: 0.9})
    # The 16-episode run and dataset as the benchmark stamps them before making them.
    fewer = make_cache(bench, out, expert_episodes=16)
    write_stamp(fewer.experts(), fewer.want("experts"))
    fewer.experts().write_bytes(b"")
    run16 = fewer.run("bc_ppo", 0)
    write_stamp(run16, fewer.want("bc_ppo"))
    finished_run(run16, 4000, {0: 0.6, 8192: 0.8})

    # Both counts at once: each count's runs, scratch's once.
    assert bench.main(argv(out, "--seeds", "1", "--expert-episodes", "30", "16",
                           "--methods", "bc_ppo", "scratch")) == 0
    report = json.loads((out / "bench_training.json").read_text())
    assert {k: v["steps_to_target"] for k, v in report["methods"].items()} == {
        "bc_ppo_30ep": [8000], "bc_ppo_16ep": [12192], "scratch": [16384]}
    # Each crossing lies after the evaluation before it (the cloned policy's own steps when that
    # one already reaches the target), and the ratio's range follows from those brackets.
    assert {k: v["steps_before_target"] for k, v in report["methods"].items()} == {
        "bc_ppo_30ep": [8000], "bc_ppo_16ep": [4000], "scratch": [8192]}
    assert report["methods"]["bc_ppo_16ep"]["ratio_to_scratch"] == pytest.approx(12192 / 16384)
    assert report["methods"]["bc_ppo_16ep"]["ratio_to_scratch_range"] == pytest.approx(
        [4000 / 16384, 12192 / 8192])
    assert report["methods"]["bc_ppo_30ep"]["ratio_to_scratch_range"] == pytest.approx(
        [8000 / 16384, 8000 / 8192])
    assert report["settings"]["expert_episodes"] == [30, 16]
    assert [report["methods"][k]["runs"] for k in ("bc_ppo_30ep", "bc_ppo_16ep", "scratch")] == [
        {"0": "bc_ppo_seed0"}, {"0": "bc_ppo_16ep_seed0"}, {"0": "scratch_seed0"}]
    assert not [line for line in capsys.readouterr().out.splitlines() if line.startswith("training")]
    # Nothing was evaluated again: no stamp was written for the cached curves.
    assert not stamp_path(out / "runs" / "scratch_seed0" / "suite_curve.json").exists()


def test_dagger_episodes_per_round_is_a_setting_of_dagger_runs_only_off_its_default(
        bench: ModuleType, tmp_path: Path) -> None:
    """Runs made before the flag existed (the default, 4) keep their stamps; another count is a
    DAgger run of its own settings, and BC+PPO's runs do not depend on it."""
    cache = make_cache(bench, tmp_path, expert_episodes=16)
    run = cache.run("bc_dagger_ppo", 0)
    write_stamp(run, cache.want("bc_dagger_ppo"))
    run.mkdir(parents=True)
    assert "dagger_episodes_per_round" not in read_stamp(stamp_path(run))
    fewer = make_cache(bench, tmp_path, expert_episodes=16, dagger_episodes_per_round=2)
    with pytest.raises(SystemExit, match="dagger_episodes_per_round"):
        fewer.run("bc_dagger_ppo", 0)
    assert fewer.want("bc_ppo") == cache.want("bc_ppo")
