"""WairHusky3D-v2: the 3-D trot that steps on the footholds the collocation plan assumes, and the
3-D plan's friction margin."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import wair_gym
from wair_gym.controllers import collocation as coll
from wair_gym.gait import trot_tables as tt
from wair_gym.gait.schedule import TrotConfig


def _liftoff_offsets_m(env_id: str, duration_s: float) -> list[float]:
    """Along-x distance between each foothold the trot picks at liftoff and the plan's foothold
    for the same touchdown (``gait.planned_foothold``), over ``duration_s`` of zero thrust on the
    flat run-up of the headline."""
    env = gym.make(env_id)
    base = env.unwrapped
    env.reset(seed=0)
    _, _, state = base.trot.kernel_arrays()
    gait = base.trot.gait
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    last_start = state.interval_start_s.copy()
    offsets = []
    while base.time_s < duration_s:
        env.step(zero)
        for leg in range(4):
            if state.interval_start_s[leg] != last_start[leg] and not state.in_stance[leg]:
                _, _, touchdown_s = gait.stance_interval(leg, base.time_s - 1e-9)
                offsets.append(float(state.target_m[leg, 0] - gait.planned_foothold(leg, touchdown_s)[0]))
        last_start[:] = state.interval_start_s
    env.close()
    return offsets


def test_the_3d_v2_id_is_v1_with_the_plan_footholds_on_a_1_cm_grid() -> None:
    assert wair_gym.ENV_IDS["WairHusky3D-v2"] == {
        **wair_gym.ENV_IDS["WairHusky3D-v1"], "centre_footholds_on_com": False,
        "trot": TrotConfig(foothold_spacing_m=0.01),
    }
    v1, v2 = gym.make("WairHusky3D-v1").unwrapped, gym.make("WairHusky3D-v2").unwrapped
    assert v1.trot._arrays.ci[tt.CI_CENTRE_ON_COM] == 1
    assert v2.trot._arrays.ci[tt.CI_CENTRE_ON_COM] == 0
    # Recorded only where set, so the hashes of results made before v2 hold.
    assert "centre_footholds_on_com" not in v1.config_dict()
    assert v2.config_dict()["centre_footholds_on_com"] is False
    assert v2.config_dict()["trot"]["foothold_spacing_m"] == 0.01


def test_the_v2_trot_steps_where_the_plan_steps_and_v1_moves_its_footholds() -> None:
    """The plan's feet are where v2's trot puts them: along the path, within the 1 cm grid steps
    by which the trot follows a hip that trails its reference; v1 moves them by whole 5 cm
    steps to centre its support lines on the COM."""
    v2 = _liftoff_offsets_m("WairHusky3D-v2", 1.3)
    v1 = _liftoff_offsets_m("WairHusky3D-v1", 1.3)
    assert len(v2) >= 8 and len(v1) >= 8
    assert max(abs(d) for d in v2) <= 0.02 + 1e-9
    assert max(abs(d) for d in v1) >= 0.04


def test_centre_footholds_on_com_is_checked() -> None:
    with pytest.raises(ValueError, match="centre_footholds_on_com must be True, False or None, got 1"):
        gym.make("WairHusky3D-v1", centre_footholds_on_com=1)


def test_the_open_loop_plan_leaves_half_the_friction_in_3d(monkeypatch: pytest.MonkeyPatch) -> None:
    seen = []
    monkeypatch.setattr(coll, "plan_for", lambda env, cfg: seen.append(cfg))
    for env_id, margin in (("WairHusky-v1", coll.PLAN_FRICTION_MARGIN),
                           ("WairHusky3D-v2", coll.PLAN_FRICTION_MARGIN_3D)):
        env = gym.make(env_id)
        coll.CollocationController().reset(env.unwrapped)
        coll.CollocationController(friction_margin=0.1).reset(env.unwrapped)
        assert seen[-2].mu == pytest.approx(env.unwrapped.ramp.mu * (1.0 - margin))
        assert seen[-1].mu == pytest.approx(env.unwrapped.ramp.mu * 0.9)
    assert (coll.PLAN_FRICTION_MARGIN, coll.PLAN_FRICTION_MARGIN_3D) == (0.2, 0.5)
    with pytest.raises(ValueError, match="body"):
        coll.default_friction_margin("2d")


@pytest.mark.slow
def test_the_open_loop_3d_plan_climbs_the_v2_headline() -> None:
    env = gym.make("WairHusky3D-v2", slope_deg=30.0, mu=0.35)
    base = env.unwrapped
    obs, info = env.reset(seed=0)
    ctl = coll.CollocationController()
    ctl.reset(base)
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(ctl.act(obs, base))
        done = term or trunc
    assert info["is_success"] and not info["fell"]
    assert info["distance_along_slope_m"] >= 1.2
