"""A non-editable install works from another directory: the MJCF assets ship with the package."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_install_finds_its_assets(tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(target), str(ROOT)],
        check=True, capture_output=True, text=True, timeout=600,
    )
    assert (target / "wair_gym" / "assets" / "husky_base.xml").is_file()
    code = (
        "import wair_gym, gymnasium as gym; "
        "from wair_gym.model.builder import build_model; "
        "m = build_model(); e = gym.make('WairHusky-v0'); e.reset(seed=0); "
        "print(wair_gym.__file__, m.nbody)"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, check=True,
                         capture_output=True, text=True, timeout=300)
    assert str(target) in out.stdout  # the installed copy, not the source tree


def test_every_package_is_listed_in_pyproject() -> None:
    """pyproject.toml lists the packages by hand (for the assets mapping): a new folder under
    wair_gym/ that is not listed would be missing from a wheel."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "wair_gym").rglob("__init__.py")
    }
    assert found - listed == set(), f"packages missing from pyproject.toml: {sorted(found - listed)}"
