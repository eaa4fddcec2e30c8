"""Compiled kernels: the per-control-step arithmetic of the trot, the contacts and the thrusters.

A control step of the sagittal Husky is about 0.2-0.3 ms of MuJoCo physics; the controller and
the environment around it do a few hundred small-vector operations per step, which in NumPy cost
a microsecond or more each. The hot paths are therefore written as scalar loops compiled by
numba. Each kernel is the only implementation of what it computes: the Python classes call it,
so the tests of those classes test the compiled code.

Compiled code is cached on disk (beside the sources, or in numba's user cache directory when
that is read-only), so only the first import on a machine pays the compile time. Kernels call
kernels of other modules and numba inlines them, but numba's cache checks only the caller's own
source file; here every kernel's cache entry is stamped with the contents of all the package's
kernel modules instead, so editing any of them recompiles all, and a stale entry never runs.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from numba import njit
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    InTreeCacheLocator,
    UserWideCacheLocator,
)

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE_DIR = Path(__file__).resolve().parent
_MARKER = b"@kernel"
_OPTIONS: dict[str, Any] = {"nogil": True}
"""numba's compile options for every kernel (part of the cache stamp: changing them recompiles)."""


@functools.cache
def kernel_sources_stamp() -> str:
    """SHA-256 of the package's modules that define kernels (paths and contents) and of the
    compile options."""
    digest = hashlib.sha256(repr(sorted(_OPTIONS.items())).encode())
    for path in sorted(_PACKAGE_DIR.rglob("*.py")):
        text = path.read_bytes()
        if _MARKER in text and path.name != "_jit.py":
            digest.update(path.relative_to(_PACKAGE_DIR).as_posix().encode())
            digest.update(text)
    return digest.hexdigest()


class _PackageStamp:
    def get_source_stamp(self) -> str:
        return kernel_sources_stamp()


class _InTreeLocator(_PackageStamp, InTreeCacheLocator):
    """numba's ``__pycache__`` locator, with the package-wide stamp."""


class _UserWideLocator(_PackageStamp, UserWideCacheLocator):
    """numba's user-cache-folder locator (read-only installs), with the package-wide stamp."""


class _PackageCacheImpl(CompileResultCacheImpl):
    _locator_classes = [_InTreeLocator, _UserWideLocator]  # noqa: RUF012 (numba's own layout)


class _PackageFunctionCache(FunctionCache):
    _impl_class = _PackageCacheImpl


def kernel(fn: F | None = None, *, signature: str | None = None) -> Any:
    """Compile ``fn`` with numba (nopython mode, ``_OPTIONS``, cached with the package-wide
    stamp, no fast-math so that results equal the IEEE arithmetic of the NumPy code they
    replace). Use as ``@kernel``, or as ``@kernel(signature="...")`` to compile one signature
    only: for small helpers that callers pass constants to, which numba would otherwise compile
    once per constant value."""
    if fn is None:
        return functools.partial(kernel, signature=signature)
    dispatcher = njit(**_OPTIONS)(fn)
    # What njit(cache=True) does, with the cache class that stamps entries package-wide. Where
    # neither the package folder nor a user cache folder is writable numba refuses to cache
    # (RuntimeError): then every process compiles instead of the import failing.
    with contextlib.suppress(RuntimeError):
        dispatcher._cache = _PackageFunctionCache(fn)
    if signature is not None:
        dispatcher.compile(signature)  # from the cache when it is there
        dispatcher.disable_compile()  # callers' arguments convert to it
    return dispatcher
