"""Compiled kernels: the per-control-step arithmetic of the trot, the contacts and the thrusters.

A control step of the sagittal Husky is little MuJoCo physics, while the controller and the
environment around it do a few hundred small-vector operations per step: in NumPy each one pays a
per-call overhead far above its arithmetic, and together they would cost more than the physics
they steer. The hot paths are therefore written as scalar loops compiled by numba. Each kernel
is the only implementation of what it computes: the Python classes call it, so the tests of those
classes test the compiled code.

Compiled code is cached on disk with numba's own cache (``cache=True``), so only the first use
of an installation compiles (long enough that :func:`first_use_notice` says so on the terminal,
and :class:`CompileTicker` every 15 s after that). Kernels call kernels of other
modules and numba compiles the callees into the caller, but numba's cache checks only the
caller's own source file; so the cache lives in a folder named
after a hash of all the package's kernel modules (:func:`cache_dir`): editing any of them starts
a new folder and a stale entry never runs. Modules whose kernels call no others' (the reward
terms) form groups of their own (``KERNEL_GROUP``), so editing them recompiles only them. The folder is under ``NUMBA_CACHE_DIR`` when that is
set, else under the user's cache folder (``XDG_CACHE_HOME`` or ``~/.cache``); folders of older
sources can be deleted. Where it cannot be written, kernels compile uncached in every process.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numba
from numba import njit

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE_DIR = Path(__file__).resolve().parent.parent
"""The package folder: every kernel module below it is part of the cache stamp."""
_MARKER = b"@kernel"
_OPTIONS: dict[str, Any] = {"nogil": True}
"""numba's compile options for every kernel (part of the cache stamp: changing them recompiles)."""


STEP_GROUP = "step"
_GROUP_LINE = re.compile(rb'^KERNEL_GROUP = "(\w+)"', re.MULTILINE)


def _group_of_source(text: bytes) -> str:
    found = _GROUP_LINE.search(text)
    return found.group(1).decode() if found else STEP_GROUP


@functools.cache
def kernel_sources_stamp(group: str = STEP_GROUP) -> str:
    """SHA-256 of the package's modules that define kernels of ``group`` (paths and contents)
    and of the compile options. A module joins a group other than the step's with a line
    ``KERNEL_GROUP = "name"`` before its first kernel; its kernels may call kernels of its own
    group only, and editing it recompiles only that group."""
    digest = hashlib.sha256(repr(sorted(_OPTIONS.items())).encode())
    for path in sorted(_PACKAGE_DIR.rglob("*.py")):
        text = path.read_bytes()
        if _MARKER in text and path != Path(__file__).resolve() and _group_of_source(text) == group:
            digest.update(path.relative_to(_PACKAGE_DIR).as_posix().encode())
            digest.update(text)
    return digest.hexdigest()


def cache_dir(group: str = STEP_GROUP) -> Path:
    """Where the kernels of ``group``'s sources are cached (see the module)."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    if base:
        root = Path(base) / "wair-gym"
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "wair-gym"
    prefix = "kernels" if group == STEP_GROUP else f"{group}-kernels"
    return root / f"{prefix}-{kernel_sources_stamp(group)[:16]}"


@functools.cache
def _writable_cache_dir(group: str = STEP_GROUP) -> Path | None:
    path = cache_dir(group)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return None
    return path


@contextlib.contextmanager
def _numba_cache_dir(path: Path) -> Iterator[None]:
    # numba's cache picks its folder from config.CACHE_DIR (NUMBA_CACHE_DIR) when a function is
    # decorated; set it for the package's kernels only.
    before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(path)
    try:
        yield
    finally:
        numba.config.CACHE_DIR = before


_COMPILED_MARK = "compiled"
_notice_start: float | None = None
TICK_INTERVAL_S = 15.0
"""How often a first compile says it is still at work."""
TICK_LIMIT_S = 600.0
"""The ticks stop after this long even if no step has finished (a process that compiled and
never stepped, or one that stalled elsewhere, should not keep printing)."""


class CompileTicker:
    """Prints ``wair-gym: still compiling (N s)`` on stderr every ``interval_s`` from a daemon
    thread, until :meth:`stop` or ``limit_s``: the first compile takes long enough that a
    terminal that stays silent through it looks hung."""

    def __init__(self, interval_s: float = TICK_INTERVAL_S, limit_s: float = TICK_LIMIT_S) -> None:
        self.interval_s, self.limit_s = float(interval_s), float(limit_s)
        self._stop = threading.Event()
        self._start = time.perf_counter()
        self._thread = threading.Thread(target=self._run, name="wair-gym-compile-ticker",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            elapsed = time.perf_counter() - self._start
            if elapsed > self.limit_s:
                return
            print(f"wair-gym: still compiling ({elapsed:.0f} s)", file=sys.stderr, flush=True)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


_ticker: CompileTicker | None = None
"""The first compile's ticker, while it runs."""


def first_use_notice() -> None:
    """Say on the terminal, once per process, that the kernels are about to be compiled when
    this installation has not compiled them yet (the first step then waits for the compile)."""
    global _notice_start, _ticker
    if _notice_start is not None:
        return
    _notice_start = time.perf_counter()
    path = _writable_cache_dir()
    if path is not None and (path / _COMPILED_MARK).is_file():
        return
    where = f"cached in {path}" if path is not None else "no writable cache folder: uncached"
    print(
        "wair-gym: compiling the environment's kernels on first use (about a minute on 2 "
        f"cores, once per installation; {where})",
        file=sys.stderr, flush=True,
    )
    _ticker = CompileTicker()


def kernels_cached() -> bool:
    """Whether this installation's kernels are compiled and cached already (a first use then
    loads them in about a second instead of compiling them)."""
    path = _writable_cache_dir()
    return path is not None and (path / _COMPILED_MARK).is_file()


def mark_compiled() -> None:
    """Record that this installation's kernels are compiled and cached (after a first step)."""
    global _ticker
    if _ticker is not None:
        _ticker.stop()
        _ticker = None
    path = _writable_cache_dir()
    if path is None or (path / _COMPILED_MARK).is_file():
        return
    with contextlib.suppress(OSError):
        (path / _COMPILED_MARK).write_text("ok\n")
        elapsed = time.perf_counter() - (_notice_start or time.perf_counter())
        print(f"wair-gym: kernels compiled and cached ({elapsed:.0f} s)", file=sys.stderr, flush=True)


def kernel(
    fn: F | None = None, *, signature: str | None = None, inline: bool = False
) -> Any:
    """Compile ``fn`` with numba (nopython mode, ``_OPTIONS``, cached in :func:`cache_dir`, no
    fast-math so that results equal the IEEE arithmetic of the NumPy code they
    replace). Use as ``@kernel``, or as ``@kernel(signature="...")`` to compile one signature
    only: for small helpers that callers pass constants to, which numba would otherwise compile
    once per constant value.

    ``@kernel(inline=True)`` is for the large layers of the step that one kernel calls: numba
    optimises and generates machine code for a callee's whole call tree again inside each
    caller, so every layer between the step and its leaves costs the first compile that tree
    once more; inlined (numba's ``inline="always"``), a layer is compiled as part of its
    caller, which shortens the first compile (``benchmarks/bench_cold_start.py`` measures it).
    Inlining a helper called from many places costs more than it saves, so only
    single-call-site layers are inlined."""
    if fn is None:
        return functools.partial(kernel, signature=signature, inline=inline)
    options = {**_OPTIONS, "inline": "always" if inline else "never"}
    path = _writable_cache_dir(fn.__globals__.get("KERNEL_GROUP", STEP_GROUP))
    if path is None:
        dispatcher = njit(**options)(fn)
    else:
        with _numba_cache_dir(path):
            dispatcher = njit(cache=True, **options)(fn)
    if signature is not None:
        dispatcher.compile(signature)  # from the cache when it is there
        dispatcher.disable_compile()  # callers' arguments convert to it
    return dispatcher
