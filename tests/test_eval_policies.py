"""wair-eval --policy: run folders and files in them, unique names, several policies in one call,
and a missing or corrupt policy refused before any episode."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch as th

from wair_gym.cli import evaluate as cli
from wair_gym.cli.evaluate import main
from wair_gym.cli.train import main as train
from wair_gym.controllers.policy import PolicyController
from wair_gym.evaluation.policy_files import PolicySpec, name_policies, resolve_policy
from wair_gym.evaluation.runner import run_episodes

TINY_RUN = [
    "--env", "WairHusky-v1", "--bc-epochs", "0", "--experts", "none", "--seed", "1",
    "--ppo-timesteps", "128", "--ppo-n-envs", "2", "--ppo-n-steps", "64", "--ppo-batch-size", "64",
    "--ppo-n-epochs", "1", "--ppo-net-arch", "16", "16", "--ppo-checkpoint-every-steps", "128",
    "--ppo-eval-every-steps", "0", "--ppo-eval-episodes", "1", "--ppo-reference-controllers",
    "--ppo-progress-every-steps", "0", "--quiet",
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two training runs in folders of the same name: a/run (PPO from scratch, 128 steps) and
    b/run, the same run with its final weights changed."""
    from wair_gym.cli.export import main as export
    from wair_gym.runs.run_folder import FINAL_POLICY, load_policy
    from wair_gym.training.ppo import save_model

    root = tmp_path_factory.mktemp("runs")
    a, b = root / "a" / "run", root / "b" / "run"
    assert train([*TINY_RUN, "--out", str(a)]) == 0
    shutil.copytree(a, b)
    model, _ = load_policy(b)
    with th.no_grad():
        for p in model.policy.action_net.parameters():
            p.add_(0.5)
    save_model(model, b / FINAL_POLICY)
    (b / "final_policy.json").unlink()  # made anew from the changed zip
    assert export([str(b), "--format", "safe", "--trust-pickle"]) == 0
    return a, b


def test_files_in_a_run_folder_resolve_to_the_run_and_kind(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    for name in ("final_policy.zip", "vecnormalize.pkl", "bc_policy.zip", "bc_vecnormalize.pkl",
                 "dagger_policy.zip", "dagger_vecnormalize.pkl", "notes.txt"):
        (run / name).write_bytes(b"")
    stem = "ppo_0000000128_steps"
    for name in (f"{stem}.zip", f"{stem}_vecnormalize.pkl", f"{stem}.json",
                 "ppo_0000000064_steps.zip", "ppo_0000000064_steps_policy.safetensors",
                 "ppo_0000000064_steps_notes.txt"):
        (run / "checkpoints" / name).write_bytes(b"")
    (run / "checkpoints" / "latest.json").write_text(json.dumps(
        {"num_timesteps": 128, "model": f"{stem}.zip", "vecnormalize": f"{stem}_vecnormalize.pkl"}))
    cases = {
        "": "final", "final_policy.zip": "final", "vecnormalize.pkl": "final",
        "bc_policy.zip": "bc", "bc_vecnormalize.pkl": "bc", "dagger_policy.zip": "dagger",
        "dagger_vecnormalize.pkl": "dagger", "checkpoints/latest.json": "latest",
        f"checkpoints/{stem}.zip": "latest", f"checkpoints/{stem}.json": "latest",
        # An earlier checkpoint is named by the steps of its weights.
        "checkpoints/ppo_0000000064_steps.zip": "ckpt_64",
        "checkpoints/ppo_0000000064_steps_policy.safetensors": "ckpt_64",
    }
    for rel, kind in cases.items():
        spec = resolve_policy(str(run / rel) if rel else str(run), "final")
        assert (spec.run_dir, spec.kind) == (str(run.resolve()), kind), rel
    assert resolve_policy(str(run), "bc").kind == "bc"  # a folder takes --policy-kind
    assert resolve_policy(str(run), "ckpt_64").kind == "ckpt_64"
    for bad in ("ckpt_", "ckpt_-1", "checkpoint", "Final"):
        with pytest.raises(ValueError, match=rf"--policy-kind must be one of .* got '{bad}'"):
            resolve_policy(str(run), bad)
    with pytest.raises(ValueError, match="is neither a training run folder nor a policy file"):
        resolve_policy(str(run / "checkpoints" / "ppo_0000000064_steps_notes.txt"), "final")
    with pytest.raises(ValueError, match="is neither a training run folder nor a policy file"):
        resolve_policy(str(run / "notes.txt"), "final")
    with pytest.raises(ValueError, match="does not exist"):
        resolve_policy(str(run / "missing.zip"), "final")


def test_names_are_unique_and_a_policy_named_twice_is_refused() -> None:
    specs = [PolicySpec("x", "/r/a/run", "final"), PolicySpec("y", "/r/b/run", "final"),
             PolicySpec("z", "/r/a/run", "bc"), PolicySpec("w", "/r/solo", "final")]
    assert [s.name for s in name_policies(specs)] == [
        "policy:a/run:final", "policy:b/run:final", "policy:a/run:bc", "policy:solo:final"]
    with pytest.raises(ValueError, match="names the final policy of '/r/a/run' twice"):
        name_policies([PolicySpec("r/a/run", "/r/a/run", "final"),
                       PolicySpec("r/a/run/final_policy.zip", "/r/a/run", "final")])


def test_several_policies_in_one_call_each_under_its_name(
    runs: tuple[Path, Path], tmp_path: Path
) -> None:
    a, b = runs
    out = tmp_path / "out"
    assert main(["--controller", "none", "policy", "--policy", str(a), str(b / "final_policy.zip"),
                 str(a / "checkpoints" / "latest.json"), "--slope-deg", "10", "--episodes", "1",
                 "--seed", "4", "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    names = ["none", "policy:a/run:final", "policy:b/run:final", "policy:a/run:latest"]
    assert set(metrics) == set(names)
    episodes = json.loads((out / "episodes.json").read_text())
    # Each name holds its own policy's episode: the one that policy, loaded on its own, gives.
    for name, (run, kind) in zip(names[1:], [(a, "final"), (b, "final"), (a, "latest")],
                                 strict=True):
        alone = run_episodes(PolicyController(run, which=kind), "WairHusky-v1",
                             {"slope_deg": 10.0, "mu": 0.35}, 1, 4, progress=False)
        assert episodes[name] == alone.episodes, name
    # a's last checkpoint holds its final weights; b's final weights were changed.
    assert episodes["policy:a/run:final"] == episodes["policy:a/run:latest"]
    assert episodes["policy:a/run:final"] != episodes["policy:b/run:final"]
    assert "return" in metrics["policy:b/run:final"]
    md = (out / "metrics.md").read_text()
    assert "| policy:b/run:final |" in md


def test_an_earlier_checkpoint_is_evaluated_with_its_own_weights(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert train([*TINY_RUN, "--ppo-timesteps", "256", "--out", str(run)]) == 0
    first = run / "checkpoints" / "ppo_0000000128_steps_policy.json"
    assert first.is_file() and (run / "checkpoints" / "ppo_0000000256_steps_policy.json").is_file()
    out = tmp_path / "out"
    assert main(["--controller", "policy", "--policy", str(first), str(run),
                 "--policy-kind", "latest", "--slope-deg", "10", "--episodes", "1", "--seed", "4",
                 "--out", str(out), "--quiet"]) == 0
    episodes = json.loads((out / "episodes.json").read_text())
    assert set(episodes) == {"policy:run:ckpt_128", "policy:run:latest"}
    alone = run_episodes(PolicyController(run, which="ckpt_128"), "WairHusky-v1",
                         {"slope_deg": 10.0, "mu": 0.35}, 1, 4, progress=False)
    assert episodes["policy:run:ckpt_128"] == alone.episodes
    # 128 more PPO steps changed the weights, so the two checkpoints act differently.
    assert episodes["policy:run:ckpt_128"] != episodes["policy:run:latest"]
    with pytest.raises(FileNotFoundError, match="has no checkpoint of 192 steps"):
        PolicyController(run, which="ckpt_192")


@pytest.mark.parametrize(
    ("name", "damage", "flags"),
    [
        ("final_policy.json", "missing", []),
        ("final_policy.safetensors", "corrupt", []),
        ("final_policy.zip", "missing", ["--trust-pickle"]),
        ("final_policy.zip", "corrupt", ["--trust-pickle"]),
    ],
)
def test_a_bad_policy_file_is_refused_before_any_episode(
    name: str, damage: str, flags: list[str], runs: tuple[Path, Path], tmp_path: Path,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs[0], run)
    target = run / name
    if damage == "missing":
        target.unlink()
    else:
        target.write_bytes(b"not a policy file")
    monkeypatch.setattr(cli, "run_episodes", lambda *a, **k: pytest.fail("an episode ran"))
    assert main(["--controller", "none", "mpc", "--policy", str(run), *flags,
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert name in err and err.startswith(f"wair-eval: error: --policy {str(run)!r}")
    assert not (tmp_path / "out").exists()


def test_the_same_policy_twice_is_refused(runs: tuple[Path, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    a, _ = runs
    assert main(["--policy", str(a), str(a / "final_policy.zip"), "--out", str(tmp_path)]) == 2
    assert "names the final policy of" in capsys.readouterr().err
