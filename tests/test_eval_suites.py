"""wair-eval suites: the built-in ones, YAML files and their validation, through the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from wair_gym.cli.evaluate import build_parser, config_from_args, main
from wair_gym.envs.randomization import ROBUST
from wair_gym.evaluation.suites import SUITES, Scenario, load_suite


def _config(*argv: str):  # type: ignore[no-untyped-def]
    return config_from_args(build_parser().parse_args(list(argv)))


def test_builtin_suites_are_the_named_settings() -> None:
    (headline,) = SUITES["headline"].scenarios
    assert (headline.slope_deg, headline.mu, headline.task) == (30.0, 0.35, "nominal")
    assert "domain_randomization" not in headline.env_kwargs_resolved()
    (robust,) = SUITES["robust"].scenarios
    assert robust.episodes >= 50
    assert robust.env_kwargs_resolved()["domain_randomization"] == ROBUST.as_dict()
    # A caption says what the task draws, not the commanded slope it replaces.
    assert robust.describe() == ("0-35 deg drawn per episode, mu 0.35 planned, robust task, "
                                 "ground mu 0.25-0.45 drawn per episode")
    assert Scenario(ground_mu=0.3).describe() == "30 deg, mu 0.35 planned, nominal task, ground mu 0.3"
    grid = {(s.slope_deg, s.mu) for s in SUITES["sweep"].scenarios}
    assert grid == {(a, m) for a in (0.0, 10.0, 20.0, 30.0, 35.0) for m in (0.25, 0.35, 0.5)}
    assert len(SUITES["sweep"].scenarios) == 15
    # Every scenario of the sweep is the plain ramp: its mu is the ground's too.
    for s in SUITES["sweep"].scenarios:
        assert s.env_kwargs_resolved() == {"slope_deg": s.slope_deg, "mu": s.mu}


def test_the_turned_suite_is_the_headline_ramp_turned_and_needs_a_3d_env(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    turned = SUITES["turned"].scenarios
    assert [s.env_kwargs_resolved() for s in turned] == [
        {"slope_deg": 30.0, "mu": 0.35, "ramp_yaw_deg": y} for y in (15.0, 20.0, 30.0)
    ]
    assert main(["--suite", "turned", "--controller", "none", "--out", str(tmp_path / "o")]) == 2
    assert "ramp_yaw_deg must be 0 with body_mode 'sagittal'" in capsys.readouterr().err


def test_episodes_and_seed_flags_set_every_scenario_of_a_suite() -> None:
    cfg = _config("--suite", "sweep", "--episodes", "2", "--seed", "7")
    assert {(s.episodes, s.seed) for s in cfg.suite.scenarios} == {(2, 7)}
    assert _config("--suite", "robust").suite.scenarios[0].episodes == 50


def test_a_yaml_suite_loads_with_defaults_under_each_scenario(tmp_path: Path) -> None:
    path = tmp_path / "mine.yaml"
    path.write_text(
        "name: mine\ndescription: two ramps\ndefaults: {episodes: 3, seed: 11}\n"
        "scenarios:\n"
        "  - {name: gentle, slope_deg: 10, mu: 0.5}\n"
        "  - {name: slippery, ground_mu: 0.28, episodes: 4, env_kwargs: {frame_skip: 10}}\n"
    )
    suite = load_suite(str(path))
    assert suite.name == "mine" and suite.description == "two ramps"
    assert suite.scenarios == (
        Scenario(name="gentle", slope_deg=10.0, mu=0.5, episodes=3, seed=11),
        Scenario(name="slippery", ground_mu=0.28, episodes=4, seed=11,
                 env_kwargs={"frame_skip": 10}),
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("scenarios:\n  - {slop_deg: 10}\n", "scenarios[0] has unknown key 'slop_deg'"),
        ("scenarios:\n  - {slope_deg: 95}\n", "scenarios[0].slope_deg must be in [0, 80], got 95"),
        ("scenarios:\n  - {}\n  - {episodes: 0}\n",
         "scenarios[1].episodes must be an integer in [1, 100000], got 0"),
        ("scenarios:\n  - {seed: -3}\n", "scenarios[0].seed must be an integer in [0, "),
        ("scenarios:\n  - {task: windy}\n", "scenarios[0].task must be one of 'nominal', 'robust'"),
        ("scenarios:\n  - {episodes: true}\n", "scenarios[0].episodes must be an integer, got True"),
        ("scenario:\n  - {}\n", "has unknown key 'scenario'"),
        ("scenarios: []\n", "scenarios must be a non-empty list"),
        ("scenarios:\n  - {name: a}\n  - {name: a}\n", "names scenario 'a' twice"),
        ("scenarios:\n  - {name: ../up}\n", "scenarios[0].name must be a name of letters"),
        ("defaults: {mu: 0}\nscenarios:\n  - {}\n", "defaults.mu must be in (0, 2]"),
        ("scenarios:\n  - {env_kwargs: {gravity: 3}}\n",
         "scenario 'scenario0'.env_kwargs has unknown key 'gravity'"),
        ("scenarios:\n  - {env_kwargs: {domain_randomization: {friction: [0.2, 0.3]}}}\n",
         "domain_randomization has unknown keys ['friction']"),
        ("scenarios: [\n", "is not readable YAML"),
    ],
)
def test_bad_suite_files_exit_2_naming_the_key(
    text: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["--suite", str(path), "--controller", "none", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "metrics.json").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--suite", "headlines"], "--suite must be one of headline, robust, comparison, comparison3d, robust3d, sweep, turned or a .yaml file"),
        (["--suite", "missing.yaml"], "--suite file 'missing.yaml' does not exist"),
        (["--suite", "headline", "--slope-deg", "20"], "--slope-deg cannot be combined with --suite"),
        (["--seed", "-1"], "--seed must be an integer in [0, 2147483647], got -1"),
        (["--suite", "robust", "--seed", "-1"], "--seed must be an integer in [0, "),
        (["--controller", "mpc", "mpc"], "--controller names 'mpc' twice"),
    ],
)
def test_bad_suite_flags_exit_2(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_a_seed_that_is_no_integer_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--seed", "1.5", "--out", str(tmp_path)]) == 2
    assert "argument --seed: invalid int value: '1.5'" in capsys.readouterr().err


def test_every_flag_has_help_with_its_default(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    for action in parser._actions:
        if action.dest == "help":
            continue
        assert action.help and "(default: " in action.help, action.option_strings
        assert "``" not in action.help and ":data:" not in action.help, action.option_strings
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "--suite" in text and "(default: 30.0)" in text and "(default: false)" in text
