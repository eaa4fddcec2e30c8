"""wair-export: ONNX and TorchScript files that act as the SB3 policy, and the safe artefact of
a run saved before artefacts existed."""

from __future__ import annotations

import ast
import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest
from _policy_run import ENV_ID, ENV_KWARGS, PolicyRun, copy_run
from _scripts import REPO, load_script

from wair_gym.cli.export import main as export_main
from wair_gym.cli.export import run_exported
from wair_gym.controllers.policy import PolicyController
from wair_gym.evaluation.runner import run_episodes
from wair_gym.runs.policy_artefact import load_artefact, weights_path
from wair_gym.runs.run_folder import load_policy, policy_action

EXAMPLE = REPO / "examples" / "run_onnx.py"


@pytest.fixture(scope="module")
def exported(policy_run: PolicyRun, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("exported")
    paths = {"onnx": out / "policy.onnx", "torchscript": out / "policy.pt"}
    for fmt, path in paths.items():
        assert export_main([str(policy_run.run_dir), "--format", fmt, "--out", str(path),
                            "--quiet"]) == 0
    return paths


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_exported_file_acts_as_the_sb3_policy(
    fmt: str, policy_run: PolicyRun, exported: dict[str, Path]
) -> None:
    obs = policy_run.observations
    model, normalizer = load_policy(policy_run.run_dir)
    reference = policy_action(model, normalizer, obs)
    actions = run_exported(exported[fmt], fmt, obs)
    diff = float(np.max(np.abs(actions - reference)))
    print(f"\n{fmt} vs SB3 zip + VecNormalize, {len(obs)} observations: max |diff| {diff:.3g}")
    assert actions.shape == reference.shape and diff <= 1e-5
    assert np.any(np.abs(reference) == 1.0)  # the clip inside the file is met


def test_onnx_file_records_what_it_was_trained_on(
    policy_run: PolicyRun, exported: dict[str, Path]
) -> None:
    import onnx

    model = onnx.load(str(exported["onnx"]))
    meta = {p.key: p.value for p in model.metadata_props}
    artefact = load_artefact(policy_run.run_dir / "final_policy.json")
    assert meta["env_id"] == ENV_ID and meta["config_hash"] == artefact.config_hash
    assert [i.name for i in model.graph.input] == ["obs"]
    assert [o.name for o in model.graph.output] == ["action"]


def test_example_runs_the_onnx_file_with_onnxruntime_only(
    policy_run: PolicyRun, exported: dict[str, Path], monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # The policy part imports nothing of this package; only main() makes the environment.
    tree = ast.parse(EXAMPLE.read_text())
    top_level = {a.name.split(".")[0] for node in tree.body if isinstance(node, ast.Import)
                 for a in node.names}
    top_level |= {node.module.split(".")[0] for node in tree.body
                  if isinstance(node, ast.ImportFrom) and node.module}
    assert top_level == {"__future__", "argparse", "collections", "numpy", "onnxruntime"}
    example = load_script("examples/run_onnx.py")
    act = example.onnx_policy(str(exported["onnx"]))
    artefact = load_artefact(policy_run.run_dir / "final_policy.json")
    obs = policy_run.observations
    assert np.max(np.abs(act(obs) - artefact.deterministic_action(obs))) <= 1e-5
    assert act(obs[0]).shape == (3,)

    monkeypatch.setattr(sys, "argv", [str(EXAMPLE), str(exported["onnx"]), "--episodes", "1",
                                      "--seed", "5", "--slope-deg", "20", "--mu", "0.5"])
    runpy.run_path(str(EXAMPLE), run_name="__main__")
    line = capsys.readouterr().out.strip().splitlines()[-1]
    example_return = float(line.split("return ")[1].split(",")[0])
    safe = run_episodes(PolicyController(policy_run.run_dir), ENV_ID, ENV_KWARGS, 1, seed=5,
                        progress=False)
    # The same episode: actions equal to float32 rounding, returns to far below a step's reward.
    assert example_return == pytest.approx(safe.episodes[0]["return"], rel=1e-4)


def test_old_run_gets_its_artefact_only_with_trust(policy_run: PolicyRun, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    run = copy_run(policy_run, tmp_path / "old")
    original = policy_run.run_dir / "final_policy.json"
    (run / "final_policy.json").unlink()
    weights_path(run / "final_policy.json").unlink()

    assert export_main([str(run), "--format", "safe"]) == 2
    assert "--trust-pickle" in capsys.readouterr().err
    assert export_main([str(run), "--format", "onnx", "--out", str(tmp_path / "p.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(run / "final_policy.json") in err
    assert not (tmp_path / "p.onnx").exists()

    assert export_main([str(run), "--format", "safe", "--trust-pickle"]) == 0
    converted = load_artefact(run / "final_policy.json", env_id=ENV_ID)
    reference = load_artefact(original)
    assert converted.spec() == reference.spec()
    assert weights_path(run / "final_policy.json").read_bytes() == weights_path(original).read_bytes()
    spec = json.loads((run / "final_policy.json").read_text())
    # The same artefact, and the settings it was exported with (what a rerun recognises).
    assert spec.pop("wair_export")["policy_kind"] == "final"
    assert spec == json.loads(original.read_text())


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--format", "onnx"], "--format onnx needs --out FILE"),
     (["--format", "tflite", "--out", "x"], "--format must be one of"),
     (["--policy-kind", "best", "--out", "x"], "--policy-kind must be one of")],
)
def test_bad_flags_exit_2(argv: list[str], message: str, policy_run: PolicyRun,
                          capsys: pytest.CaptureFixture[str]) -> None:
    assert export_main([str(policy_run.run_dir), *argv]) == 2
    assert message in capsys.readouterr().err


def test_console_script_is_declared() -> None:
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "wair-export"]
    assert ep.value == "wair_gym.cli.export:main"
