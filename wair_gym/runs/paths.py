"""Files a run names stay inside the run: the checks every loader of a run folder goes through.

A run folder may come from someone else, and its manifests (``checkpoints/latest.json``, an
artefact's JSON) name the files to load. A name such as ``../../other/vecnormalize.pkl`` or an
absolute path, or a file that is a symbolic link to elsewhere, would make a loader read (and,
for a pickle, run) a file the run does not hold. So a manifest may name only a bare file name,
and every file is refused unless its real path (symbolic links followed) lies inside the real
run folder; both checks come before anything is opened.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def check_inside(root: str | Path, path: str | Path, what: str) -> Path:
    """``path`` if its real path lies inside the real ``root``; else a one-line ValueError naming
    ``what``, the path and where it leads."""
    base = Path(root).resolve()
    real = Path(path).resolve()
    if real != base and base not in real.parents:
        raise ValueError(f"{what} {str(path)!r} leads outside the run folder {str(root)!r} "
                         f"(to {str(real)!r}); refused")
    return Path(path)


def bare_file_in(folder: str | Path, name: Any, what: str, root: str | Path | None = None) -> Path:
    """``folder / name`` for a bare file name (no folder part, not ``.`` or ``..``) whose real path
    lies inside ``root`` (default ``folder``); else a one-line ValueError naming ``what``."""
    ok = (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name
          and "\\" not in name and "\0" not in name)
    if not ok:
        raise ValueError(f"{what} must be a bare file name inside {str(folder)!r}, got {name!r}; "
                         "refused")
    return check_inside(Path(folder) if root is None else root, Path(folder) / name, what)
