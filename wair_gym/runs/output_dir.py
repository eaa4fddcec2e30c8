"""A command's output folder: one writer at a time, and a run's files published together.

:class:`OutputDir` is what a command that writes results into a user-named folder goes through:

- ``open()`` checks the folder before any work: a file, or a path that cannot be created or
  written, is a one-line :class:`OutputDirError`. It then takes ``.lock`` in the folder with
  ``fcntl.flock`` and holds it until ``close()``; a second process on the same folder is refused
  (the lock file names the holder's pid). The operating system releases the lock when the process
  dies, so a killed run never leaves the folder locked.
- ``check_config(config, overwrite)`` compares the run's configuration with the one the folder's
  last run recorded (:data:`CONFIG_FILE`). The same configuration is a rerun and may replace its
  results; another one is refused unless ``overwrite``, naming the first setting that differs.
- Results are written under ``staging`` (a hidden folder inside the output folder, so moves are
  renames on one file system). ``commit(config)`` then removes the previous run's files (those its
  manifest :data:`MANIFEST` lists, nothing else), moves the new ones in, config included, and
  writes the manifest last. A run that fails or is interrupted before ``commit`` leaves the
  previous run's files as they were; its staging folder is removed.

So a folder never holds one run's configuration beside another run's results.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
from abc import ABC, abstractmethod
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from wair_gym.core.config_hash import to_jsonable
from wair_gym.runs.atomic import atomic_write_json

CONFIG_FILE = "config.json"
"""The run's configuration, beside its results."""
MANIFEST = "outputs.json"
"""Every file of the folder's last run (relative paths), written after all of them."""
LOCK_FILE = ".lock"
STAGING_DIR = ".staging"


class OutputDirError(ValueError):
    """A one-line reason the folder cannot take this run."""


def _first_difference(old: Any, new: Any, path: str = "") -> str | None:
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            where = f"{path}.{key}" if path else str(key)
            if key not in old or key not in new:
                return f"{where}: {old.get(key, '(absent)')!r} -> {new.get(key, '(absent)')!r}"
            found = _first_difference(old[key], new[key], where)
            if found:
                return found
        return None
    if old != new:
        return f"{path or 'config'}: {old!r} -> {new!r}"
    return None


def take_lock(lock: Path, where: str) -> int:
    """Open ``lock`` and hold an exclusive ``flock`` on it (the file names the holder's pid);
    OutputDirError naming ``where`` when it cannot be written or another process holds it."""
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputDirError(f"{where} is not writable: {exc.strerror or exc}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise OutputDirError(
            f"{where} is in use by another process (pid {holder}); wait for it or choose "
            "another folder"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def release_lock(fd: int) -> None:
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


class _LockedOutput(ABC):
    """What an output file and an output folder share: a path, the flag that named it, a lock
    held from :meth:`open` to :meth:`close`, and use as a context manager (which opens it unless
    it is open already)."""

    def __init__(self, path: str | os.PathLike[str], flag: str = "--out") -> None:
        self.path = Path(path)
        self.flag = flag
        self._lock_fd: int | None = None

    @abstractmethod
    def open(self) -> Self:
        """Check the place and take the lock; OutputDirError when either fails."""

    def close(self) -> None:
        """Release the lock."""
        if self._lock_fd is not None:
            release_lock(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> Self:
        return self if self._lock_fd is not None else self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class OutputFile(_LockedOutput):
    """The output file of one run (a dataset): checked before any work and locked while the run
    writes it; a context manager. The file itself is written atomically by the run.

    The lock is ``.<name>.lock`` beside the file, so that two runs never write one file at once.
    """

    def open(self) -> Self:
        """Check the place and take the lock; OutputDirError when either fails."""
        where = f"{self.flag} {str(self.path)!r}"
        if self.path.is_dir():
            raise OutputDirError(f"{where} is a folder, not a file")
        parent = self.path.parent
        if parent.exists() and not parent.is_dir():
            raise OutputDirError(f"{where} cannot be created: {str(parent)!r} is a file")
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputDirError(f"{where} cannot be created: {exc.strerror or exc}") from exc
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputDirError(f"{where} is not writable: {str(parent)!r} does not allow it")
        self._lock_fd = take_lock(parent / f".{self.path.name}.lock", where)
        return self


class OutputDir(_LockedOutput):
    """The output folder of one run (see the module docstring); a context manager.

    :param path: the folder (created with its parents when missing).
    :param flag: how the user named it, for error messages (e.g. ``--out``).
    """

    @property
    def staging(self) -> Path:
        """Where the run writes its files until :meth:`commit`."""
        return self.path / STAGING_DIR

    def open(self) -> Self:
        """Check the folder and take its lock; OutputDirError when either fails."""
        where = f"{self.flag} {str(self.path)!r}"
        if self.path.exists() and not self.path.is_dir():
            raise OutputDirError(f"{where} is a file, not a folder")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputDirError(f"{where} cannot be created: {exc.strerror or exc}") from exc
        self._lock_fd = take_lock(self.path / LOCK_FILE, where)
        try:
            # Left by a run that was killed; what it held never reached the folder proper.
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging.mkdir()
            probe = self.staging / ".probe"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            self.close()
            raise OutputDirError(f"{where} is not writable: {exc.strerror or exc}") from exc
        return self

    def close(self) -> None:
        """Remove an uncommitted staging folder and release the lock."""
        shutil.rmtree(self.staging, ignore_errors=True)
        super().close()

    def previous_config(self) -> Any:
        """The configuration of the folder's last run, or None when there is none."""
        path = self.path / CONFIG_FILE
        if not path.is_file():
            return None
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return {"unreadable": str(path)}

    def check_config(self, config: Any, overwrite: bool, ignore: tuple[str, ...] = ()) -> None:
        """Refuse a run whose configuration differs from the last run's, unless ``overwrite``.
        ``ignore``: top-level keys that do not change the results (the folder's own path, which
        differs when a results folder was moved)."""
        old = self.previous_config()
        if old is None or overwrite:
            return
        new = to_jsonable(config)
        if isinstance(old, dict) and isinstance(new, dict):
            old = {k: v for k, v in old.items() if k not in ignore}
            new = {k: v for k, v in new.items() if k not in ignore}
        diff = _first_difference(old, new)
        if diff is not None:
            raise OutputDirError(
                f"{self.flag} {str(self.path)!r} holds the results of another configuration "
                f"({diff}); pass --overwrite to replace them, or choose another folder"
            )

    def _previous_outputs(self) -> list[Path]:
        try:
            files = json.loads((self.path / MANIFEST).read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError):
            return []
        out = []
        for rel in files:
            p = (self.path / str(rel)).resolve()
            # A manifest edited to name files outside the folder is not followed there.
            if self.path.resolve() in p.parents:
                out.append(p)
        return out

    def commit(self, config: Any) -> list[str]:
        """Publish the staged files with ``config`` (see the module docstring); return their
        paths relative to the folder."""
        if self._lock_fd is None:
            raise RuntimeError("OutputDir.commit() before open()")
        atomic_write_json(self.staging / CONFIG_FILE, config)
        new = sorted(
            p.relative_to(self.staging).as_posix() for p in self.staging.rglob("*") if p.is_file()
        )
        previous = self._previous_outputs()
        # The manifest first: a crash from here on leaves no list naming a mix of two runs.
        (self.path / MANIFEST).unlink(missing_ok=True)
        for old in previous:
            old.unlink(missing_ok=True)
            for parent in old.parents:
                if parent == self.path.resolve():
                    break
                with contextlib.suppress(OSError):
                    parent.rmdir()  # only when empty
        # The configuration last: until it is in, the folder holds no configuration at all.
        for rel in sorted(new, key=lambda r: r == CONFIG_FILE):
            dest = self.path / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.staging / rel, dest)
        atomic_write_json(self.path / MANIFEST, {"files": new})
        shutil.rmtree(self.staging, ignore_errors=True)
        return new
