"""The manual: it builds offline with warnings as errors, its tutorials run as written, every
command line in it parses, and its results (and the README's headline table) come from the
committed data files.

The build needs the ``docs`` extra (sphinx, furo, myst-parser), which the README's test command
installs; without it the build test fails rather than skips, so that CI cannot pass without
building the manual.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
README = REPO / "README.md"
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
TUTORIALS = ("train-and-evaluate", "robust-task", "sb3-make-vec", "export-onnx")
"""Run in order, in one folder (export-onnx trains its own policy); add-reward-term apart."""

sys.path.insert(0, str(DOCS / "_ext"))


def _blocks(page: Path) -> list[tuple[str, str]]:
    """(language, code) of every fenced block of a Markdown page."""
    return [(m.group(1), m.group(2)) for m in
            re.finditer(r"^```([a-z]*)\n(.*?)^```$", page.read_text(), flags=re.S | re.M)]


# --- the build -----------------------------------------------------------------------------------


def test_the_manual_builds_offline_with_warnings_as_errors(tmp_path: Path) -> None:
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
         str(DOCS), str(tmp_path / "html")],
        cwd=REPO, capture_output=True, text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(REPO), os.environ.get("PYTHONPATH", "")])},
    )
    print(f"sphinx-build -W -b html: {time.perf_counter() - start:.1f} s")
    assert proc.returncode == 0, proc.stderr[-6000:]
    html = tmp_path / "html"
    from wair_gym.envs.registration import ENV_IDS

    for env_id in ENV_IDS:
        page = (html / "envs" / f"{env_id}.html").read_text()
        assert "Observation Space" in page and "thrust_effort" in page
    for name in SCRIPTS:
        assert (html / "commands" / f"{name}.html").is_file()
    for family in ("collocation", "baselines", "learning", "3d", "edf", "legs", "feasibility",
                   "benchmarks"):
        assert (html / "results" / f"{family}.html").is_file()


def test_every_page_of_the_sources_is_in_the_manual() -> None:
    """A hand-written page missing from every toctree would be a warning; so would one that the
    index names but that does not exist. Here: the tutorials named in TUTORIALS exist."""
    for name in (*TUTORIALS, "add-reward-term"):
        assert (DOCS / "tutorials" / f"{name}.md").is_file()


# --- generated from the code ---------------------------------------------------------------------


def test_the_env_pages_follow_the_declarations() -> None:
    import wair_pages

    from wair_gym.envs.rewards import REWARD_TERMS, REWARD_VERSIONS
    from wair_gym.envs.step_kernels import OBSERVATION

    page = wair_pages.env_page("WairHusky-v1")
    for term in OBSERVATION:
        assert f"`{term.name}`" in page
    for name in REWARD_TERMS:
        w = getattr(REWARD_VERSIONS["v1"], name)
        assert re.search(rf"\| `{name}` \| {'not part of this reward' if w is None else f'{w:g}'} \|",
                         page), name
    assert "| `slope_deg` | 30.0 | in [0, 80] |" in page


def test_the_command_pages_follow_the_parsers() -> None:
    import wair_pages

    for name, target in SCRIPTS.items():
        module = importlib.import_module(target.split(":")[0])
        page = wair_pages.command_page(name, module.__name__)
        for action in module.build_parser()._actions:
            for flag in action.option_strings:
                if flag not in ("-h", "--help"):
                    assert f"`{flag}`" in page, (name, flag)
    page = wair_pages.command_page("wair-eval", "wair_gym.cli.evaluate")
    slope = page[page.index("`--slope-deg` `X`\n: "):]
    assert slope.splitlines()[1].endswith("(default `30.0`; allowed: in [0, 80])")


# --- results -------------------------------------------------------------------------------------


def test_every_results_data_file_says_where_its_numbers_come_from() -> None:
    files = sorted((DOCS / "results" / "data").glob("*.json"))
    assert files
    for path in files:
        record = json.loads(path.read_text())
        for key in ("date", "commit", "machine", "command", "seeds", "outputs", "wall_time_s"):
            assert key in record, (path.name, key)
        assert record["command"].split()[0] in SCRIPTS
        assert re.fullmatch(r"[0-9a-f]{40}", record["commit"])


def test_the_readme_headline_table_is_the_data_s() -> None:
    import wair_pages

    assert wair_pages.results_build().main(["--check"]) == 0


# --- the README ----------------------------------------------------------------------------------


def test_the_readme_is_short_and_its_test_command_builds_the_manual() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    block = re.search(r"^```bash\n(.*?)^```$", text, flags=re.S | re.M).group(1).splitlines()
    assert len(block) == 2
    assert block[0].endswith(".venv/bin/wair-pipeline")
    assert '".[dev,docs]"' in block[1] and "pytest" in block[1]


# --- command lines in the manual -----------------------------------------------------------------


def _manual_command_lines() -> list[str]:
    lines = []
    for page in DOCS.rglob("*.md"):
        if page.parent.name in ("envs", "commands") or page.name == "history.md":
            continue
        text = page.read_text()
        lines += [line.strip() for line in text.splitlines() if line.strip().startswith("wair-")]
    return sorted({line for line in lines if line.split()[0] in SCRIPTS
                   and "..." not in line and "|" not in line})


@pytest.mark.parametrize("line", _manual_command_lines())
def test_every_command_line_of_the_manual_parses(line: str) -> None:
    name, *words = shlex.split(line)
    module = importlib.import_module(SCRIPTS[name].split(":")[0])
    parser: argparse.ArgumentParser = module.build_parser()
    words = [("x" if re.fullmatch(r"[A-Z][A-Z0-9_]*", w) else w) for w in words]
    parser.parse_args(words)  # an unknown flag or a bad value exits with status 2


# --- the tutorials, as written ----------------------------------------------------------------------


def _run_command(line: str) -> None:
    words = shlex.split(line)
    if words[0] == "python":
        proc = subprocess.run([sys.executable, *words[1:]], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-4000:]
        return
    module = importlib.import_module(SCRIPTS[words[0]].split(":")[0])
    try:
        status = module.main(words[1:])
    except SystemExit as exc:
        status = exc.code
    assert status in (0, None), f"{line}: exit status {status}"


def test_the_tutorials_run_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "examples").symlink_to(REPO / "examples")
    (tmp_path / "results").mkdir()
    pages = [DOCS / "getting-started.md", *(DOCS / "tutorials" / f"{n}.md" for n in TUTORIALS)]
    for page in pages:
        for language, code in _blocks(page):
            start = time.perf_counter()
            if language == "bash":
                for line in code.splitlines():
                    if line.strip():
                        _run_command(line)
            elif language == "python":
                exec(compile(code, f"{page.name}", "exec"), {"__name__": "__tutorial__"})
            else:
                continue
            print(f"{page.name} {language} block: {time.perf_counter() - start:.1f} s")
    assert (tmp_path / "results" / "tutorial" / "eval" / "metrics.md").is_file()
    assert (tmp_path / "results" / "tutorial" / "policy.onnx").is_file()


def test_the_reward_term_tutorial_runs_as_written(tmp_path: Path) -> None:
    """Its three edits applied to a copy of the package, then its check; the copy's environment
    page shows the new term (the page is written from the declarations)."""
    config_edit, term, listing, check = (c for lang, c in
                                         _blocks(DOCS / "tutorials" / "add-reward-term.md")
                                         if lang == "python")
    package = tmp_path / "wair_gym"
    shutil.copytree(REPO / "wair_gym", package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "assets", package / "assets")
    configs = package / "envs" / "reward_config.py"
    text = configs.read_text()
    anchor = '    "v3": {},\n'
    assert anchor in text
    configs.write_text(text.replace(anchor, anchor + config_edit))
    rewards = package / "envs" / "rewards.py"
    text = rewards.read_text()
    for anchor, new in (("\n\n@kernel\ndef weighted_terms_kernel(", "\n\n" + term + "\n"),
                        ("        terms[i, 10] = w[10] * edf_limit(q, p, i)\n", listing)):
        assert anchor in text
        text = (text.replace(anchor, new + anchor) if anchor.startswith("\n")
                else text.replace(anchor, anchor + new))
    rewards.write_text(text)
    script = check + (
        "\nimport sys\nsys.path.insert(0, sys.argv[1])\nimport wair_pages\n"
        "page = wair_pages.env_page('WairHusky-v1')\n"
        "assert '| `thrust_moment` | not part of this reward | v4 |' in page, page\n")
    proc = subprocess.run([sys.executable, "-c", script, str(DOCS / "_ext")],
                          capture_output=True, text=True, cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "since='v4'" in proc.stdout


def test_the_results_data_name_no_folder_of_the_measuring_machine() -> None:
    """The data files are committed: where a run wrote is ``DIR``, never a path of the machine."""
    machine_path = re.compile(r"/tmp/|/work/|/home/|/Users/|/root/|[A-Z]:\\\\")
    for path in sorted((DOCS / "results" / "data").glob("*.json")):
        found = machine_path.search(path.read_text())
        assert found is None, (path.name, found.group(0) if found else None)
