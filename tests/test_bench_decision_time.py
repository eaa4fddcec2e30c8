"""benchmarks/bench_decision_time.py on a tiny budget: its report holds finite positive times and
ratios and is written as strict JSON; a policy of another env is refused before any work. No
time is asserted (the machine is shared)."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
import torch as th

from tests._scripts import load_script


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return load_script("benchmarks/bench_decision_time.py")


@pytest.fixture
def torch_threads() -> Iterator[None]:
    """The script sets torch's thread count for the process; the next tests get theirs back."""
    before = th.get_num_threads()
    yield
    th.set_num_threads(before)


def _strict(value: str) -> float:
    raise ValueError(f"{value} in the report's JSON")


def test_one_round_reports_finite_positive_times_as_strict_json(
    bench: ModuleType,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    torch_threads: None,
) -> None:
    out = tmp_path / "decision.json"
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "bench_decision_time.py",
            "--rounds",
            "1",
            "--resolves",
            "2",
            "--policy-steps",
            "20",
            "--out",
            str(out),
        ],
    )
    assert bench.main() == 0
    report = json.loads(out.read_text(), parse_constant=_strict)
    assert report["env_id"] == "WairHusky3D-v3"
    assert report["env_kwargs"] == {"slope_deg": 30.0, "mu": 0.35}
    assert report["torch_threads"] == 1
    assert report["policy"]["net_arch"] == [64, 64] and report["policy"]["num_timesteps"] == 0
    assert report["mpc_resolve_s"]["n"] == 2 and report["policy_step_s"]["n"] == 20
    assert len(report["per_round"]) == 1 and report["mpc_same_states_every_round"] is True
    figures = [
        report["mpc_resolve_s"]["median"],
        report["mpc_solver_s"]["median"],
        report["mpc_per_step_s"]["mean"],
        report["policy_step_s"]["median"],
        report["ratio"]["median"],
        report["per_step_ratio"]["median"],
        *report["real_time"].values(),
        *report["per_round"][0].values(),
        report["control_period_s"],
        report["replan_period_s"],
    ]
    assert all(math.isfinite(v) and v > 0 for v in figures), figures
    # The re-solves are among the MPC's timed calls, and the solve inside each of them.
    assert report["mpc_solver_s"]["max"] <= report["mpc_resolve_s"]["max"]
    printed = capsys.readouterr().out
    assert "MPC re-solve / policy step = " in printed and f"wrote {out}" in printed


def test_a_policy_of_another_env_is_refused_in_one_line(
    bench: ModuleType,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    torch_threads: None,
) -> None:
    from wair_gym.runs.policy_artefact import from_sb3, save_artefact
    from wair_gym.runs.run_folder import FINAL_POLICY, artefact_path
    from wair_gym.training.config import PPOConfig
    from wair_gym.training.envs import env_action_space, make_vec_env, running_normalizer
    from wair_gym.training.ppo import build_ppo

    normalizer = running_normalizer(make_vec_env("Pendulum-v1", {}, 1, "dummy"), 0.99)
    model = build_ppo(normalizer, PPOConfig(n_envs=1, n_steps=64, batch_size=64), seed=0)
    artefact = from_sb3(
        model.policy,
        normalizer,
        env_id="Pendulum-v1",
        env_kwargs={},
        config_hash="h",
        num_timesteps=0,
        env_action_space=env_action_space("Pendulum-v1"),
    )
    normalizer.close()
    run = tmp_path / "run"
    save_artefact(artefact, artefact_path(run / FINAL_POLICY))
    monkeypatch.setattr(sys, "argv", ["bench_decision_time.py", "--policy", str(run)])
    with pytest.raises(SystemExit) as exc:
        bench.main()
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "trained on Pendulum-v1, not WairHusky3D-v3" in err
