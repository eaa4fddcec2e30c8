"""A command's output folder or file: one writer at a time, nothing of anyone else's replaced,
and a run's files published together.

:class:`OutputDir` is what a command that writes results into a user-named folder goes through:

- ``open()`` checks the folder before any work: a file, or a path that cannot be created or
  written, is a one-line :class:`OutputDirError`. It then takes ``.lock`` in the folder with
  ``fcntl.flock`` and holds it until ``close()``; a second process on the same folder is refused
  (the lock file names the holder's pid). The operating system releases the lock when the process
  dies, so a killed run never leaves the folder locked: the next run takes the stale file over.
- A folder that holds files is taken only when this command wrote them (its manifest
  :data:`MANIFEST` names the command, or the command's own marker file is there); any other
  folder with files in it is refused unless :data:`OVERWRITE_FLAG`.
- ``check_config(config)`` compares the run's configuration with the one the folder's last run
  recorded (:data:`CONFIG_FILE`). The same configuration is a rerun and may replace its results;
  another one is refused unless :data:`OVERWRITE_FLAG`, naming the first setting that differs.
- Results are written under ``staging`` (a hidden folder inside the output folder, so moves are
  renames on one file system, made when the first file is written). ``commit(config)`` then
  removes the previous run's files (those its manifest lists, nothing else), moves the new ones
  in, config included, and writes the manifest last. A run that fails or is interrupted before
  ``commit`` leaves the previous run's files as they were; its staging folder is removed.
- ``close()`` removes the lock file, the staging folder and the folders ``open()`` created when
  they are still empty: a refused or failed run leaves nothing behind.

:class:`OutputFile` is the same for a command that writes one file: an existing file is replaced
only when the command recognises it as its own output of the same settings (from the file's own
metadata), or with :data:`OVERWRITE_FLAG`; its lock lives in the system's temporary folder, not
beside the user's file.

So a folder never holds one run's configuration beside another run's results, and no command
replaces a file it did not write.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from wair_gym.core.config_hash import to_jsonable
from wair_gym.runs.atomic import atomic_write_json, partial_name, remove_partial_files

CONFIG_FILE = "config.json"
"""The run's configuration, beside its results."""
MANIFEST = "outputs.json"
"""The command that wrote the folder and every file of its last run (relative paths), written
after all of them."""
LOCK_FILE = ".lock"
STAGING_DIR = ".staging"
OVERWRITE_FLAG = "--overwrite"
"""The flag every command takes to replace what it would otherwise refuse to (files it did not
write, results of another configuration)."""
_SHOWN_NAMES = 3
"""Names of foreign files a refusal lists."""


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


def _without(doc: Any, keys: tuple[str, ...]) -> Any:
    """``doc`` without the (dotted) ``keys``."""
    if not isinstance(doc, dict) or not keys:
        return doc
    out = dict(doc)
    for key in keys:
        head, _, rest = key.partition(".")
        if head in out:
            if rest:
                out[head] = _without(out[head], (rest,))
            else:
                del out[head]
    return out


def take_lock(lock: Path, where: str) -> int:
    """Open ``lock`` and hold an exclusive ``flock`` on it (the file names the holder's pid);
    OutputDirError naming ``where`` when it cannot be written or another process holds it."""
    while True:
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
        # The holder removes the file before it lets go: a lock taken on a file no longer
        # there is no lock, so take the one at the path now.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(lock))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def release_lock(fd: int, lock: Path | None = None) -> None:
    """Remove ``lock`` (while still holding it, see :func:`take_lock`), then let it go."""
    if lock is not None:
        with contextlib.suppress(OSError):
            if os.path.samestat(os.fstat(fd), os.stat(lock)):
                lock.unlink()
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


def _make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; return the ones created, deepest first."""
    missing = []
    for p in (folder, *folder.parents):
        if p.exists():
            break
        missing.append(p)
    folder.mkdir(parents=True, exist_ok=True)
    return missing


def _remove_if_empty(folders: list[Path]) -> None:
    for p in folders:  # deepest first
        with contextlib.suppress(OSError):
            p.rmdir()  # only when empty


class _LockedOutput(ABC):
    """What an output file and an output folder share: a path, the flag that named it, a lock
    held from :meth:`open` to :meth:`close`, the folders :meth:`open` created, and use as a
    context manager (which opens it unless it is open already)."""

    def __init__(self, path: str | os.PathLike[str], flag: str = "--out", *,
                 overwrite: bool = False) -> None:
        self.path = Path(path)
        self.flag = flag
        self.overwrite = overwrite
        self._lock_fd: int | None = None
        self._lock_path: Path | None = None
        self._created: list[Path] = []

    @property
    def where(self) -> str:
        return f"{self.flag} {str(self.path)!r}"

    @abstractmethod
    def open(self) -> Self:
        """Check the place and take the lock; OutputDirError when either fails."""

    def _lock(self, lock: Path) -> None:
        self._lock_fd = take_lock(lock, self.where)
        self._lock_path = lock

    def close(self) -> None:
        """Release and remove the lock; remove the folders :meth:`open` made if still empty."""
        if self._lock_fd is not None:
            release_lock(self._lock_fd, self._lock_path)
            self._lock_fd = None
        _remove_if_empty(self._created)
        self._created = []

    def _fail(self, message: str) -> OutputDirError:
        """Close, then the error to raise (nothing of this run stays)."""
        self.close()
        return OutputDirError(message)

    def __enter__(self) -> Self:
        return self if self._lock_fd is not None else self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def file_lock_path(path: Path) -> Path:
    """Where the lock of an output file lives: the system's temporary folder, named by the
    file's real path (so two spellings of one file share it)."""
    key = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:32]
    return Path(tempfile.gettempdir()) / f"wair-gym-{key}.lock"


class OutputFile(_LockedOutput):
    """The output file of one run (a dataset, an export): checked before any work and locked
    while the run writes it; a context manager. The file itself is written atomically by the
    run.

    :param recognise: for an existing file, None when it is this command's own output of the
        same settings (a rerun may replace it), else why not (``"is not a wair-export file"``).
        Without it any existing file is refused unless ``overwrite``.
    :param also: further files the run writes beside it (a summary), checked alike.
    """

    def __init__(self, path: str | os.PathLike[str], flag: str = "--out", *,
                 overwrite: bool = False,
                 recognise: Callable[[Path], str | None] | None = None,
                 also: tuple[tuple[Path, Callable[[Path], str | None] | None], ...] = ()) -> None:
        super().__init__(path, flag, overwrite=overwrite)
        self.recognise = recognise
        self.also = also

    def _refuse_existing(self, path: Path, recognise: Callable[[Path], str | None] | None) -> None:
        if self.overwrite or not (path.exists() or path.is_symlink()):
            return
        if path.is_dir():
            raise OutputDirError(f"{self.flag} {str(path)!r} is a folder, not a file")
        why = "was not written by this command" if recognise is None else recognise(path)
        if why is not None:
            raise OutputDirError(f"{self.flag} {str(path)!r} already exists and {why}; pass "
                                 f"{OVERWRITE_FLAG} to replace it, or choose another file")

    def open(self) -> Self:
        """Check the place and take the lock; OutputDirError when either fails."""
        where = self.where
        if self.path.is_dir():
            raise OutputDirError(f"{where} is a folder, not a file")
        parent = self.path.parent
        if parent.exists() and not parent.is_dir():
            raise OutputDirError(f"{where} cannot be created: {str(parent)!r} is a file")
        if parent.is_dir() and not os.access(parent, os.W_OK | os.X_OK):
            raise OutputDirError(f"{where} is not writable: {str(parent)!r} does not allow it")
        self._refuse_existing(self.path, self.recognise)
        for other, recognise in self.also:
            self._refuse_existing(other, recognise)
        try:
            self._created = _make_folders(parent)
        except OSError as exc:
            raise OutputDirError(f"{where} cannot be created: {exc.strerror or exc}") from exc
        try:
            self._lock(file_lock_path(self.path))
        except OutputDirError:
            self.close()
            raise
        # Left beside it by a writer that was killed (atomic_write's temporaries of this file).
        for p in parent.glob(f".{self.path.name}.partial-*"):
            if partial_name(p.name):
                p.unlink(missing_ok=True)
        return self


class OutputDir(_LockedOutput):
    """The output folder of one run (see the module docstring); a context manager.

    :param path: the folder (created with its parents when missing).
    :param flag: how the user named it, for error messages (e.g. ``--out``).
    :param command: the command writing it (``wair-eval``): recorded in the manifest, and a
        folder with files none of its runs wrote is refused unless ``overwrite``. None: no
        such check (a folder only locked).
    :param marker: the file (or any of the files) that says a folder holds this command's
        results when it is not the manifest (a training run's ``config.yaml``).
    :param overwrite: take a folder of files the command did not write, and replace results of
        another configuration (:data:`OVERWRITE_FLAG`).
    """

    def __init__(self, path: str | os.PathLike[str], flag: str = "--out", *,
                 command: str | None = None, marker: str | tuple[str, ...] = MANIFEST,
                 overwrite: bool = False) -> None:
        super().__init__(path, flag, overwrite=overwrite)
        self.command = command
        self.markers = (marker,) if isinstance(marker, str) else tuple(marker)

    @property
    def staging(self) -> Path:
        """Where the run writes its files until :meth:`commit` (created by the first write)."""
        return self.path / STAGING_DIR

    def _foreign(self) -> str | None:
        """Why the folder's files are not this command's to replace, or None."""
        if self.command is None or self.overwrite or not self.path.is_dir():
            return None
        names = sorted(p.name for p in self.path.iterdir()
                       if p.name not in (LOCK_FILE, STAGING_DIR) and not partial_name(p.name))
        if not names:
            return None
        marker = self.path / MANIFEST
        if self.markers != (MANIFEST,):
            if any((self.path / m).is_file() for m in self.markers):
                return None
        elif marker.is_file():
            try:
                owner = json.loads(marker.read_text()).get("command", self.command)
            except (OSError, ValueError, AttributeError):
                owner = None
            if owner == self.command:  # an older version's manifest names no command
                return None
            if isinstance(owner, str):
                return f"holds the results of {owner}"
        shown = ", ".join(names[:_SHOWN_NAMES]) + (", ..." if len(names) > _SHOWN_NAMES else "")
        return f"holds files no {self.command} run wrote ({shown})"

    def open(self) -> Self:
        """Check the folder and take its lock; OutputDirError when either fails."""
        where = self.where
        if self.path.exists() and not self.path.is_dir():
            raise OutputDirError(f"{where} is a file, not a folder")
        if self.path.is_dir() and not os.access(self.path, os.W_OK | os.X_OK):
            raise OutputDirError(f"{where} is not writable: {str(self.path)!r} does not allow it")
        try:
            self._created = _make_folders(self.path)
        except OSError as exc:
            raise OutputDirError(f"{where} cannot be created: {exc.strerror or exc}") from exc
        try:
            self._lock(self.path / LOCK_FILE)
        except OutputDirError:
            self.close()
            raise
        foreign = self._foreign()
        if foreign is not None:
            raise self._fail(f"{where} {foreign}; pass {OVERWRITE_FLAG} to write into it anyway "
                             "(files of the same names are replaced), or choose another folder")
        try:
            # Left by a run that was killed; what it held never reached the folder proper.
            shutil.rmtree(self.staging, ignore_errors=True)
            remove_partial_files(self.path)
            fd, probe = tempfile.mkstemp(prefix=".probe", dir=self.path)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise self._fail(f"{where} is not writable: {exc.strerror or exc}") from exc
        return self

    def close(self) -> None:
        """Remove an uncommitted staging folder, then as :meth:`_LockedOutput.close`."""
        shutil.rmtree(self.staging, ignore_errors=True)
        super().close()

    def claim(self) -> None:
        """Record that this command writes the folder (its manifest, naming no files yet), for
        a command that writes in place instead of through :meth:`commit`."""
        if self.command is not None and self.markers == (MANIFEST,):
            self._write_manifest(self._manifest_files())

    def _manifest_files(self) -> list[str]:
        try:
            files = json.loads((self.path / MANIFEST).read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError):
            return []
        return [str(f) for f in files] if isinstance(files, list) else []

    def previous_config(self, record: str = CONFIG_FILE, key: str | None = None) -> Any:
        """The configuration of the folder's last run (in the JSON file ``record``, under
        ``key`` when given), or None when there is none."""
        path = self.path / record
        if not path.is_file():
            return None
        try:
            doc = json.loads(path.read_text())
            return doc if key is None else doc.get(key)
        except (OSError, ValueError, AttributeError):
            return {"unreadable": str(path)}

    def check_config(self, config: Any, overwrite: bool | None = None,
                     ignore: tuple[str, ...] = (), record: str = CONFIG_FILE,
                     key: str | None = None) -> None:
        """Refuse a run whose configuration differs from the last run's, unless ``overwrite``
        (None: the folder's own). ``ignore``: keys (dotted for nested ones) that do not change
        the results (the folder's own path, which differs when a results folder was moved; how
        much a solver prints). ``record`` and ``key``: where the last run's is, for a command
        that records it elsewhere than :data:`CONFIG_FILE`."""
        old = self.previous_config(record, key)
        if old is None or (self.overwrite if overwrite is None else overwrite):
            return
        new = to_jsonable(config)
        diff = _first_difference(_without(old, ignore), _without(new, ignore))
        if diff is not None:
            raise OutputDirError(
                f"{self.flag} {str(self.path)!r} holds the results of another configuration "
                f"({diff}); pass {OVERWRITE_FLAG} to replace them, or choose another folder"
            )

    def _previous_outputs(self) -> list[Path]:
        out = []
        for rel in self._manifest_files():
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
        self.staging.mkdir(exist_ok=True)
        atomic_write_json(self.staging / CONFIG_FILE, config)
        new = sorted(
            p.relative_to(self.staging).as_posix() for p in self.staging.rglob("*") if p.is_file()
        )
        previous = self._previous_outputs()
        # The manifest first names both runs' files: a crash from here on leaves no file of
        # either that the next commit would not remove.
        root = self.path.resolve()
        either = sorted({p.relative_to(root).as_posix() for p in previous} | set(new))
        self._write_manifest(either)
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
        self._write_manifest(new)
        shutil.rmtree(self.staging, ignore_errors=True)
        return new

    def _write_manifest(self, files: list[str]) -> None:
        record: dict[str, Any] = {"files": files}
        if self.command is not None:
            record["command"] = self.command
        atomic_write_json(self.path / MANIFEST, record)
