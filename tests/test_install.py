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
