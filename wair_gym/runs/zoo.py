"""The policy zoo: trained policies that ship with the project, ready to try without training.

Each entry is a folder ``policies/<name>/`` at the top of the repository holding

    final_policy.json          the safe artefact's JSON (:mod:`wair_gym.runs.policy_artefact`:
                               architecture, observation normalisation, action bounds, the env id
                               and kwargs it was trained on, the weights' SHA-256)
    final_policy.safetensors   its weights (no code, nothing unpickled)
    card.json                  how it was made: the exact command, the seed, the commit, when
    evaluation.json            the metrics of its evaluation, beside the baselines' on the same
                               seeded episodes, so its numbers have context
    README.md                  the card and the evaluation as a page (written from the two JSONs)

A folder of that form is also what ``wair-eval --policy policies/<name>`` and
``PolicyController("policies/<name>")`` take: it looks like a training run holding only its
final policy's artefact. :func:`load` gives the artefact of one entry by name, :func:`available`
the names. ``policies/add_entry.py`` writes an entry from a finished training run and its
evaluations.

Where the zoo is found: the folder is located relative to this package's source, which works in
a clone (installed editable, or on ``PYTHONPATH``). A wheel or any other non-editable install
does not contain the zoo (the files are not package data); there :func:`zoo_root` raises a
one-line error saying so, and every function takes ``root=`` to point at a copy of the folder.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from wair_gym.runs.policy_artefact import PolicyArtefact

ZOO_FOLDER = "policies"
"""The zoo's folder at the top of the repository."""
POLICY_FILE = "final_policy.json"
"""An entry's artefact JSON: a run folder's final policy's (``run_folder.artefact_path``)."""
WEIGHTS_FILE = "final_policy.safetensors"
"""Its weights (``policy_artefact.weights_path``)."""
CARD_FILE = "card.json"
"""How the entry was made: its command, seed, commit and the files it was copied from."""
EVALUATION_FILE = "evaluation.json"
"""Its evaluation's metrics and the baselines' on the same episodes."""
README_FILE = "README.md"
"""The card and the evaluation as a page."""
ENTRY_FILES: tuple[str, ...] = (POLICY_FILE, WEIGHTS_FILE, CARD_FILE, EVALUATION_FILE, README_FILE)
"""Every file of an entry."""
NAME_PATTERN = re.compile(r"[a-z0-9]+(?:-[a-z0-9]+)*")
"""An entry's name: lower-case words joined by hyphens (``robust-2d``)."""

_CLONE = Path(__file__).resolve().parents[2]
"""The folder holding the ``wair_gym`` package this module is part of (a clone's top level)."""


def zoo_root() -> Path:
    """The repository's ``policies/`` folder; a one-line FileNotFoundError when this wair_gym is
    not imported from a clone (a non-editable install has no zoo)."""
    folder = _CLONE / ZOO_FOLDER
    # A clone has pyproject.toml beside the package; site-packages has not.
    if (_CLONE / "pyproject.toml").is_file() and folder.is_dir():
        return folder
    raise FileNotFoundError(
        f"the policy zoo is the {ZOO_FOLDER}/ folder of a wair-gym clone, and this wair_gym "
        f"({str(_CLONE / 'wair_gym')!r}) is not imported from one: a non-editable install does "
        f"not ship it; clone the repository and `pip install -e .` it, or pass root= (or "
        f"wair-eval --policy) a copy of {ZOO_FOLDER}/<name>"
    )


def _root(root: str | os.PathLike[str] | None) -> Path:
    return zoo_root() if root is None else Path(root)


def available(root: str | os.PathLike[str] | None = None) -> tuple[str, ...]:
    """The names of the zoo's entries (folders holding a ``final_policy.json``), sorted."""
    base = _root(root)
    if not base.is_dir():
        raise FileNotFoundError(f"policy zoo {str(base)!r} is not a folder")
    return tuple(
        sorted(
            p.name
            for p in base.iterdir()
            if p.is_dir() and NAME_PATTERN.fullmatch(p.name) and (p / POLICY_FILE).is_file()
        )
    )


def entry_dir(name: str, root: str | os.PathLike[str] | None = None) -> Path:
    """The folder of entry ``name`` (what ``wair-eval --policy`` and ``PolicyController``
    take); a one-line ValueError naming the value and the entries there are."""
    names = available(root)
    if name not in names:
        raise ValueError(f"zoo policy {name!r} is not one of: {', '.join(names) or '(none)'}")
    return _root(root) / name


def load(name: str, root: str | os.PathLike[str] | None = None) -> PolicyArtefact:
    """The policy of entry ``name``, as :func:`~wair_gym.runs.policy_artefact.load_artefact`
    gives it (checked, nothing executed): ``.env_id`` and ``.env_kwargs`` say which environment
    it acts in, ``.env_action(obs)`` is its deterministic action there."""
    from wair_gym.runs.policy_artefact import load_artefact

    return load_artefact(entry_dir(name, root) / POLICY_FILE)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        reason = (str(exc).splitlines() or [""])[0]
        raise ValueError(f"zoo file {str(path)!r} is unreadable ({reason})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"zoo file {str(path)!r} must hold a JSON object")
    return data


def card(name: str, root: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Entry ``name``'s ``card.json``: the command that trained it, its seed, its commit."""
    return _read_json(entry_dir(name, root) / CARD_FILE)


def evaluation(name: str, root: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Entry ``name``'s ``evaluation.json``: per scenario, the metrics of each controller."""
    return _read_json(entry_dir(name, root) / EVALUATION_FILE)
