"""eval/success_vs_thrust.py: which policies it counts in the target, and its refusals."""

from __future__ import annotations

import json
from pathlib import Path
from types import ModuleType

import pytest
from _scripts import load_script


@pytest.fixture(scope="module")
def svt() -> ModuleType:
    return load_script("eval/success_vs_thrust.py")


def _metrics(folder: Path, rows: dict[str, tuple[float, float]]) -> Path:
    folder.mkdir(parents=True)
    data = {name: {"success_rate": {"mean": s}, "thrust_energy": {"mean": e}}
            for name, (s, e) in rows.items()}
    (folder / "metrics.json").write_text(json.dumps(data))
    return folder


def test_the_target_is_counted_at_its_edges_and_drawn(svt: ModuleType, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    a = _metrics(tmp_path / "a", {"mpc": (0.76, 300.0), "policy:seed0:final": (0.96, 390.0),
                                  "policy:seed1:final": (0.94, 200.0)})
    b = _metrics(tmp_path / "b", {"mpc": (0.76, 300.0), "policy:seed2:final": (1.0, 391.0),
                                  "policy:seed3:final": (0.98, 330.0)})
    out = tmp_path / "plot.png"
    assert svt.main(["--results", str(a), str(b), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    # 96 % exactly and 1.3 x 300 exactly are in; 94 % and 391 N^2 s are not.
    assert "4 policies: success 97.0 +- 2.2 %" in printed and "2 in the target" in printed
    assert out.stat().st_size > 0
    reference = svt.Point("mpc", 0.76, 300.0)
    assert svt.in_target(svt.Point("policy:x", 0.96, 390.0), reference, 0.96, 1.3)
    assert not svt.in_target(svt.Point("policy:x", 0.959, 100.0), reference, 0.96, 1.3)


def test_bad_input_is_refused_with_one_line(svt: ModuleType, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    a = _metrics(tmp_path / "a", {"mpc": (0.76, 300.0), "policy:seed0:final": (0.96, 390.0)})
    other = _metrics(tmp_path / "other", {"mpc": (0.70, 250.0)})
    out = str(tmp_path / "plot.png")
    cases = [
        (["--results", str(tmp_path / "missing"), "--out", out], "has no metrics.json"),
        (["--results", str(a), "--out", out, "--reference", "lqr"], "--reference 'lqr' is not among"),
        (["--results", str(a), str(other), "--out", out], "'mpc' differs between the folders"),
        (["--results", str(a), "--out", out, "--min-success", "1.5"], "--min-success must be in [0, 1]"),
        (["--results", str(a), "--out", str(tmp_path / "plot.svg")], "--out must be a .png file"),
        (["--out", out], "--results must name at least one"),
    ]
    for argv, message in cases:
        assert svt.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert not Path(out).exists()
