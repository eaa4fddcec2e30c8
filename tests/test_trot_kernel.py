"""The compiled trot step's own MuJoCo quantities against MuJoCo's functions, and the kernel
cache's package-wide stamp."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from wair_gym._compiled import jit as _jit
from wair_gym.core.terrain import RampConfig
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.gait import kernels as gk
from wair_gym.gait import mj_quantities as mq
from wair_gym.gait.schedule import TrotGait
from wair_gym.gait.vec3 import solve3


@pytest.fixture(scope="module", params=["sagittal", "3d"])
def walking(request: pytest.FixtureRequest) -> WairHuskyEnv:
    """An env 25 control steps into its trot on 10 degrees, with some thrust (state after
    mj_step: positions and velocities one integration step apart, as the controller sees it)."""
    env = WairHuskyEnv(slope_deg=10.0, body_mode=request.param)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(25):
        env.step((0.3 * rng.uniform(-1, 1, env.action_space.shape)).astype(np.float32))
    return env


def test_solve3_matches_lapack_and_flags_singular() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        a = rng.normal(size=(3, 3))
        b = rng.normal(size=3)
        x, ok = solve3(a, b)
        assert ok
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    singular = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 0.0]])
    _, ok = solve3(singular, np.ones(3))
    assert not ok


def test_point_velocity_is_mj_object_velocity(walking: WairHuskyEnv) -> None:
    m, d, idx = walking.model, walking.data, walking.index
    v6 = np.zeros(6)
    a = walking.trot._arrays
    for leg in range(4):
        site = idx.foot_sites[leg]
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, site, v6, 0)
        mine = mq.point_velocity(d.cvel, d.subtree_com, a.body_rootid, m.site_bodyid[site],
                                 d.site_xpos[site])
        np.testing.assert_allclose(mine, v6, atol=1e-12)
    assert np.abs(v6).max() > 1e-3  # the robot really moves


def test_jacobians_and_velocities_of_now_match_mujoco(walking: WairHuskyEnv) -> None:
    """The leg Jacobian block equals mj_jac's; velocities from cdof and the current qvel equal
    mj_jac @ qvel and mj_jacSubtreeCom @ qvel (data.cvel is one integration step older)."""
    m, d, idx = walking.model, walking.data, walking.index
    a = walking.trot._arrays
    cvel_now = mq.body_velocities(d.cdof, d.qvel, a.body_parentid, a.body_dofadr, a.body_dofnum)
    jac = np.zeros((3, m.nv))
    for leg in range(4):
        site = idx.foot_sites[leg]
        body = m.site_bodyid[site]
        point = d.site_xpos[site] + np.array([0.003, -0.002, -0.01])
        mujoco.mj_jac(m, d, jac, None, point, body)
        mine = mq.leg_jacobian(d.xaxis, d.xanchor, a.leg_joints[leg], point)
        np.testing.assert_allclose(mine, jac[:, idx.leg_dof_adr[leg]], atol=1e-12)
        v = mq.point_velocity(cvel_now, d.subtree_com, a.body_rootid, body, point)
        np.testing.assert_allclose(v[3:], jac @ d.qvel, atol=1e-10)
    mujoco.mj_jacSubtreeCom(m, d, jac, idx.torso_body)
    mass = m.body_mass[a.subtree_bodies]
    vel = sum(
        mk * mq.point_velocity(cvel_now, d.subtree_com, a.body_rootid, b, d.xipos[b])[3:]
        for b, mk in zip(a.subtree_bodies, mass, strict=True)
    ) / mass.sum()
    np.testing.assert_allclose(vel, jac @ d.qvel, atol=1e-10)
    # and the stale one differs: the distinction matters
    vel_stale = sum(
        mk * mq.point_velocity(d.cvel, d.subtree_com, a.body_rootid, b, d.xipos[b])[3:]
        for b, mk in zip(a.subtree_bodies, mass, strict=True)
    ) / mass.sum()
    assert np.abs(vel_stale - jac @ d.qvel).max() > 1e-6


@pytest.mark.parametrize("slope_deg", [0.0, 12.0, 30.0])
def test_centre_table_lookup_equals_np_interp(slope_deg: float) -> None:
    a = TrotGait(ramp=RampConfig(slope_deg=slope_deg)).arrays
    rng = np.random.default_rng(2)
    queries = np.concatenate(
        [rng.uniform(a.sigma[0] - 1.0, a.sigma[-1] + 1.0, 3000), a.sigma[::101], a.sigma[-1:]]
    )
    for s in queries:
        x, z, pitch = gk.centre_at(a, float(s))
        assert x == np.interp(s, a.sigma, a.centre_x)
        assert z == np.interp(s, a.sigma, a.centre_z)
        assert -pitch == np.interp(s, a.sigma, a.incl)


def test_kernel_cache_stamp_covers_every_kernel_module(tmp_path, monkeypatch) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("@kernel\ndef f(): pass\n")
    (tmp_path / "sub" / "b.py").write_text("@kernel\ndef g(): pass\n")
    (tmp_path / "plain.py").write_text("x = 1\n")
    monkeypatch.setattr(_jit, "_PACKAGE_DIR", tmp_path)
    _jit.kernel_sources_stamp.cache_clear()
    try:
        before = _jit.kernel_sources_stamp()
        (tmp_path / "plain.py").write_text("x = 2\n")
        _jit.kernel_sources_stamp.cache_clear()
        assert _jit.kernel_sources_stamp() == before  # no kernels there: no recompiles
        (tmp_path / "sub" / "b.py").write_text("@kernel\ndef g(): return 1\n")
        _jit.kernel_sources_stamp.cache_clear()
        assert _jit.kernel_sources_stamp() != before  # a callee changed: every entry is stale
    finally:
        _jit.kernel_sources_stamp.cache_clear()


def test_kernels_still_compile_where_no_cache_folder_is_writable(tmp_path, monkeypatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker))  # no folder can be made below a file
    _jit._writable_cache_dir.cache_clear()
    try:
        assert _jit._writable_cache_dir() is None

        @_jit.kernel
        def twice(x: float) -> float:
            return 2.0 * x

        assert twice(1.5) == 3.0
    finally:
        monkeypatch.undo()
        _jit._writable_cache_dir.cache_clear()


def test_numba_cache_dir_is_honoured(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    _jit._writable_cache_dir.cache_clear()
    try:
        path = _jit.cache_dir()
        assert path.parent == tmp_path / "wair-gym"
        assert path.name == f"kernels-{_jit.kernel_sources_stamp()[:16]}"

        @_jit.kernel
        def thrice(x: float) -> float:
            return 3.0 * x

        assert thrice(2.0) == 6.0
        assert any(path.rglob("*thrice*.nbi"))  # numba's index, in the package's folder
        assert numba_cache_dir_unchanged()
    finally:
        monkeypatch.undo()
        _jit._writable_cache_dir.cache_clear()


def numba_cache_dir_unchanged() -> bool:
    """The package sets numba's cache folder only while it decorates its own kernels."""
    import numba

    return str(_jit.cache_dir()) != numba.config.CACHE_DIR


def test_a_first_compile_ticks_until_it_is_marked_done(tmp_path, monkeypatch, capsys) -> None:
    import time

    ticker = _jit.CompileTicker(interval_s=0.05)
    time.sleep(0.33)
    ticker.stop()
    ticks = capsys.readouterr().err.splitlines()
    assert 2 <= len(ticks) <= 7  # 6 on an idle machine; a loaded one wakes the thread late
    assert all(t.startswith("wair-gym: still compiling (") for t in ticks)
    time.sleep(0.15)
    assert capsys.readouterr().err == ""  # stopped: no more ticks
    # Past its limit a ticker goes quiet by itself.
    quiet = _jit.CompileTicker(interval_s=0.02, limit_s=0.05)
    time.sleep(0.3)
    assert len(capsys.readouterr().err.splitlines()) <= 3
    assert not quiet._thread.is_alive()
    # The first use of an uncompiled installation starts one; marking it compiled stops it.
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    _jit._writable_cache_dir.cache_clear()
    monkeypatch.setattr(_jit, "_notice_start", None)
    monkeypatch.setattr(_jit, "_ticker", None)
    try:
        _jit.first_use_notice()
        assert _jit._ticker is not None
        running = _jit._ticker
        _jit.mark_compiled()
        assert _jit._ticker is None and not running._thread.is_alive()
        err = capsys.readouterr().err
        assert "compiling the environment's kernels" in err and "compiled and cached" in err
        monkeypatch.setattr(_jit, "_notice_start", None)
        _jit.first_use_notice()  # compiled now: no notice, no ticker
        assert _jit._ticker is None and capsys.readouterr().err == ""
    finally:
        monkeypatch.undo()
        _jit._writable_cache_dir.cache_clear()


def test_a_kernel_group_of_its_own_recompiles_alone(tmp_path, monkeypatch) -> None:
    (tmp_path / "step.py").write_text("@kernel\ndef f(): pass\n")
    (tmp_path / "terms.py").write_text('KERNEL_GROUP = "terms"\n@kernel\ndef g(): pass\n')
    monkeypatch.setattr(_jit, "_PACKAGE_DIR", tmp_path)
    _jit.kernel_sources_stamp.cache_clear()
    try:
        step, terms = _jit.kernel_sources_stamp(), _jit.kernel_sources_stamp("terms")
        (tmp_path / "terms.py").write_text('KERNEL_GROUP = "terms"\n@kernel\ndef g(): return 1\n')
        _jit.kernel_sources_stamp.cache_clear()
        assert _jit.kernel_sources_stamp() == step  # the step keeps its compiled code
        assert _jit.kernel_sources_stamp("terms") != terms
    finally:
        _jit.kernel_sources_stamp.cache_clear()


def test_the_reward_terms_call_no_kernels_of_the_step() -> None:
    """A group's kernels may call only its own group's (the step's stamp does not cover them)."""
    import ast
    import inspect

    from wair_gym.envs import rewards

    imported = {
        (node.module, alias.name)
        for node in ast.walk(ast.parse(inspect.getsource(rewards)))
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("wair_gym")
        for alias in node.names
    }
    modules = {module for module, _ in imported}
    assert modules <= {"wair_gym._compiled.jit", "wair_gym.envs.reward_config",
                       "wair_gym.core.validation", "wair_gym.envs.step_kernels"}
    # Of the step's module only the declared quantities' type, never a kernel.
    assert {n for m, n in imported if m == "wair_gym.envs.step_kernels"} == {"StepQuantities"}
