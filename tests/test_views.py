"""View tables: arrays handed to kernels by address come back as the same memory, of the same
type and shape; a wrong table is refused before any kernel runs, or raises inside one."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from wair_gym._compiled.views import ViewTable, b1_1, f4_1, f8_1, f8_2, f8_3, i4_1, i8_1, i8_2
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.gait import kernels as gk
from wair_gym.gait import trot_tables as tt


@njit
def _write_through(t: np.ndarray) -> float:
    a, b, c = f8_1(t, 0), f8_2(t, 1), f8_3(t, 2)
    d, e, f, g, h = i8_1(t, 3), i8_2(t, 4), i4_1(t, 5), b1_1(t, 6), f4_1(t, 7)
    a[0] = -1.0
    b[1, 2] = -2.0
    h[1] = 0.5
    return c[1, 2, 3] + d[2] + e[1, 1] + f[2] + (1.0 if g[0] else 0.0) + h[0]


def test_views_are_the_arrays_memory() -> None:
    arrays = [
        np.arange(5.0), np.arange(6.0).reshape(2, 3), np.arange(24.0).reshape(2, 3, 4),
        np.arange(3), np.arange(4).reshape(2, 2), np.arange(3, dtype=np.int32),
        np.array([True, False]), np.array([0.25, 0.0], dtype=np.float32),
    ]
    table = ViewTable(arrays)
    assert len(table) == len(arrays)
    got = _write_through(table.table)
    assert got == 23.0 + 2 + 3 + 2 + 1.0 + 0.25
    # Writes through the views land in the original arrays.
    assert arrays[0][0] == -1.0 and arrays[1][1, 2] == -2.0 and arrays[7][1] == 0.5


@njit
def _as_2d(t: np.ndarray) -> float:
    return f8_2(t, 0)[0, 0]


def test_a_row_read_as_another_type_raises() -> None:
    table = ViewTable([np.arange(4.0)])
    with pytest.raises(TypeError, match="another element type or dimension"):
        _as_2d(table.table)


@pytest.mark.parametrize(
    ("array", "match"),
    [
        (np.arange(4, dtype=np.uint8), "dtype uint8"),
        (np.zeros((2, 2, 2, 2)), "4 dimensions"),
        (np.zeros((4, 4))[:, 1], "C-contiguous"),
        (np.float64(1.0), "numpy array"),
    ],
)
def test_bad_arrays_are_refused_by_position(array: object, match: str) -> None:
    with pytest.raises(ValueError, match=match) as err:
        ViewTable([np.zeros(2), array])  # type: ignore[list-item]
    assert "view 1" in str(err.value)


@njit
def _unpack(t: np.ndarray) -> tuple[gk.GaitArrays, tt.TrotArrays, tt.TrotState]:
    n = gk.GAIT_ARRAYS_LEN
    return (gk.gait_arrays_at(t, 0), tt.trot_arrays_at(t, n),
            tt.trot_state_at(t, n + tt.TROT_ARRAYS_LEN))


def test_named_tuples_of_the_trot_round_trip() -> None:
    env = WairHuskyEnv(body_mode="3d")
    groups = env.trot.kernel_arrays()
    table = ViewTable([a for group in groups for a in group])
    for original, unpacked in zip(groups, _unpack(table.table), strict=True):
        assert type(unpacked) is type(original)
        for name, a, b in zip(original._fields, original, unpacked, strict=True):
            assert b.dtype == a.dtype and b.shape == a.shape, name
            assert np.array_equal(a, b), name
            assert b.ctypes.data == a.ctypes.data, name


def test_env_rebinds_its_tables_when_the_scene_changes() -> None:
    env = WairHuskyEnv(slope_deg=10.0)
    env.reset(seed=0)
    before = env._pre_table.copy()
    env.reset(seed=0, options={"slope_deg": 20.0})
    # A new model and data: every MjData row of the table points elsewhere now.
    assert not np.array_equal(before, env._pre_table)
    addresses = {int(a.ctypes.data) for a in env._pre_views.arrays}
    assert env.data.qpos.ctypes.data in addresses
    env.step(np.zeros(3, dtype=np.float32))
    assert env.data.ctrl.ctypes.data in addresses


@njit
def _two_constants(t: np.ndarray) -> float:
    return f8_1(t, 0)[0] + f8_1(t, 1)[0]


def test_accessors_compile_once_not_once_per_constant_index() -> None:
    table = ViewTable([np.ones(2), np.ones(3)])
    assert _two_constants(table.table) == 2.0
    # Callers pass the table's row numbers as constants; numba would compile a copy of the
    # accessor for each value (a hundred of them in a step) if its signature were open.
    assert len(f8_1.signatures) == 1
    with pytest.raises(TypeError):
        f8_1(table.table.astype(np.int32), 0)
