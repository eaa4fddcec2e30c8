"""eval/robust_failures.py: the draws it tabulates are the robust suite's episodes (those the
benchmark's vector env runs), inside the task's ranges, and its static bound is the robot's."""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from _scripts import load_script

from wair_gym.core.params import GRAVITY_MPS2, HuskyParams
from wair_gym.envs.randomization import ROBUST


@pytest.fixture(scope="module")
def rf() -> ModuleType:
    return load_script("eval/robust_failures.py")


def test_draws_are_the_suites_episodes_and_the_bound_is_the_robots(rf: ModuleType) -> None:
    from wair_gym.evaluation.policy_eval import episodes_env

    cfg = rf.FailuresConfig(out="unused", episodes=4, seed=7)
    draws = rf.episode_draws(cfg)
    venv = episodes_env(rf.ENV_ID, rf.env_kwargs(cfg), 4)
    try:
        _, infos = venv.reset(seed=[7, 8, 9, 10])
    finally:
        venv.close()
    assert [d["seed"] for d in draws] == [7, 8, 9, 10]
    np.testing.assert_allclose([d["mu"] for d in draws], infos["mu"], rtol=0, atol=1e-12)
    for d in draws:
        for key, field in (("slope_deg", "slope_deg"), ("mu", "friction_mu"),
                           ("mass_scale", "body_mass_scale"), ("thrust_gain", "thrust_gain_scale"),
                           ("edf_time_constant_s", "edf_time_constant_s")):
            low, high = getattr(ROBUST, field)
            assert low <= d[key] <= high, (key, d[key])
    # From the robot's parameters, not its MuJoCo model: only the torso's mass is scaled, and
    # the four EDFs together give thrust-to-weight times the nominal weight, times the gain.
    p = HuskyParams()
    for d in draws:
        mass = p.total_mass_kg + (d["mass_scale"] - 1.0) * p.body_mass_kg
        assert d["mass_kg"] == pytest.approx(mass, rel=1e-9)
        assert d["max_thrust_N"] == pytest.approx(
            d["thrust_gain"] * p.thrust_to_weight * p.total_mass_kg * GRAVITY_MPS2, rel=1e-9)
        a, mu = math.radians(d["slope_deg"]), d["mu"]
        # The least thrust that holds: |(a, b)| with a + mu b = m g (sin - mu cos), at best
        # along (1, mu), when friction alone cannot hold.
        held = math.tan(a) <= mu
        need = 0.0 if held else mass * GRAVITY_MPS2 * (math.sin(a) - mu * math.cos(a)) \
            / math.sqrt(1 + mu * mu)
        assert d["min_static_thrust_N"] == pytest.approx(need, abs=1e-9)


def test_bad_input_is_refused_before_any_work(rf: ModuleType, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert rf.main(["--out", str(tmp_path / "t.json"), "--episodes", "0"]) == 2
    assert "--episodes must be a positive integer, got 0" in capsys.readouterr().err
    assert rf.main(["--out", str(tmp_path / "t.json"), "--policy", str(tmp_path)]) == 2
    assert "neither a policy artefact nor a run folder" in capsys.readouterr().err
    assert not (tmp_path / "t.json").exists()
