"""Settings stamps: the settings a cached artefact (a file or a run's folder) was made with, saved
beside it, so that a cache of many artefacts reuses each one exactly for the settings it depends on.

An artefact ``A`` has its stamp in ``A.settings.json``: its settings and their
:func:`~wair_gym.core.config_hash.config_hash`. A stamp is written *before* the artefact is made, so
an interrupted job is known by its settings when it is resumed or redone.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from wair_gym.core.config_hash import config_hash, to_jsonable
from wair_gym.runs.atomic import atomic_write_json

STAMP_SUFFIX = ".settings.json"


def stamp_path(artefact: Path) -> Path:
    return artefact.with_name(artefact.name + STAMP_SUFFIX)


def read_stamp(path: Path) -> dict[str, Any]:
    """The settings stored in the stamp file ``path`` (ValueError naming it if malformed)."""
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not JSON ({exc})") from exc
    if not isinstance(doc, dict) or not isinstance(doc.get("settings"), dict) \
            or not isinstance(doc.get("hash"), str):
        raise ValueError(f"{path} must be a JSON object with 'settings' (an object) and 'hash'")
    if config_hash(doc["settings"]) != doc["hash"]:
        raise ValueError(f"{path}: its hash {doc['hash']} does not match its settings")
    return dict(doc["settings"])


def write_stamp(artefact: Path, settings: Mapping[str, Any]) -> None:
    atomic_write_json(stamp_path(artefact),
                      {"settings": to_jsonable(dict(settings)), "hash": config_hash(settings)})


def recorded_settings(artefact: Path,
                      fallback: Mapping[str, Any] | None = None) -> dict[str, Any] | None:
    """The settings ``artefact`` was made with: its own stamp's, else ``fallback`` (what the folder
    recorded for artefacts older than stamps), else None (nothing says how it was made)."""
    path = stamp_path(artefact)
    if path.is_file():
        return read_stamp(path)
    return dict(fallback) if fallback is not None else None


def describe_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """``expert_episodes: 30 -> 16, reward_weights: unset -> {...}`` between two settings."""
    parts = []
    for key in [*new, *(k for k in old if k not in new)]:
        if old.get(key) != new.get(key):
            before = "unset" if key not in old else json.dumps(old[key])
            after = "unset" if key not in new else json.dumps(new[key])
            parts.append(f"{key}: {before} -> {after}")
    return ", ".join(parts) or "none"
