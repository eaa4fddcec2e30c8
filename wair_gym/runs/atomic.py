"""Atomic file writes: a result file is either the old one or the complete new one."""

from __future__ import annotations

import io
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wair_gym.core.config_hash import to_jsonable

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()
"""Mode of an ordinary new file; the temporary file would otherwise stay private (0600)."""

PARTIAL_MARK = ".partial-"
"""In the name of every temporary file of :func:`atomic_write`
(``.<name>.partial-<random><suffix>``), so that one left by a killed process is known for what it
is (:func:`remove_partial_files`)."""


def partial_name(name: str) -> bool:
    """Whether ``name`` is that of a temporary file of :func:`atomic_write`."""
    return name.startswith(".") and PARTIAL_MARK in name


def remove_partial_files(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary files a killed writer left in ``folder`` and below (nothing else:
    only names of :func:`atomic_write`'s form); returns them."""
    root = Path(folder)
    if not root.is_dir():
        return []
    removed = []
    for path in root.rglob(f".*{PARTIAL_MARK}*"):
        if path.is_file() and partial_name(path.name):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file in the destination's folder, then rename it
    over ``path`` (atomic on POSIX). The temporary keeps the destination's suffix, since some
    writers (numpy's savez) add a suffix otherwise."""
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}{PARTIAL_MARK}", suffix=dest.suffix,
                               dir=dest.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, _FILE_MODE)
        os.replace(tmp_path, dest)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return dest


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    return atomic_write(path, lambda p: p.write_text(text))


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` (flushed to disk before the rename)."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())

    return atomic_write(path, write)


def atomic_write_json(
    path: str | os.PathLike[str], obj: Any, *, allow_nan: bool = True, sort_keys: bool = True
) -> Path:
    """JSON of ``obj`` (dataclasses and numpy values converted). With ``allow_nan=False`` a NaN
    or infinity is an error (strict JSON has neither): map them to null first."""
    text = json.dumps(to_jsonable(obj), indent=2, sort_keys=sort_keys, allow_nan=allow_nan)
    return atomic_write_bytes(path, (text + "\n").encode())


def atomic_write_report_json(path: str | os.PathLike[str], obj: Any) -> Path:
    """Strict JSON (no NaN) in the mapping's own key order, for human-read summaries."""
    return atomic_write_json(path, obj, allow_nan=False, sort_keys=False)


def atomic_savez(path: str | os.PathLike[str], arrays: dict[str, np.ndarray]) -> Path:
    """Compressed ``.npz`` of ``arrays``."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return atomic_write_bytes(path, buf.getvalue())


def atomic_savefig(fig: Figure, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """A matplotlib figure, in the format its suffix names."""
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", dpi=dpi)
    return atomic_write_bytes(path, buf.getvalue())
