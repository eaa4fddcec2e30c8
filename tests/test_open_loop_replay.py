"""eval/open_loop_replay.py: the replay is the recorded episode's actions, step by step, whatever
the state; on the recording's own seed it is that episode again."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from _scripts import load_script

import wair_gym  # noqa: F401  (registers the ids)
from wair_gym.controllers import make_baseline
from wair_gym.evaluation.runner import run_episodes


@pytest.fixture(scope="module")
def olr() -> ModuleType:
    return load_script("eval/open_loop_replay.py")


def test_replay_on_the_recorded_seed_is_the_recorded_episode(olr: ModuleType, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    out = tmp_path / "replay.json"
    assert olr.main(["--env", "WairHusky-v0", "--controller", "collocation", "--record-seed", "3",
                     "--seed", "2", "--episodes", "3", "--out", str(out)]) == 0
    import json

    result = json.loads(out.read_text())
    replayed, closed = result["episodes"]["replayed"], result["episodes"]["closed loop"]
    assert len(replayed) == len(closed) == 3
    # Seed 3 is the recording's episode: the same actions from the same start, the same physics.
    recorded = {k: v for k, v in result["recorded"].items() if k not in ("seed", "steps")}
    assert replayed[1] == recorded
    assert closed[1] == recorded
    assert result["recorded"]["steps"] > 100
    assert "replayed: " in capsys.readouterr().out


def test_replay_gives_the_recorded_actions_in_order_and_holds_the_last(olr: ModuleType) -> None:
    # Record the collocation controller on one episode, then record what the replay gives on
    # another: the same actions, although the second episode's states differ.
    kwargs = {"slope_deg": 30.0, "mu": 0.35}
    first = olr.RecordingController(make_baseline("collocation"))
    run_episodes(first, "WairHusky-v0", kwargs, 1, 0, progress=False)
    actions = np.array(first.actions)
    short = actions[:50]
    second = olr.RecordingController(olr.ReplayController(short, "replay"))
    run_episodes(second, "WairHusky-v0", kwargs, 1, 5, progress=False)
    given = np.array(second.actions)
    assert len(given) > len(short)
    np.testing.assert_array_equal(given[:50], short)
    np.testing.assert_array_equal(given[50:], np.broadcast_to(short[-1], given[50:].shape))
    # The collocation controller itself, on that episode, acts on the state it measures.
    third = olr.RecordingController(make_baseline("collocation"))
    run_episodes(third, "WairHusky-v0", kwargs, 1, 5, progress=False)
    assert not np.array_equal(np.array(third.actions)[:50], short)
    with pytest.raises(ValueError, match="at least one recorded action"):
        olr.ReplayController(np.zeros((0, 3)), "empty")


@pytest.mark.parametrize(("argv", "message"), [
    (["--episodes", "0"], "--episodes must be an integer in [1, 100000], got 0"),
    (["--record-seed", "-1"], "--record-seed must be an integer in [0, 2147483647], got -1"),
    (["--env", "NoSuchEnv-v0"], "--env 'NoSuchEnv-v0' is not a registered Gymnasium id"),
    (["--env-kwargs", "[1]"], "--env-kwargs must be a mapping"),
    (["--slope-deg", "95"], "--slope-deg must be in [0, 80], got 95.0"),
    (["--env-kwargs", '{"ramp_yaw_deg": 20}', "--env", "WairHusky-v0"], "ramp_yaw_deg"),
])
def test_bad_input_is_refused_before_any_work(olr: ModuleType, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str],
                                              argv: list[str], message: str) -> None:
    out = tmp_path / "replay.json"
    assert olr.main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
