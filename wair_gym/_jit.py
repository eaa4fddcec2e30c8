"""Compiled kernels: the per-control-step arithmetic of the trot, the contacts and the thrusters.

A control step of the sagittal Husky is about 0.2-0.3 ms of MuJoCo physics; the controller and
the environment around it do a few hundred small-vector operations per step, which in NumPy cost
a microsecond or more each. The hot paths are therefore written as scalar loops compiled by
numba. Each kernel is the only implementation of what it computes: the Python classes call it,
so the tests of those classes test the compiled code.

``cache=True`` keeps the machine code beside the sources (or in numba's user cache when that is
read-only), so only the first import on a machine pays the compile time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba (nopython mode, cached, no fast-math so that results equal the
    IEEE arithmetic of the NumPy code they replace)."""
    return njit(cache=True, nogil=True)(fn)  # type: ignore[return-value]
