"""The EDFs' limits in the plans and in the per-EDF action mode: a plan whose every EDF stays
within its limit, at the knots and between them, and the planners' controllers in
WairHuskyEDF, which give the wrench environment's episodes while no EDF saturates."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wair_gym.collocation import CollocationConfig, build_problem, solve_collocation
from wair_gym.collocation.edf_usage import edf_commands
from wair_gym.controllers.base import edf_to_action, thrust_action
from wair_gym.controllers.collocation import CollocationController
from wair_gym.controllers.mpc import MPCController
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.model.thrusters import ThrustAllocator

WEAK = CollocationConfig(thrust_to_weight=0.3, mu=0.28)
"""EDFs of a third of the default thrust, planned with the baselines' 0.8 mu: the least-norm
split of the unconstrained plan asks an EDF for 1.2 times its limit."""


@pytest.fixture(scope="module")
def limited():
    result = solve_collocation(WEAK.replace(edf_limits=True))
    assert result.converged, result.message
    return result


def _wrench_of(params, edf_thrust_N: np.ndarray) -> np.ndarray:
    """COM wrench of EDF vectors from their positions: sum of forces, sum of r_i x f_i."""
    r = np.asarray(params.edf_positions_m) - np.asarray(params.com_offset_m)
    return np.concatenate([edf_thrust_N.sum(axis=0), np.cross(r, edf_thrust_N).sum(axis=0)])


def test_limited_plan_is_made_by_edfs_within_their_limits_at_the_knots(limited) -> None:
    p = limited.params
    limit = p.max_thrust_per_edf_N
    norms = np.linalg.norm(limited.edf_thrust_N, axis=2)
    assert norms.max() <= limit * (1 + 1e-6)
    assert norms.max() >= limit * (1 - 1e-3)  # the limits bind: the plan is at the edge
    for j, (x, u) in enumerate(zip(limited.states, limited.thrust_wrench, strict=True)):
        # The planned world wrench in body axes: R_y(pitch)^T.
        c, s = np.cos(x[2]), np.sin(x[2])
        body = np.array([c * u[0] - s * u[1], 0.0, s * u[0] + c * u[1], 0.0, u[2], 0.0])
        np.testing.assert_allclose(_wrench_of(p, limited.edf_thrust_N[j]), body, atol=1e-6)


def test_limited_plan_stays_within_the_limits_between_knots(limited) -> None:
    # Between knots the wrench is linear and the pitch the Hermite cubic's: the EDFs still make
    # it exactly, within their limits.
    alloc = ThrustAllocator(limited.params)
    t = limited.times_s
    for k in range(0, limited.n_intervals, 2):
        for tau in (0.25, 0.5, 0.75):
            ts = t[k] + tau * (t[k + 1] - t[k])
            pitch = limited.state_at(float(ts))[2]
            u = limited.thrust_at(float(ts))
            c, s = np.cos(pitch), np.sin(pitch)
            body = np.array([c * u[0] - s * u[1], 0.0, s * u[0] + c * u[1], 0.0, u[2], 0.0])
            a = alloc.allocate_within_limits(body)
            assert a.exact, (ts, a.wrench_error)
            assert np.all(a.command_fraction(alloc.max_thrust_N) <= 1 + 1e-12)


def test_unlimited_plan_asks_the_edfs_for_more_than_they_make(limited) -> None:
    free = solve_collocation(WEAK)
    assert free.converged and free.edf_thrust_N is None
    assert edf_commands(free).wrench_error.max() > 0.1
    assert edf_commands(limited).wrench_error.max() <= 1e-6


def test_edf_limits_are_off_by_default_and_add_only_their_rows() -> None:
    base = build_problem(CollocationConfig(n_intervals=12))
    assert not CollocationConfig().edf_limits
    assert not any(k.startswith("edf") for k in base.constraint_kinds)
    with_edf = build_problem(CollocationConfig(n_intervals=12, edf_limits=True))
    knots = base.data.grid.n_intervals + 1
    assert with_edf.constraint_kinds.count("edf_wrench") == 6 * knots
    assert with_edf.constraint_kinds.count("edf_limit") == 4 * knots
    assert with_edf.n_variables == base.n_variables + 12 * knots
    assert len(with_edf.constraint_kinds) == len(base.constraint_kinds) + 10 * knots


WEAK_3D = CollocationConfig(
    body="3d", thrust_to_weight=0.3, mu=0.28, ramp_yaw_deg=15.0, start_time_s=2.5, horizon_s=1.0,
    n_intervals=20,
)
"""One second on a ramp yawed 15 deg, 3-D body, the weak EDFs: the unlimited plan's least-norm
split asks an EDF for about 3.5 times its limit."""


def _body_wrench_3d(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The 6-D world wrench ``u`` in the body axes of the 3-D state ``x`` (Z-Y-X Euler angles),
    rotated by SciPy's rotation, not the project's."""
    rot = Rotation.from_euler("ZYX", [x[5], x[4], x[3]]).as_matrix()
    return np.concatenate([rot.T @ u[:3], rot.T @ u[3:]])


def test_3d_limited_plan_is_made_by_edfs_within_their_limits() -> None:
    limited = solve_collocation(WEAK_3D.replace(edf_limits=True))
    assert limited.converged, limited.message
    p = limited.params
    alloc = ThrustAllocator(p)
    norms = np.linalg.norm(limited.edf_thrust_N, axis=2)
    assert norms.max() <= p.max_thrust_per_edf_N * (1 + 1e-6)
    assert norms.max() >= p.max_thrust_per_edf_N * (1 - 1e-3)
    for j, (x, u) in enumerate(zip(limited.states, limited.thrust_wrench, strict=True)):
        np.testing.assert_allclose(
            _wrench_of(p, limited.edf_thrust_N[j]), _body_wrench_3d(x, u), atol=1e-6
        )
    t = limited.times_s
    for k in range(limited.n_intervals):
        ts = float(0.5 * (t[k] + t[k + 1]))
        a = alloc.allocate_within_limits(
            _body_wrench_3d(limited.state_at(ts), limited.thrust_at(ts))
        )
        assert a.exact, (ts, a.wrench_error)
    assert edf_commands(limited).wrench_error.max() <= 1e-6
    free = solve_collocation(WEAK_3D)
    assert free.converged and free.edf_thrust_N is None
    assert edf_commands(free).wrench_error.max() > 0.1


def test_cli_reports_each_edfs_peak_command(tmp_path: Path) -> None:
    script = Path(sys.executable).with_name("wair-collocate")
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "wair_gym.cli.collocate"]
    out = tmp_path / "run"
    proc = subprocess.run(
        [*cmd, "--edf-limits", "--thrust-to-weight", "0.3", "--mu", "0.28", "--n-intervals", "60",
         "--no-figures", "--print-level", "0", "--out", str(out)],
        capture_output=True, text=True, timeout=300, env=dict(os.environ, MPLBACKEND="Agg"),
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["edf_limits"] is True
    peaks = summary["edf_peak_command_fraction"]
    assert list(peaks) == ["EDF_FR", "EDF_HR", "EDF_FL", "EDF_HL"]
    assert max(peaks.values()) <= 1 + 1e-9 and max(peaks.values()) > 0.99
    assert summary["edf_max_wrench_error"] <= 1e-6
    with np.load(out / "solution.npz") as sol:
        assert sol["edf_thrust_body_N"].shape == (sol["times_s"].size, 4, 3)


def _run(controller, steps: int, **env_kwargs) -> tuple[WairHuskyEnv, list[np.ndarray], list]:
    env = WairHuskyEnv(**env_kwargs)
    obs, _ = env.reset(seed=3)
    controller.reset(env)
    qpos, infos = [], []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(controller.act(obs, env))
        qpos.append(env.data.qpos.copy())
        infos.append(info)
        if term or trunc:
            break
    return env, qpos, infos


def test_collocation_in_the_edf_env_gives_the_wrench_envs_episode() -> None:
    # 3 s: the flat run-up and a second of the slope. The EDF env's actions are the allocated
    # vectors rounded to float32, the wrench env's the wrench rounded to float32: the commands
    # differ by round-off, the motions by less than a micrometre.
    _, q_wrench, i_wrench = _run(CollocationController(), 150)
    env, q_edf, i_edf = _run(CollocationController(), 150, action_mode="edf")
    assert env.action_space.shape == (12,) and len(q_edf) == len(q_wrench) == 150
    assert np.max(np.abs(np.array(q_edf) - np.array(q_wrench))) < 1e-6
    for a, b in zip(i_wrench, i_edf, strict=True):
        np.testing.assert_allclose(b["thrust_wrench"], a["thrust_wrench"], atol=1e-4)
        np.testing.assert_allclose(b["edf_command_fraction"], a["edf_command_fraction"],
                                   atol=1e-6)
        assert not a["thrust_saturated"] and not b["thrust_saturated"]


def test_mpc_drives_the_edf_env() -> None:
    ctl = MPCController()
    _, _, infos = _run(ctl, 60, action_mode="edf")
    assert len(infos) == 60 and not infos[-1]["fell"]
    assert len(ctl.stats.solve_times_s) >= 5 and ctl.stats.failures == 0
    assert max(float(i["edf_command_fraction"].max()) for i in infos) > 0.0


def test_edf_actions_stay_within_the_limits_when_the_plan_asks_more() -> None:
    # Weak EDFs and a plan without their limits: the allocation keeps every EDF at or inside
    # its limit, so the env never has to cut a command.
    _, _, infos = _run(CollocationController(), 400, action_mode="edf", thrust_to_weight=0.3)
    fractions = np.array([i["edf_command_fraction"] for i in infos])
    assert fractions.max() <= 1.0 + 1e-6 and fractions.max() > 0.999
    assert not any(i["thrust_saturated"] for i in infos)


def test_edf_action_helpers_refuse_the_other_mode_and_round_inwards() -> None:
    env = WairHuskyEnv(action_mode="edf")
    env.reset(seed=0)
    limit = env.params.max_thrust_per_edf_N
    at_limit = np.tile([limit * 0.6, 0.0, limit * 0.8], (4, 1))
    action = edf_to_action(env, at_limit)
    assert action.dtype == np.float32
    assert np.all(np.linalg.norm(action.reshape(4, 3).astype(float), axis=1) <= 1.0)
    np.testing.assert_allclose(action.reshape(4, 3) * limit, at_limit, rtol=1e-6)
    wrench = np.array([3.0, 0.0, -2.0, 0.0, 0.4, 0.0])
    np.testing.assert_allclose(
        thrust_action(env, wrench).reshape(4, 3) * limit,
        env.allocator.allocate_within_limits(wrench).edf_thrust_N, rtol=1e-6, atol=1e-6,
    )
    with pytest.raises(ValueError, match="need action_mode='edf'"):
        edf_to_action(WairHuskyEnv(), at_limit)
