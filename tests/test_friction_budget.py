"""eval/friction_budget.py: the split of a foot force along and across the walk, against the
incline's geometry and MuJoCo's own contact frame, and a climb's friction against tan(slope)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import ModuleType

import gymnasium as gym
import numpy as np
import pytest
from _scripts import load_script

import wair_gym  # noqa: F401  (registers the ids)


@pytest.fixture(scope="module")
def fb() -> ModuleType:
    return load_script("eval/friction_budget.py")


def test_split_recovers_the_components_on_an_incline_and_on_the_flat(fb: ModuleType) -> None:
    a = math.radians(30.0)
    normal = np.array([-math.sin(a), 0.0, math.cos(a)])
    up_slope = np.array([math.cos(a), 0.0, math.sin(a)])
    across = np.array([0.0, 1.0, 0.0])
    force = 20.0 * normal + 4.0 * up_slope - 1.5 * across
    fn, along, side = fb.split_along_across(force, normal)
    assert (fn, along, side) == pytest.approx((20.0, 4.0, -1.5), abs=1e-12)
    assert fb.split_along_across(np.array([3.0, 2.0, 10.0]), np.array([0.0, 0.0, 1.0])) \
        == pytest.approx((10.0, 3.0, 2.0), abs=1e-12)


def test_split_of_a_mujoco_contact_force_gives_its_friction_ratio(fb: ModuleType) -> None:
    env = gym.make("WairHusky3D-v0", slope_deg=15.0, mu=1.0)
    base = env.unwrapped
    env.reset(seed=0)
    checked = 0
    for _ in range(250):
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        if info["distance_along_slope_m"] < 0.3:
            continue  # the feet near the foot of the incline touch both of its faces
        c = base._contacts
        for leg in np.flatnonzero(c.in_contact & (c.normal_force_N > 1.0)):
            foot = base.data.site_xpos[base.index.foot_sites[leg]]
            normal = np.asarray(base.ground.normal_at(float(foot[0]), float(foot[1])))
            fn, along, side = fb.split_along_across(c.grf_world_N[leg], normal)
            assert fn == pytest.approx(c.normal_force_N[leg], rel=1e-6)
            assert math.hypot(along, side) / fn == pytest.approx(c.mu_eff[leg], rel=1e-6)
            checked += 1
    env.close()
    assert checked > 100


def test_a_climb_held_by_friction_spends_tan_slope_along_the_walk(fb: ModuleType,
                                                                  tmp_path: Path) -> None:
    out = tmp_path / "budget.json"
    assert fb.main(["--env", "WairHusky-v0", "--slope-deg", "10", "--mu", "1.0",
                    "--episodes", "1", "--out", str(out)]) == 0
    (result,) = json.loads(out.read_text())["results"]
    assert result["climbed"] == 1 and result["foot_steps"] > 100
    # At about constant speed the ground's friction along the slope balances m g sin(slope)
    # against the normal forces' m g cos(slope).
    assert result["got"]["along_mean"] == pytest.approx(math.tan(math.radians(10.0)), abs=0.03)
    # The sagittal fit asks for nothing across the walk.
    assert result["asked"]["across_rms"] == 0.0


def test_a_stretch_no_robot_reaches_is_reported_not_tabulated(fb: ModuleType, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    out = tmp_path / "budget.json"
    assert fb.main(["--env", "WairHusky-v0", "--slope-deg", "10", "--mu", "1.0", "--episodes", "1",
                    "--from-m", "5", "--to-m", "6", "--out", str(out)]) == 0
    (result,) = json.loads(out.read_text())["results"]
    assert result["foot_steps"] == 0 and result["asked"] == result["got"] == {}
    assert "no foot-step in the measured stretch" in capsys.readouterr().out


@pytest.mark.parametrize(("argv", "message"), [
    (["--episodes", "0"], "--episodes must be an integer in [1, 100000], got 0"),
    (["--from-m", "1.0", "--to-m", "0.5"], "--from-m must be below the stretch's end (--to-m), "
                                           "got 1.0 and 0.5"),
    (["--env"], "--env must name at least one environment id, got none"),
    (["--env", "NoSuchEnv-v0"], "--env 'NoSuchEnv-v0' is not a registered Gymnasium id"),
    (["--mu", "-1"], "--mu must be in (0, 2], got -1.0"),
])
def test_bad_input_is_refused_before_any_work(fb: ModuleType, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str],
                                              argv: list[str], message: str) -> None:
    out = tmp_path / "budget.json"
    assert fb.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
