"""The policy zoo (policies/<name>/): every entry is complete and small, its policy loads by name
and acts in its environment, wair-eval runs it as a --policy folder, its shipped numbers are
those the policy gives, and policies/add_entry.py writes an entry from a pipeline's folder."""

from __future__ import annotations

import importlib.util
import json
import math
import re
import shutil
from dataclasses import asdict
from pathlib import Path
from types import ModuleType

import gymnasium as gym
import numpy as np
import pytest

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.runs import zoo
from wair_gym.runs.policy_artefact import load_artefact

REPO = Path(__file__).resolve().parents[1]
ENTRY = "robust-2d"
MAX_ENTRY_BYTES = 100_000
"""An entry stays at tens of kB."""


def test_the_zoo_is_the_clones_policies_folder_and_lists_robust_2d() -> None:
    assert zoo.zoo_root() == REPO / "policies"
    assert ENTRY in zoo.available()
    assert zoo.entry_dir(ENTRY) == REPO / "policies" / ENTRY


def test_the_entry_file_names_are_a_run_folders_final_policy() -> None:
    from wair_gym.runs.policy_artefact import weights_path
    from wair_gym.runs.run_folder import FINAL_POLICY, artefact_path

    assert artefact_path(FINAL_POLICY).name == zoo.POLICY_FILE
    assert weights_path(zoo.POLICY_FILE).name == zoo.WEIGHTS_FILE


@pytest.mark.parametrize("name", zoo.available())
def test_every_entry_is_complete_small_and_names_one_registered_env(name: str) -> None:
    folder = zoo.entry_dir(name)
    for f in zoo.ENTRY_FILES:
        assert (folder / f).is_file(), (name, f)
    assert sum((folder / f).stat().st_size for f in zoo.ENTRY_FILES) < MAX_ENTRY_BYTES
    artefact = load_artefact(folder / zoo.POLICY_FILE)  # every field and the weights' hash
    assert artefact.env_id in gym.registry
    card, evaluation = zoo.card(name), zoo.evaluation(name)
    assert card["name"] == name and card["env_id"] == artefact.env_id
    assert re.fullmatch(r"wair-\w+ .*--out DIR.*", card["command"]), card["command"]
    assert isinstance(card["seed"], int) and re.fullmatch(r"[0-9a-f]{40}", card["commit"])
    assert evaluation["env_id"] == artefact.env_id
    policy = evaluation["policy"]
    scenarios = [s["name"] for s in evaluation["suite"]["scenarios"]]
    assert scenarios and sorted(evaluation["metrics"]) == sorted(scenarios)
    for rows in evaluation["metrics"].values():
        assert policy in rows and set(evaluation["baselines"]) <= set(rows)
        for summary in rows.values():
            assert 0.0 <= summary["success_rate"]["mean"] <= 1.0
            assert math.isfinite(summary["thrust_energy"]["mean"])
    # No machine's paths in what is committed.
    for f in (zoo.POLICY_FILE, zoo.CARD_FILE, zoo.EVALUATION_FILE, zoo.README_FILE):
        text = (folder / f).read_text()
        assert not re.search(r"/tmp/|/work/|/home/|/Users/|[A-Z]:\\", text), (name, f)


def test_a_zoo_policy_loads_by_name_and_acts_in_its_env() -> None:
    policy = zoo.load(ENTRY)
    env = gym.make(policy.env_id, **policy.env_kwargs)
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(3):
            action = policy.env_action(obs)
            assert action.shape == env.action_space.shape
            assert np.all(np.isfinite(action)) and env.action_space.contains(action)
            obs, *_ = env.step(action)
    finally:
        env.close()


def test_a_wrong_name_is_one_line_naming_it_and_the_entries() -> None:
    for call in (zoo.load, zoo.entry_dir, zoo.card, zoo.evaluation):
        with pytest.raises(ValueError) as info:
            call("robust-3d-nope")
        text = str(info.value)
        assert "\n" not in text and "'robust-3d-nope'" in text and ENTRY in text


def test_another_root_and_a_package_outside_a_clone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "not-an-entry").mkdir()
    shutil.copytree(zoo.entry_dir(ENTRY), tmp_path / "copy")
    assert zoo.available(tmp_path) == ("copy",)
    assert zoo.load("copy", root=tmp_path).env_id == zoo.load(ENTRY).env_id
    # A non-editable install: the package's parent folder is site-packages, no clone.
    monkeypatch.setattr(zoo, "_CLONE", tmp_path / "site-packages")
    with pytest.raises(FileNotFoundError, match="non-editable install does not ship it") as info:
        zoo.available()
    assert "\n" not in str(info.value)


def test_wair_eval_runs_a_zoo_entry_as_its_policy_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from wair_gym.cli.evaluate import main

    monkeypatch.chdir(REPO)  # the command as the docs give it, from the top of the clone
    out = tmp_path / "eval"
    assert (
        main(
            [
                "--env",
                zoo.load(ENTRY).env_id,
                "--controller",
                "policy",
                "--policy",
                f"policies/{ENTRY}",
                "--episodes",
                "1",
                "--workers",
                "1",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics) == [f"policy:{ENTRY}:final"]
    # A folder without a policy: one line saying so.
    (tmp_path / "empty").mkdir()
    assert (
        main(
            [
                "--controller",
                "policy",
                "--policy",
                str(tmp_path / "empty"),
                "--quiet",
                "--out",
                str(tmp_path / "eval2"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "holds no final policy" in err
    assert "final_policy.json" in err and not (tmp_path / "eval2").exists()


def test_the_shipped_numbers_are_those_the_policy_gives() -> None:
    """One scenario of the evaluation rerun on the zoo's copy: the same summary."""
    from wair_gym.controllers.policy import PolicyController
    from wair_gym.evaluation.runner import run_episodes
    from wair_gym.evaluation.suites import Scenario

    evaluation = zoo.evaluation(ENTRY)
    spec = next(s for s in evaluation["suite"]["scenarios"] if s["name"] == "headline")
    scenario = Scenario(**spec)
    controller = PolicyController(zoo.entry_dir(ENTRY), env_id=evaluation["env_id"])
    result = run_episodes(
        controller,
        evaluation["env_id"],
        scenario.env_kwargs_resolved(),
        scenario.episodes,
        scenario.seed,
        progress=False,
    )
    shipped = evaluation["metrics"]["headline"][evaluation["policy"]]
    assert set(result.summary) == set(shipped)
    for metric, stats in shipped.items():
        for stat, value in stats.items():
            assert result.summary[metric][stat] == pytest.approx(value, rel=1e-6, abs=1e-9), (
                metric,
                stat,
            )


def _add_entry() -> ModuleType:
    spec = importlib.util.spec_from_file_location("add_entry", REPO / "policies" / "add_entry.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_add_entry_writes_the_entry_from_a_pipeline_folder(tmp_path: Path) -> None:
    """A pipeline folder made of the shipped entry's files gives that entry back."""
    from wair_gym.cli import pipeline

    shipped, card = zoo.evaluation(ENTRY), zoo.card(ENTRY)
    run = tmp_path / "pipeline"
    shutil.copytree(
        zoo.entry_dir(ENTRY),
        run / "train",
        ignore=shutil.ignore_patterns("card.json", "evaluation.json", "README.md"),
    )
    scenarios = [s["name"] for s in shipped["suite"]["scenarios"]]
    policy = {
        "given": "x",
        "kind": "final",
        "name": shipped["policy"],
        "run_dir": str(run / "train"),
    }
    for folder, controllers, policies in (
        ("baselines", shipped["baselines"], []),
        ("policies", ["policy"], [policy]),
    ):
        names = controllers if folder == "baselines" else [shipped["policy"]]
        (run / "eval" / folder).mkdir(parents=True)
        (run / "eval" / folder / "config.json").write_text(
            json.dumps(
                {
                    "env_id": shipped["env_id"],
                    "controllers": controllers,
                    "policies": policies,
                    "suite": shipped["suite"],
                }
            )
        )
        (run / "eval" / folder / "metrics.json").write_text(
            json.dumps({s: {c: shipped["metrics"][s][c] for c in names} for s in scenarios})
        )
    command = card["command"]
    args = pipeline.build_parser().parse_args(command.split()[1:])
    (run / "pipeline_config.json").write_text(json.dumps(asdict(pipeline.FLAGS.build(args))))
    (run / "stages.json").write_text(
        json.dumps(
            {
                "train": {
                    "started": card["trained"]["started"],
                    "finished": card["trained"]["finished"],
                }
            }
        )
    )
    tool = _add_entry()
    argv = [
        ENTRY,
        "--pipeline",
        str(run),
        "--command",
        command,
        "--commit",
        card["commit"],
        "--description",
        card["description"],
        "--root",
        str(tmp_path / "zoo"),
    ]
    assert tool.main(argv) == 0
    assert zoo.evaluation(ENTRY, root=tmp_path / "zoo") == shipped
    made = zoo.card(ENTRY, root=tmp_path / "zoo")
    assert {k: v for k, v in made.items() if k != "trained"} == {
        k: v for k, v in card.items() if k != "trained"
    }
    assert tool.main(argv) == 2  # an existing entry is kept unless --overwrite
    wrong = [
        a if a != command else command.replace("--out DIR", "--out DIR --seed 3") for a in argv
    ]
    assert tool.main([*wrong, "--overwrite"]) == 2  # a command the run did not run


def test_the_manuals_zoo_example_runs_as_written() -> None:
    page = (REPO / "docs" / "policies.md").read_text()
    (block,) = re.findall(r"^```python\n(.*?)^```$", page, flags=re.S | re.M)
    exec(compile(block, "policies.md", "exec"), {"__name__": "__docs__"})


def test_the_manuals_zoo_section_lists_every_entry() -> None:
    import sys

    sys.path.insert(0, str(REPO / "docs" / "_ext"))
    import wair_pages

    text = wair_pages.zoo_entries()
    for name in zoo.available():
        assert f"### {name}" in text and zoo.card(name)["command"] in text
