"""Reading a run's TensorBoard event files back (shared by the training tests)."""

from __future__ import annotations

import itertools
from collections import defaultdict
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def event_files(tb_dir: str | Path) -> list[Path]:
    """The event files directly in ``tb_dir``, in the order they were started (first wall time)."""
    files = list(Path(tb_dir).glob("events.out.tfevents.*"))
    return sorted(files, key=lambda f: (_first_wall_time(f), f.name))


def accumulator(path: Path) -> EventAccumulator:
    """One event file's contents, every event kept."""
    # Without purging: a step written twice must show up twice, not be hidden by the reader.
    acc = EventAccumulator(
        str(path), size_guidance={"scalars": 0, "tensors": 0}, purge_orphaned_data=False
    )
    acc.Reload()
    return acc


def _first_wall_time(path: Path) -> float:
    try:
        return float(accumulator(path).FirstEventTimestamp())
    except ValueError:  # an empty file
        return float("inf")


def scalars(tb_dir: str | Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag's ``(step, value)`` pairs over the folder's event files, files in the
    order they were started and events in the order written."""
    out: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for f in event_files(tb_dir):
        acc = accumulator(f)
        for tag in acc.Tags()["scalars"]:
            out[tag].extend((e.step, e.value) for e in acc.Scalars(tag))
    return dict(out)


def scalar_steps(tb_dir: str | Path) -> dict[str, list[int]]:
    """Every scalar tag's steps, as :func:`scalars` orders them."""
    return {tag: [s for s, _ in pairs] for tag, pairs in scalars(tb_dir).items()}


def assert_steps_increase(tb_dir: str | Path) -> dict[str, list[int]]:
    """Every scalar tag's steps strictly increase across the run's event files (so none appears
    twice); returns them."""
    steps = scalar_steps(tb_dir)
    assert steps, f"no scalars in {tb_dir}"
    for tag, s in steps.items():
        assert all(a < b for a, b in itertools.pairwise(s)), (tag, s)
    return steps
