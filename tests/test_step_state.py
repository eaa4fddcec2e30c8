"""The step's state is named and declared once: every row of the view tables holds the array of
its name, the batch's rows are the robots' arrays, and no config default lives in compiled code."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import wair_gym
from wair_gym.envs.batch import ROW_ARRAYS, STATE_ROWS
from wair_gym.envs.contacts import FootContacts
from wair_gym.envs.step_kernels import (
    POST_FIELDS,
    POST_MJDATA_FIELDS,
    POST_MJMODEL_FIELDS,
    ROBOT_STATE,
    STATE,
    STEP_CONSTANTS,
    Post,
    post_step_views,
)
from wair_gym.envs.vector import WairHuskyVectorEnv
from wair_gym.envs.wair_husky import WairHuskyEnv

_ADDRESS = 0  # a view table row starts with the array's address


def _own_post_arrays(env: WairHuskyEnv) -> dict[str, np.ndarray]:
    """The env's arrays of every post-step field that is not MuJoCo's, by the field's name."""
    sensor, idx = env._contact_sensor, env.index
    return {
        "leg_of_geom": sensor.leg_of_geom, "is_ground": sensor.is_ground,
        "is_torso": env._is_torso_geom, "foot_geoms": sensor.foot_geoms,
        "geom_bodyid": sensor.geom_bodyid, "body_rootid": sensor.body_rootid,
        "thrust_actuators": idx.thrust_actuators, "edf_sites": idx.edf_sites,
        "leg_qpos_adr": env._leg_qpos, "leg_dof_adr": env._leg_dof, "obs_low": env._obs_low64,
        "obs_high": env._obs_high64,
        **{name: env._state[name] for name in POST_FIELDS if name in STATE},
    }


def test_every_post_step_row_holds_the_array_of_its_name() -> None:
    env = WairHuskyEnv(slope_deg=10.0)
    table = env._post_table
    expected = {name: getattr(env.data, name) for name in POST_MJDATA_FIELDS}
    expected.update({name: getattr(env.model, name) for name in POST_MJMODEL_FIELDS})
    expected.update(_own_post_arrays(env))
    assert set(expected) == set(POST_FIELDS)
    for name in POST_FIELDS:
        row = Post[name.upper()]
        assert table[row, _ADDRESS] == expected[name].ctypes.data, name


def test_a_swap_of_two_same_shaped_arrays_is_caught() -> None:
    # xpos-like pairs: the contact flags and the stance feet are both (4,) bool.
    env = WairHuskyEnv(slope_deg=10.0)
    own = _own_post_arrays(env)
    own["stance"], own["in_contact"] = own["in_contact"], own["stance"]
    swapped = post_step_views(env.gait.arrays, env.model, env.data, **own).table
    rows = [Post.STANCE, Post.IN_CONTACT]
    assert not np.array_equal(swapped[rows, _ADDRESS], env._post_table[rows, _ADDRESS])
    with pytest.raises(ValueError, match=r"needs the arrays \['stance'\]"):
        post_step_views(env.gait.arrays, env.model, env.data,
                        **{k: v for k, v in own.items() if k != "stance"})
    with pytest.raises(ValueError, match=r"unknown: \['xipos'\]"):
        post_step_views(env.gait.arrays, env.model, env.data, **own, xipos=env.data.xmat)


def test_the_batch_rows_are_the_robots_arrays() -> None:
    venv = WairHuskyVectorEnv(num_envs=3, slope_deg=10.0)
    for i, robot in enumerate(venv.robots):
        for name in ROW_ARRAYS:
            mine, stacked = getattr(robot, name), venv.batch[name][i]
            assert np.shares_memory(mine, stacked) and mine.shape == stacked.shape, name
        for name in STATE_ROWS:
            mine, stacked = robot._state[name], venv.batch[name][i]
            assert np.shares_memory(mine, stacked) and mine.shape == stacked.shape, name
    venv.robots[1].weights = venv.robots[1].weights.__class__(progress=1.0)
    assert venv.batch["_weights_vec"][1][0] == 1.0 and venv.batch["_weights_vec"][0][0] == 10.0


def test_step_constants_are_filled_by_name() -> None:
    env = WairHuskyEnv(slope_deg=20.0, mu=0.6)
    c = env._constants
    assert c["mu"] == 0.6 and c["slope_rad"] == pytest.approx(np.radians(20.0))
    assert c["frame_skip"] == env.frame_skip and c["dt_s"] == env.dt
    assert c["torso_body"] == env.index.torso_body
    assert len(STEP_CONSTANTS.names) == len(set(STEP_CONSTANTS.names))


def _package_modules() -> list[str]:
    names = ["wair_gym"]
    for info in pkgutil.walk_packages(wair_gym.__path__, "wair_gym."):
        names.append(info.name)
    return names


def test_no_config_default_lives_in_a_compiled_module() -> None:
    """Changing a default must recompile nothing: the kernel cache is stamped with the modules
    that define kernels, so no dataclass with defaults may live in one."""
    offenders = []
    for name in _package_modules():
        if name.endswith("__main__"):
            continue
        module = importlib.import_module(name)
        source = inspect.getsource(module)
        if "@kernel" not in source:
            continue
        for obj in vars(module).values():
            if (
                inspect.isclass(obj) and dataclasses.is_dataclass(obj)
                and obj.__module__ == name
                and any(
                    f.default is not dataclasses.MISSING
                    or f.default_factory is not dataclasses.MISSING
                    for f in dataclasses.fields(obj)
                )
            ):
                offenders.append(f"{name}.{obj.__name__}")
    # RewardWeights is made from the terms' declarations (a weight beside its term): editing a
    # declared weight recompiles the reward terms' group only, never the step.
    assert offenders in ([], ["wair_gym.envs.rewards.RewardWeights"])


def test_every_trot_row_holds_the_mujoco_array_of_its_name() -> None:
    from wair_gym.envs.step_kernels import PRE_MJ
    from wair_gym.gait import trot_tables as tt

    env = WairHuskyEnv(slope_deg=10.0)
    for k, name in enumerate(tt.TrotMj._fields):
        owner = env.model if name in tt.TROT_MJMODEL_FIELDS else env.data
        assert env._pre_table[PRE_MJ + k, _ADDRESS] == getattr(owner, name).ctypes.data, name


def test_every_named_pre_step_row_holds_the_array_of_its_name() -> None:
    from wair_gym.envs.step_kernels import PRE_FIELDS, Pre, pre_step_views

    env = WairHuskyEnv(slope_deg=10.0, leg_mode="trot_residual")
    expected = {
        "pseudo_inverse": env._pseudo_inverse, "ctrl": env.data.ctrl,
        "thrust_ctrl": env._thrust_ctrl, "residual_joints": env._residual_joints,
        "leg_ctrl": env._leg_ctrl,
        **{name: env._state[name] for name in PRE_FIELDS if name in STATE},
    }
    assert set(expected) == set(PRE_FIELDS)
    for name in PRE_FIELDS:
        assert env._pre_table[Pre[name.upper()], _ADDRESS] == expected[name].ctypes.data, name
    # The two actuator id lists are both int64 vectors: a swap is caught by name.
    gait, trot_arrays, trot_state = env.trot.kernel_arrays()
    mj = env.trot.mj_views(env.model, env.data)
    swapped = {**expected, "thrust_ctrl": env._leg_ctrl, "leg_ctrl": env._thrust_ctrl}
    table = pre_step_views(gait, trot_arrays, trot_state, mj, **swapped).table
    assert table[Pre.THRUST_CTRL, _ADDRESS] != env._pre_table[Pre.THRUST_CTRL, _ADDRESS]
    with pytest.raises(ValueError, match=r"needs the arrays \['ctrl'\]"):
        pre_step_views(gait, trot_arrays, trot_state, mj,
                       **{k: v for k, v in expected.items() if k != "ctrl"})


def test_the_state_is_declared_once_and_every_view_follows_it() -> None:
    """Every declared array is allocated with its declared shape and dtype, is a row of the view
    tables of the kernels it names, and the foot contacts' fields are declared state."""
    from wair_gym.envs.step_kernels import PRE_FIELDS, StepQuantities

    env = WairHuskyEnv(slope_deg=10.0, body_mode="3d", leg_mode="trot_residual")
    assert set(env._state) == set(STATE) and len(STATE) == len(ROBOT_STATE)
    dims = {"action": env.action_space.shape[0], "edfs": 4, "legs": 4, "warnings": 4}
    for a in ROBOT_STATE:
        array = env._state[a.name]
        want = tuple(dims[d] if isinstance(d, str) else d for d in a.shape) or (1,)
        assert array.shape == want and array.dtype == np.dtype(a.dtype), a.name
        assert ("pre" in a.kernels) == (a.name in PRE_FIELDS), a.name
        assert ("post" in a.kernels) == (a.name in POST_FIELDS), a.name
        assert ("rewards" in a.kernels) == (a.name in StepQuantities._fields), a.name
    assert set(FootContacts._fields) <= set(STATE)


def test_each_state_name_reaches_its_own_memory_in_the_reward_quantities() -> None:
    """A distinct value written into each declared array of a robot shows up under the same
    name in the quantities the reward terms read, and nowhere else: a swap of two same-shaped
    arrays (the stance feet and the planned ones, say) fails here."""
    venv = WairHuskyVectorEnv(num_envs=2, slope_deg=10.0)
    robot = venv.robots[1]
    names = [a.name for a in ROBOT_STATE if "rewards" in a.kernels]
    written, n_bool = {}, 0
    for k, name in enumerate(names):
        array = robot._state[name]
        # A pattern of its own per name (booleans too: no two arrays hold the same values).
        index = np.arange(array.size).reshape(array.shape)
        if array.dtype == bool:
            array[...] = (index + n_bool) % 2 == 0
            n_bool += 1
        else:
            array[...] = index + 100 * (k + 1)
        written[name] = array.copy()
    assert len({w.tobytes() + w.dtype.str.encode() for w in written.values()}) == len(names)
    q = venv.batch._step_quantities(0, 2)
    for name in names:
        seen = np.asarray(getattr(q, name))
        assert np.array_equal(seen[1].reshape(written[name].shape), written[name]), name
        assert not seen[0].any(), name
