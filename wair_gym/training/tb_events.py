"""A run's TensorBoard log over interruptions: no step of a tag is written twice.

Every training session writes its own event file into the run's ``tb/`` folder. A session that
resumes from a checkpoint at N steps redoes what came after N, so the events an earlier session
wrote past N (steps taken after the checkpoint, lost with that process) would collide with the new
ones. Before the new session writes anything, :func:`set_aside_events` moves them out of the run's
log into ``tb/aborted-<UTC time>/`` (kept, not deleted: TensorBoard shows that folder as a run of
its own). What stays:

* every event at a step below N, and at N itself (the rollout that ended at N, its update and an
  evaluation there belong to the checkpoint), except the tags a session writes when it starts or
  ends (the hyperparameter table, the final evaluation), which the new session writes again;
* ``bc/`` events, which count cloning epochs rather than PPO steps: the cloned policy is kept
  whenever a run resumes;
* nothing at all when the run restarts from scratch (killed before its first checkpoint and
  before a cloned policy was saved).

TensorBoard's own mechanism (a writer's ``purge_step``) only marks the old events as stale for
readers that honour it; here the files themselves hold each step once.
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Iterable
from pathlib import Path

from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
from tensorboard.compat.proto.event_pb2 import Event
from tensorboard.summary.writer.record_writer import RecordWriter

from wair_gym.runs.atomic import atomic_write_bytes

ABORTED_PREFIX = "aborted-"
EVENT_FILE_GLOB = "events.out.tfevents.*"
PPO_INDEPENDENT_PREFIXES: tuple[str, ...] = ("bc/",)
"""Tags whose steps are not PPO steps (cloning epochs)."""
SESSION_PREFIXES: tuple[str, ...] = ("hyperparameters", "eval/final_")
"""Tags a session writes at the step it starts or ends at, so a resumed session rewrites them."""


def _read_events(path: Path) -> list[Event]:
    # A process killed mid-write leaves a truncated last record; the loader stops before it.
    return [Event.FromString(raw) for raw in RawEventFileLoader(str(path)).Load()]


def _encode(events: Iterable[Event]) -> bytes:
    buf = io.BytesIO()
    writer = RecordWriter(buf)
    for event in events:
        writer.write(event.SerializeToString())
    return buf.getvalue()


def _keep(tag: str, step: int, resume_step: int | None) -> bool:
    if resume_step is None:
        return False
    if tag.startswith(PPO_INDEPENDENT_PREFIXES):
        return True
    if tag.startswith(SESSION_PREFIXES):
        return step < resume_step
    return step <= resume_step


def _split(event: Event, resume_step: int | None) -> tuple[Event | None, Event | None]:
    """``(kept, set aside)`` parts of one event; events without summary values stay."""
    if not event.HasField("summary"):
        return event, None
    kept, aside = Event(), Event()
    kept.CopyFrom(event)
    aside.CopyFrom(event)
    for part in (kept, aside):
        del part.summary.value[:]
    for value in event.summary.value:
        target = kept if _keep(value.tag, event.step, resume_step) else aside
        target.summary.value.add().CopyFrom(value)
    return (kept if kept.summary.value else None), (aside if aside.summary.value else None)


def aborted_dir(folder: Path) -> Path:
    """A new ``aborted-<UTC time>`` folder name in ``folder`` (not created)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    for n in range(1, 10_000):
        candidate = folder / (f"{ABORTED_PREFIX}{stamp}" + ("" if n == 1 else f"-{n}"))
        if not candidate.exists():
            return candidate
    raise RuntimeError(f"no free {ABORTED_PREFIX}{stamp} folder name in {str(folder)!r}")


def set_aside_events(tb_dir: str | Path, resume_step: int | None) -> Path | None:
    """Move the events a session resumed at ``resume_step`` rewrites out of the event files in
    ``tb_dir`` (see the module docstring; None: a restart, every event). Returns the folder that
    received them, or None if nothing had to move.

    Each changed file is handled so that a crash at any point leaves either the original file or
    its kept part in ``tb_dir``: the set-aside part is written first (atomically), then the kept
    part is written under a name TensorBoard ignores and renamed over the original.
    """
    tb = Path(tb_dir)
    aborted: Path | None = None
    for path in sorted(tb.glob(EVENT_FILE_GLOB)):
        events = _read_events(path)
        kept: list[Event] = []
        aside: list[Event] = []
        for event in events:
            k, a = _split(event, resume_step)
            if k is not None:
                kept.append(k)
            if a is not None:
                aside.append(a)
        if not aside:
            continue
        if aborted is None:
            aborted = aborted_dir(tb)
            aborted.mkdir(parents=True)
        # The file's header (file_version) first, so the moved part reads as an event file.
        header = [e for e in events if e.HasField("file_version")][:1]
        atomic_write_bytes(aborted / path.name, _encode(header + aside))
        if any(e.HasField("summary") for e in kept):
            staged = atomic_write_bytes(aborted / "kept.partial", _encode(kept))
            os.replace(staged, path)
        else:
            path.unlink()
    return aborted
