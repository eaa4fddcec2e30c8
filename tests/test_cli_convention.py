"""One command-line convention for every wair-* command, checked through the real entry points:
--help lists every config field's flag with a description and a default, bad input is refused
with exit status 2 and one line naming the value before any work starts, an output folder is
locked, and the pipeline's stage command lines parse back to the stages' configs."""

from __future__ import annotations

import argparse
import ast
import contextlib
import json
import re
import shlex
import subprocess
import sys
import textwrap
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from wair_gym.cli import collocate as collocation_cli
from wair_gym.cli import evaluate as eval_cli
from wair_gym.cli import experts as generate
from wair_gym.cli import export, pipeline
from wair_gym.cli import feasibility as feasibility_cli
from wair_gym.cli import sweep as sweep_cli
from wair_gym.cli import train as train_cli
from wair_gym.cli.flags import Flags, argv_tokens, command_summary, parser_flags
from wair_gym.collocation.config import CollocationConfig
from wair_gym.evaluation.suites import Scenario
from wair_gym.experts.generate import ExpertGenConfig
from wair_gym.training.config import BCConfig, PPOConfig, TrainConfig


@dataclass(frozen=True)
class Command:
    """One entry point: its main, its parser and the config flags it is derived from."""

    name: str
    main: Callable[[list[str]], int]
    parser: Callable[[], argparse.ArgumentParser]
    flags: tuple[Flags, ...]
    work: tuple[Any, str]
    """(module, attribute) of the function that starts the work; replaced by a failure."""
    base: tuple[str, ...] = ()
    """Arguments every run of the command needs (a subcommand, a dataset)."""


COMMANDS: dict[str, Command] = {
    c.name: c for c in (
        Command("wair-collocate", collocation_cli.main, collocation_cli.build_parser,
                (collocation_cli.FLAGS,), (collocation_cli, "solve_collocation")),
        Command("wair-experts", generate.main, generate.build_parser, (generate.FLAGS,),
                (generate, "generate")),
        Command("wair-train", train_cli.main, train_cli.build_parser,
                tuple(train_cli.FLAGS.values()), (train_cli, "_train_and_report"),
                ("--bc-epochs", "0")),
        Command("wair-eval", eval_cli.main, eval_cli.build_parser,
                tuple(eval_cli.FLAGS.values()), (eval_cli, "evaluate")),
        Command("wair-feasibility", feasibility_cli.main, feasibility_cli.build_parser,
                (feasibility_cli.FLAGS,), (feasibility_cli, "run_map")),
        Command("wair-pipeline", pipeline.main, pipeline.build_parser, (pipeline.FLAGS,),
                (pipeline, "run")),
        Command("wair-export", export.main, export.build_parser, (export.FLAGS,),
                (export, "export"), (".", "--format", "torchscript")),
        Command("wair-sweep", sweep_cli.main, sweep_cli.build_parser, (),
                (sweep_cli, "run_jobs"), ("eval",)),
    )
}


def _exit_code(main: Callable[[list[str]], int], argv: list[str]) -> int:
    try:
        return int(main(argv) or 0)
    except SystemExit as exc:
        return int(exc.code or 0)


def _parsers(command: Command) -> list[argparse.ArgumentParser]:
    """The command's parser, or for one with subcommands (wair-sweep) each subcommand's."""
    parser = command.parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return list(subs[0].choices.values()) if subs else [parser]


@pytest.mark.parametrize("name", COMMANDS)
def test_help_lists_every_field_flag_with_a_description_and_a_default(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    command = COMMANDS[name]
    for parser in _parsers(command):
        sub = [parser.prog.split()[-1]] if parser.prog != name else []
        assert _exit_code(command.main, [*sub, "--help"]) == 0
        text = capsys.readouterr().out
        assert "`" not in text  # no reST or Markdown markup in help
        # Every field of the command's configs is a flag, under each of its spellings.
        for flags in command.flags:
            for f in flags.fields():
                for spelling in flags.spellings(f.name):
                    assert f" {spelling} " in f" {text} ".replace("\n", " ") or (
                        f" {spelling}," in text), (name, spelling)
        # Every flag of the parser (fields and the command's own) has a description and default.
        flat = text
        for action in parser_flags(parser):
            help_text = " ".join((action.help or "").replace("%%", "%").split())
            assert help_text, (name, action.option_strings)
            assert "(default: " in help_text or "(required)" in help_text, (
                name, action.option_strings, help_text)
            # ... and it is what --help prints (compared without the line breaks of wrapping)
            assert "".join(help_text.split())[:40] in "".join(flat.split())


def test_defaults_chain_from_the_experts_to_the_training() -> None:
    """The dataset wair-experts writes by default is the one wair-train reads by default."""
    written = generate.config_from_args(generate.build_parser().parse_args([])).out
    read = train_cli.config_from_args(train_cli.build_parser().parse_args([])).experts_path
    assert read == str(Path(written).resolve())
    assert pipeline.PipelineConfig().out != written  # the pipeline keeps its own copy under DIR


# --- bad input --------------------------------------------------------------------------------

SEED = {"wair-experts": ["--seed", "-1"], "wair-train": ["--seed", "-1"],
        "wair-eval": ["--seed", "-1"], "wair-feasibility": ["--seed", "-1"],
        "wair-pipeline": ["--seed", "-1"], "wair-sweep": ["--seeds", "0", "-1"]}
ENV_KWARGS = {n: ["--env-kwargs", "{frame_skip: 2"] for n in
              ("wair-experts", "wair-train", "wair-eval", "wair-feasibility", "wair-pipeline",
               "wair-sweep")}
ENV_KWARGS_NOT_AN_OBJECT = {n: ["--env-kwargs", "[2]"] for n in ENV_KWARGS}
ENV_ID = {n: ["--env", "NoSuchRobot-v9"] for n in
          ("wair-experts", "wair-train", "wair-eval", "wair-feasibility", "wair-pipeline",
           "wair-sweep")}
SLOPE = {"wair-collocate": ["--slope-deg", "95"], "wair-experts": ["--slope-deg-range", "0", "95"],
         "wair-eval": ["--slope-deg", "95"], "wair-feasibility": ["--slope-max-deg", "95"],
         "wair-pipeline": ["--slope-deg", "95"], "wair-sweep": ["--slope-deg", "95"]}
MU = {"wair-collocate": ["--mu", "2.5"], "wair-experts": ["--mu-range", "0.3", "2.5"],
      "wair-eval": ["--mu", "2.5"], "wair-feasibility": ["--mu-max", "2.5"],
      "wair-pipeline": ["--mu", "2.5"], "wair-sweep": ["--mu", "2.5"]}
CASES: list[tuple[str, list[str], str]] = [
    *((n, a, "--seed") for n, a in SEED.items()),
    *((n, a, "--env-kwargs must be a JSON object") for n, a in ENV_KWARGS.items()),
    *((n, a, "--env-kwargs must be a mapping") for n, a in ENV_KWARGS_NOT_AN_OBJECT.items()),
    *((n, a, "NoSuchRobot-v9") for n, a in ENV_ID.items()),
    *((n, a, "95") for n, a in SLOPE.items()),
    *((n, a, "2.5") for n, a in MU.items()),
]


@contextlib.contextmanager
def _no_work(command: Command, monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    module, attribute = command.work

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError(f"{command.name} started work")

    monkeypatch.setattr(module, attribute, refuse)
    yield


FILE_OUT = ("wair-experts", "wair-export")
"""Commands whose --out is a file, not a folder."""


def _out_args(name: str, out: Path) -> list[str]:
    return ["--out", str(out / "d.npz") if name in FILE_OUT else str(out)]


@pytest.mark.parametrize(("name", "argv", "names"), CASES)
def test_bad_values_exit_2_with_one_line_naming_them_before_work(
    name: str, argv: list[str], names: str, tmp_path: Path,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    command = COMMANDS[name]
    out = tmp_path / "out"
    with _no_work(command, monkeypatch):
        code = _exit_code(command.main, [*command.base, *argv, *_out_args(name, out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert names in err and len(err.splitlines()) == 1, err
    assert not out.exists()


OUT_COMMANDS = ("wair-collocate", "wair-experts", "wair-train", "wair-eval", "wair-feasibility",
                "wair-pipeline", "wair-sweep", "wair-export")


def _cheap(name: str) -> list[str]:
    """Valid arguments besides --out (the work is replaced anyway)."""
    return {"wair-eval": ["--controller", "none", "--episodes", "1"]}.get(name, [])


@pytest.mark.parametrize("name", OUT_COMMANDS)
@pytest.mark.parametrize("kind", ["a file", "unwritable"])
def test_an_out_that_cannot_take_results_is_one_line_before_work(
    name: str, kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    command = COMMANDS[name]
    if kind == "a file":
        # A file where a folder must be, and for a dataset a folder where the file must be.
        taken = tmp_path / "taken.npz"
        if name in FILE_OUT:
            taken.mkdir()
        else:
            taken.write_text("x")
        argv = ["--out", str(taken)]
        expected = "is a folder, not a file" if name in FILE_OUT else "is a file"
    else:
        # Not even root can create a folder in /proc.
        out = Path("/proc/wair-no-such-dir/out")
        argv = _out_args(name, out)
        expected = "cannot be created"
    with _no_work(command, monkeypatch):
        code = _exit_code(command.main, [*command.base, *_cheap(name), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert expected in err and len(err.splitlines()) == 1, err


HOLDER = textwrap.dedent("""
    import sys
    from wair_gym.runs.output_dir import OutputDir, OutputFile
    path, kind = sys.argv[1], sys.argv[2]
    with (OutputFile if kind == "file" else OutputDir)(path):
        print("locked", flush=True)
        sys.stdin.read()
""")


@pytest.mark.parametrize("name", OUT_COMMANDS)
def test_a_second_process_on_the_same_out_is_refused(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    command = COMMANDS[name]
    out = tmp_path / ("d.npz" if name in FILE_OUT else "out")
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(out), "file" if name in FILE_OUT else "dir"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        with _no_work(command, monkeypatch):
            code = _exit_code(command.main, [*command.base, *_cheap(name), "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert code == 2
        assert f"in use by another process (pid {holder.pid})" in err
        assert len(err.splitlines()) == 1
    finally:
        holder.communicate("", timeout=60)
    assert holder.returncode == 0


# --- nothing of anyone else's replaced, nothing left behind -----------------------------------


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every file (with its bytes) and folder under ``root``, hidden ones included."""
    return {str(p.relative_to(root)): p.read_bytes() if p.is_file() else None
            for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("name", OUT_COMMANDS)
def test_an_out_holding_what_the_command_did_not_write_is_refused_and_left_as_it_was(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """An existing file, or a folder of someone else's files: refused before work with one line
    naming --overwrite, and nothing there changed (no lock, no staging, no config left)."""
    command = COMMANDS[name]
    if name in FILE_OUT:
        out = tmp_path / "d.npz"
        out.write_bytes(b"someone else's file")
    else:
        out = tmp_path / "out"
        out.mkdir()
        (out / "notes.txt").write_text("someone else's notes")
    before = _tree(tmp_path)
    with _no_work(command, monkeypatch):
        code = _exit_code(command.main, [*command.base, *_cheap(name), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert "--overwrite" in err and len(err.splitlines()) == 1, err
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("name", OUT_COMMANDS)
def test_a_bad_value_leaves_an_existing_out_as_it_was(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A refused command changes nothing that was there (the bad-value test above checks that
    it creates nothing where nothing was)."""
    command = COMMANDS[name]
    bad = {"wair-collocate": ["--slope-deg", "95"], "wair-experts": ["--seed", "-1"],
           "wair-train": ["--seed", "-1"], "wair-eval": ["--seed", "-1"],
           "wair-feasibility": ["--seed", "-1"], "wair-pipeline": ["--seed", "-1"],
           "wair-sweep": ["--seeds", "-1"], "wair-export": ["--policy-kind", "best"]}[name]
    out = tmp_path / ("d.npz" if name in FILE_OUT else "out")
    if name in FILE_OUT:
        out.write_bytes(b"kept")
    else:
        out.mkdir()
        (out / "kept.txt").write_text("kept")
    before = _tree(tmp_path)
    with _no_work(command, monkeypatch):
        code = _exit_code(command.main, [*command.base, *bad, "--out", str(out)])
    assert code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
    assert _tree(tmp_path) == before


RUN_READERS: dict[str, list[str]] = {
    "wair-eval": ["--controller", "policy", "--policy", "RUN", "--policy-kind", "latest",
                  "--episodes", "1", "--out", "OUT"],
    "wair-export": ["RUN", "--policy-kind", "latest", "--format", "torchscript", "--out",
                    "OUT/p.pt"],
    "wair-feasibility": ["--controller", "policy", "--policy", "RUN", "--policy-kind", "latest",
                         "--out", "OUT"],
    "wair-sweep": ["eval", "--controller", "policy", "--policy", "RUN", "--policy-kind",
                   "latest", "--out", "OUT"],
    "wair-train": ["--out", "RUN", "--resume", "--ppo-timesteps", "512"],
}
"""The commands that read a training run, each reading its latest checkpoint."""


# A resumed wair-train reads the checkpoint's zip and pickle, not its artefact: no artefact case.
DAMAGES = [(name, damage) for name in RUN_READERS for damage in ("tampered manifest", "corrupt artefact")
           if (name, damage) != ("wair-train", "corrupt artefact")]


@pytest.mark.parametrize(("name", "damage"), DAMAGES)
def test_a_run_with_a_tampered_manifest_or_a_corrupt_artefact_is_refused_in_one_line(
    name: str, damage: str, policy_run: Any, tmp_path: Path,
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    from _policy_run import copy_run

    run = copy_run(policy_run, tmp_path / "runs" / "run")
    copy_run(policy_run, tmp_path / "runs" / "other")
    latest = run / "checkpoints" / "latest.json"
    manifest = json.loads(latest.read_text())
    if damage == "tampered manifest":
        manifest["model"] = "../../other/final_policy.zip"
        latest.write_text(json.dumps(manifest))
        expected = "must be a bare file name"
    else:
        weights = (run / "checkpoints" / manifest["model"]).with_suffix("")
        Path(f"{weights}_policy.safetensors").write_bytes(b"not a safetensors file")
        expected = "_policy.safetensors"
    out = tmp_path / "out"
    argv = [str(run) if a == "RUN" else a.replace("OUT", str(out)) for a in RUN_READERS[name]]
    before = _tree(run)
    with _no_work(COMMANDS[name], monkeypatch):
        code = _exit_code(COMMANDS[name].main, argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert expected in err and len(err.splitlines()) == 1, err
    assert not out.exists() and _tree(run) == before


# --- the pipeline's stages --------------------------------------------------------------------


def test_the_pipeline_stage_command_lines_parse_back_to_the_stage_configs(tmp_path: Path) -> None:
    cfg = pipeline.PipelineConfig(
        out=str(tmp_path / "p"), preset="headline", slope_deg=20.0, mu=0.5, expert_episodes=3,
        bc_epochs=7, ppo_timesteps=4096, eval_episodes=2, seed=3, env_kwargs={"frame_skip": 20},
    )
    stages = {s.name: s for s in pipeline.plan(cfg)}

    def parsed(module: Any, stage: str, plan: dict[str, Any] = stages) -> argparse.Namespace:
        parser: argparse.ArgumentParser = module.build_parser()
        return parser.parse_args(plan[stage].argv())

    coll = collocation_cli.config_from_args(parsed(collocation_cli, "collocation"))
    assert coll == CollocationConfig(slope_deg=20.0, mu=0.5, print_level=5)

    experts = generate.config_from_args(parsed(generate, "experts"))
    assert experts == ExpertGenConfig(out=str(tmp_path / "p" / "experts.npz"), episodes=3,
                                      seed=3, env_kwargs={"frame_skip": 20}, workers=0)

    train = train_cli.config_from_args(parsed(train_cli, "train"))
    assert train == TrainConfig(
        env_kwargs={"frame_skip": 20}, experts_path=str(tmp_path / "p" / "experts.npz"),
        out_dir=str(tmp_path / "p" / "train"), seed=3,
        bc=BCConfig(epochs=7, eval_episodes=5),
        ppo=PPOConfig(total_timesteps=4096, eval_episodes=5,
                      eval_every_steps=pipeline.QUICK_EVAL_EVERY_STEPS),
    )

    for name, controllers in (("baselines", ("none", "collocation", "mpc")),
                              ("policies", ("policy",))):
        args = parsed(eval_cli, name)
        scenario = Scenario(**eval_cli.FLAGS["scenario"].given(args))
        assert scenario == Scenario(slope_deg=20.0, mu=0.5, episodes=2,
                                    seed=3 + pipeline.EVAL_SEED_OFFSET,
                                    env_kwargs={"frame_skip": 20})
        run = eval_cli.FLAGS[""].values(args)
        assert run["controllers"] == controllers and run["workers"] == 0
        assert run["out"] == str(tmp_path / "p" / "eval" / name)
    assert parsed(eval_cli, "policies").policy == [
        str(tmp_path / "p" / "train" / "bc_policy.json"),
        str(tmp_path / "p" / "train" / "final_policy.json"),
    ]
    # The robust preset: the robust task, DAgger, keep_best by success, the comparison suite.
    robust = {s.name: s for s in pipeline.plan(pipeline.PipelineConfig(out=str(tmp_path / "r")))}
    train = train_cli.config_from_args(parsed(train_cli, "train", robust))
    assert train.env_kwargs == pipeline.ROBUST_ENV_KWARGS and train.dagger.rounds == 2
    assert train.ppo.keep_best_by == "success" and train.ppo.reference_controllers == ()
    assert parsed(eval_cli, "baselines", robust).suite == "comparison"


def test_default_stage_settings_are_those_of_earlier_releases() -> None:
    """The settings (and so the hashes that let a rerun skip a stage) of ``--preset headline``,
    the earlier releases' default, are keyed by the stages' flags as before: a folder made by an
    earlier release keeps its experts and training. Its evaluation is two stages now (the
    baselines apart from the policies), so such a folder redoes it once."""
    stages = {s.name: s for s in pipeline.plan(pipeline.PipelineConfig(preset="headline"))}
    assert dict(stages["experts"].args) == {"env": "WairHusky-v1", "episodes": 16, "seed": 0}
    assert dict(stages["train"].args) == {
        "env": "WairHusky-v1", "seed": 0, "bc_epochs": 50, "ppo_timesteps": 20480,
        "bc_eval_episodes": 5, "ppo_eval_episodes": 5, "ppo_eval_every_steps": 10_000}
    assert dict(stages["baselines"].args) == {
        "env": "WairHusky-v1", "controller": ("none", "collocation", "mpc"),
        "slope_deg": 30.0, "mu": 0.35, "episodes": 5, "seed": 10_000}


@pytest.mark.parametrize("value", [True, False, None, 0.1 + 0.2, 3, "x", (1.5, 2.0), {"a": [1]}])
def test_a_value_as_flag_words_parses_back_to_itself(value: Any) -> None:
    @dataclass(frozen=True)
    class Probe:
        v: Any = None
        """The value."""

    kinds: dict[type, Any] = {bool: bool, type(None): float | None, float: float, int: int,
                              str: str, tuple: tuple[float, float], dict: dict[str, Any]}
    Probe.__annotations__["v"] = kinds[type(value)]
    flags = Flags(Probe)
    parser = argparse.ArgumentParser()
    flags.add_to(parser)
    back = flags.given(parser.parse_args(argv_tokens("--v", value)))["v"]
    assert back == value and type(back) is type(value)


# --- the README's command lines ---------------------------------------------------------------

README = Path(__file__).resolve().parents[1] / "README.md"
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*(\.[a-z]+)?(/[a-z_]+)?$")


def _readme_command_lines() -> list[str]:
    """Every complete ``wair-*`` command line of the README (inline or in a code block); those
    with alternatives (``a|b``), optional parts (``[...]``) or elisions are templates, not
    command lines."""
    text = README.read_text()
    lines = re.findall(r"`(wair-[a-z]+(?: [^`]*)?)`", text)
    lines += [line.split("  #")[0].strip() for line in text.splitlines()
              if line.startswith("wair-")]
    return sorted({line for line in lines
                   if line.split()[0] in COMMANDS and len(line.split()) > 1
                   and not any(c in line for c in "|[") and "..." not in line
                   and "--help" not in line})


def _concrete(parser: argparse.ArgumentParser, words: list[str]) -> list[str]:
    """Placeholders (``DIR``, ``N``) replaced by values of their flag's type."""
    by_flag = {s: a for a in parser._actions for s in a.option_strings}
    out: list[str] = []
    for word in words:
        action = by_flag.get(out[-1]) if out else None
        if _PLACEHOLDER.match(word):
            word = "1" if action is not None and action.type in (int, float) else "x"
        out.append(word)
    return out


def test_the_readme_has_command_lines_to_check() -> None:
    names = {line.split()[0] for line in _readme_command_lines()}
    assert {"wair-collocate", "wair-experts", "wair-train", "wair-eval", "wair-export",
            "wair-pipeline", "wair-feasibility", "wair-sweep"} <= names


@pytest.mark.parametrize("line", _readme_command_lines())
def test_every_readme_command_line_parses(line: str) -> None:
    name, *words = shlex.split(line)
    parser = COMMANDS[name].parser()
    if name == "wair-sweep":
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        sub = subs[0].choices[words[0]]
        words = [words[0], *_concrete(sub, words[1:])]
    else:
        words = _concrete(parser, words)
    if "--out" not in words and name in ("wair-collocate", "wair-sweep"):
        words += ["--out", "x"]  # required there; the README leaves it out where it says less
    parser.parse_args(words)  # an unknown flag or a bad value exits with status 2


def test_a_whole_config_as_argv_parses_back_to_it(tmp_path: Path) -> None:
    """Flags.argv is the inverse of parsing, for every kind of field (switches, none, pairs,
    lists, JSON objects, sections)."""
    coll = CollocationConfig(body="3d", slope_deg=12.5, mu=0.45, ramp_yaw_deg=10.0,
                             thrust_to_weight=0.8, free_final_time=True,
                             final_time_range=(0.9, 1.1), reach_swing_legs=False, print_level=0)
    argv = [*collocation_cli.FLAGS.argv(coll), "--out", str(tmp_path)]
    assert collocation_cli.config_from_args(collocation_cli.build_parser().parse_args(argv)) == coll

    experts = ExpertGenConfig(out=str(tmp_path / "e.npz"), env_kwargs={"frame_skip": 20},
                              experts=("mpc",), slope_deg_range=(5.0, 6.0), seed=9)
    args = generate.build_parser().parse_args(generate.FLAGS.argv(experts))
    assert generate.config_from_args(args) == experts

    train = TrainConfig(
        env_id="Pendulum-v1", experts_path=None, out_dir=str(tmp_path / "run"), seed=4,
        bc=BCConfig(epochs=0, final_log_std=-1.5, pretrain_value=False),
        ppo=PPOConfig(total_timesteps=64, net_arch=(8, 8), reference_controllers=()),
    )
    argv = [word for section, flags in train_cli.FLAGS.items()
            for word in flags.argv(getattr(train, section) if section else train)]
    assert train_cli.config_from_args(train_cli.build_parser().parse_args(argv)) == train


def test_feasibility_cells_keep_their_names_and_take_env_kwargs() -> None:
    """Without --env-kwargs a cell's settings hash is the one of the release before the flag
    (pinned), so a map made then is reused; with them the cells are other cells."""
    from wair_gym.evaluation.feasibility import FeasibilityConfig, cell_settings

    assert cell_settings(FeasibilityConfig(), 30.0, 0.35, None).key() == "3c494192494f3149"
    assert cell_settings(FeasibilityConfig(mujoco=False), 10.0, 0.5, None).key() == (
        "4af3e4453f54610a")
    args = feasibility_cli.build_parser().parse_args(["--env-kwargs", '{"frame_skip": 20}'])
    config = feasibility_cli.config_from_args(args)
    assert config.env_kwargs == {"frame_skip": 20}
    assert cell_settings(config, 30.0, 0.35, None).key() != "3c494192494f3149"


REPO = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(
    p for folder in ("benchmarks", "eval", "wair_gym")
    for p in (REPO / folder).rglob("*.py") if "command_summary(__doc__)" in p.read_text()
)


def test_command_summary_is_the_docstrings_first_paragraph_as_plain_text() -> None:
    doc = "The ``wair-x`` command: one paragraph\nwrapped over two lines.\n\nDetails."
    assert command_summary(doc) == "The wair-x command: one paragraph\nwrapped over two lines."
    with pytest.raises(ValueError, match="no docstring"):
        command_summary(None)


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_scripts_help_description_is_a_whole_sentence(script: Path) -> None:
    # A description cut at the docstring's first line break ends mid-sentence.
    doc = ast.get_docstring(ast.parse(script.read_text()), clean=False)
    assert command_summary(doc).rstrip().endswith("."), script.name
