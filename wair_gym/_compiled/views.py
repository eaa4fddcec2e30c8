"""Arrays handed to kernels by address: one small table instead of dozens of arguments.

numba's dispatcher checks the type of every argument on every call, a fixed cost per array.
An environment step hands its kernels about a hundred arrays (MjModel's and MjData's fixed
buffers, the gait, the trot's parameters and memory), which cost more to hand over than most of
the arithmetic done with them. None of these arrays move while an environment exists, so their
addresses and shapes are gathered once into a :class:`ViewTable` (an int64 array) and the kernels
rebuild the arrays from it with ``numba.carray`` (no copy: the same memory).

Each row records what the array was; the kernel-side accessors (:func:`f8_1` and kin) check that
row against what they return and raise ``TypeError`` on a mismatch, so a table built in a wrong
order fails loudly instead of reading memory as the wrong type. The table keeps references to
its arrays, so the memory cannot be freed while the table lives.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic

from wair_gym._compiled.jit import kernel

KIND_F8 = 1
KIND_I8 = 2
KIND_I4 = 3
KIND_B1 = 4
KIND_F4 = 5
_KIND_OF_DTYPE = {
    np.dtype(np.float64): KIND_F8,
    np.dtype(np.int64): KIND_I8,
    np.dtype(np.int32): KIND_I4,
    np.dtype(np.bool_): KIND_B1,
    np.dtype(np.float32): KIND_F4,
}
MAX_NDIM = 3
# Row layout: address, kind, ndim, shape[0..MAX_NDIM-1].
_ADDRESS, _KIND, _NDIM, _SHAPE = 0, 1, 2, 3
ROW_SIZE = _SHAPE + MAX_NDIM


class ViewTable:
    """The addresses, element kinds and shapes of ``arrays``, in order (see the module).

    Every array must be C-contiguous, of float64, float32, int64, int32 or bool, with at most three
    dimensions; anything else is a ``ValueError`` naming its position.
    """

    def __init__(self, arrays: Iterable[np.ndarray]) -> None:
        self.arrays = tuple(arrays)
        self.table = np.zeros((len(self.arrays), ROW_SIZE), dtype=np.int64)
        for i, a in enumerate(self.arrays):
            if not isinstance(a, np.ndarray):
                raise ValueError(f"view {i} must be a numpy array, got {type(a).__name__}")
            kind = _KIND_OF_DTYPE.get(a.dtype)
            if kind is None:
                allowed = ", ".join(str(d) for d in _KIND_OF_DTYPE)
                raise ValueError(f"view {i} has dtype {a.dtype}; allowed: {allowed}")
            if not 1 <= a.ndim <= MAX_NDIM:
                raise ValueError(f"view {i} has {a.ndim} dimensions; allowed: 1 to {MAX_NDIM}")
            if not a.flags.c_contiguous:
                raise ValueError(f"view {i} (shape {a.shape}) must be C-contiguous")
            self.table[i, _ADDRESS] = a.ctypes.data
            self.table[i, _KIND] = kind
            self.table[i, _NDIM] = a.ndim
            self.table[i, _SHAPE : _SHAPE + a.ndim] = a.shape

    def __len__(self) -> int:
        return len(self.arrays)


@intrinsic
def _address_as_pointer(typingctx, address):
    """An integer address as a ``void *`` (for ``numba.carray``)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@kernel(signature="void(int64[:, ::1], int64, int64, int64)")
def _check(t: np.ndarray, i: int, kind: int, ndim: int) -> None:
    if t[i, _KIND] != kind or t[i, _NDIM] != ndim:
        raise TypeError("a view table row holds another element type or dimension")


@kernel(signature="float64[::1](int64[:, ::1], int64)")
def f8_1(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 1-D float64 array."""
    _check(t, i, KIND_F8, 1)
    return carray(_address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE],), np.float64)


@kernel(signature="float64[:, ::1](int64[:, ::1], int64)")
def f8_2(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 2-D float64 array."""
    _check(t, i, KIND_F8, 2)
    return carray(
        _address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE], t[i, _SHAPE + 1]), np.float64
    )


@kernel(signature="float64[:, :, ::1](int64[:, ::1], int64)")
def f8_3(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 3-D float64 array."""
    _check(t, i, KIND_F8, 3)
    return carray(
        _address_as_pointer(t[i, _ADDRESS]),
        (t[i, _SHAPE], t[i, _SHAPE + 1], t[i, _SHAPE + 2]),
        np.float64,
    )


@kernel(signature="int64[::1](int64[:, ::1], int64)")
def i8_1(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 1-D int64 array."""
    _check(t, i, KIND_I8, 1)
    return carray(_address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE],), np.int64)


@kernel(signature="int64[:, ::1](int64[:, ::1], int64)")
def i8_2(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 2-D int64 array."""
    _check(t, i, KIND_I8, 2)
    return carray(_address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE], t[i, _SHAPE + 1]), np.int64)


@kernel(signature="int32[::1](int64[:, ::1], int64)")
def i4_1(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 1-D int32 array."""
    _check(t, i, KIND_I4, 1)
    return carray(_address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE],), np.int32)


@kernel(signature="boolean[::1](int64[:, ::1], int64)")
def b1_1(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 1-D bool array."""
    _check(t, i, KIND_B1, 1)
    return carray(_address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE],), np.bool_)


@kernel(signature="float32[::1](int64[:, ::1], int64)")
def f4_1(t: np.ndarray, i: int) -> np.ndarray:
    """Row ``i`` of view table ``t`` as a 1-D float32 array."""
    _check(t, i, KIND_F4, 1)
    return carray(_address_as_pointer(t[i, _ADDRESS]), (t[i, _SHAPE],), np.float32)
