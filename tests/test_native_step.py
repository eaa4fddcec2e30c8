"""The native step (MuJoCo's C mj_step called from the compiled step) against the bindings:
the layout it reads MjData by, the contact fields, and whole rollouts of every environment."""

from __future__ import annotations

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from wair_gym._compiled import mjnative as native
from wair_gym.envs.wair_husky import WairHuskyEnv


def test_layout_is_found_here() -> None:
    # The CI machine runs the native path; if this fails every env silently takes the slower
    # bindings path, which the rest of the suite would not notice.
    assert native.step_layout() is not None


def test_contact_fields_and_forces_equal_the_bindings_views() -> None:
    layout = native.step_layout()
    assert layout is not None
    model, states = native._probe_states()
    for data in states:
        v = layout.vector(model, data)
        geom, geom1, geom2, efc_address, dim, frame, pos = native.native_contacts(v)
        con = data.contact
        assert data.ncon == geom.shape[0]
        for got, want in ((geom, con.geom), (geom1, con.geom1), (geom2, con.geom2),
                          (efc_address, con.efc_address), (dim, con.dim), (frame, con.frame),
                          (pos, con.pos)):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(native.native_contact_geoms(v), con.geom)
        np.testing.assert_array_equal(native.native_efc_force(v), data.efc_force)
        n = data.warning.number.shape[0]
        np.testing.assert_array_equal(native.native_warning_numbers(v, n), data.warning.number)


def test_native_mj_step_is_mujocos_step() -> None:
    layout = native.step_layout()
    assert layout is not None
    model, _ = native._probe_states()
    a, b = mujoco.MjData(model), mujoco.MjData(model)
    for d in (a, b):
        d.qpos[2], d.qvel[0], d.qvel[7 + 3] = 0.3, 1.0, 2.0  # falls, rolls and bounces
    native.native_mj_step(layout.vector(model, a), 300)
    mujoco.mj_step(model, b, nstep=300)
    assert a.time == b.time
    np.testing.assert_array_equal(a.qpos, b.qpos)
    np.testing.assert_array_equal(a.qvel, b.qvel)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"slope_deg": 10.0},
        {"slope_deg": 30.0, "mu": 0.35},
        {"body_mode": "3d", "mu": 1.0},
        {"leg_mode": "trot_residual", "slope_deg": 15.0},
        {"action_mode": "edf", "slope_deg": 20.0},
    ],
)
def test_native_and_bindings_paths_give_identical_rollouts(kwargs: dict) -> None:
    fast, slow = WairHuskyEnv(**kwargs), WairHuskyEnv(**kwargs)
    assert fast._batch.native
    slow._batch.native = False  # the path taken where the native step is unavailable
    rng = np.random.default_rng(0)
    obs_f, _ = fast.reset(seed=3)
    obs_s, _ = slow.reset(seed=3)
    np.testing.assert_array_equal(obs_f, obs_s)
    for i in range(150):
        a = rng.uniform(-1, 1, fast.action_space.shape).astype(np.float32) if i % 2 else (
            np.zeros(fast.action_space.shape, dtype=np.float32))
        rf, rs = fast.step(a), slow.step(a)
        np.testing.assert_array_equal(rf[0], rs[0])
        assert rf[1:4] == rs[1:4]
        for key, value in rf[4].items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(value, rs[4][key], err_msg=key)
            elif key != "distance_along_slope_m" or not np.isnan(value):
                assert value == rs[4][key], key
        np.testing.assert_array_equal(fast.data.qpos, slow.data.qpos)
        if rf[2] or rf[3]:
            fast.reset(seed=i)
            slow.reset(seed=i)


def test_a_non_finite_action_changes_nothing_on_either_path() -> None:
    for use_native in (True, False):
        env = WairHuskyEnv(slope_deg=10.0)
        if not use_native:
            env._batch.native = False
        env.reset(seed=0)
        before = env.data.qpos.copy(), env.data.ctrl.copy(), env.time_s
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array([0.0, np.nan, 0.0], dtype=np.float32))
        np.testing.assert_array_equal(env.data.qpos, before[0])
        np.testing.assert_array_equal(env.data.ctrl, before[1])
        assert env.time_s == before[2]


def test_the_switch_turns_the_native_step_off() -> None:
    code = (
        "import wair_gym._compiled.mjnative as n, wair_gym.envs.wair_husky as w;"
        "print(n.step_layout() is None, not w.WairHuskyEnv()._batch.native)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, native.ENV_SWITCH: "0"},
        capture_output=True, text=True, check=True,
    )
    assert out.stdout.split() == ["True", "True"]
