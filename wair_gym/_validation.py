"""Checks on user input that fail early with a message naming the value and what is allowed."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def check_finite(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise ValueError if it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def check_range(
    name: str,
    value: float,
    low: float | None = None,
    high: float | None = None,
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """Return ``value`` if it lies in the interval, else raise ValueError naming it and the interval."""
    v = check_finite(name, value)
    lo_ok = low is None or (v >= low if low_inclusive else v > low)
    hi_ok = high is None or (v <= high if high_inclusive else v < high)
    if not (lo_ok and hi_ok):
        lb = "-inf" if low is None else f"{low:g}"
        hb = "inf" if high is None else f"{high:g}"
        lbr = "[" if (low is not None and low_inclusive) else "("
        hbr = "]" if (high is not None and high_inclusive) else ")"
        raise ValueError(f"{name} must be in {lbr}{lb}, {hb}{hbr}, got {value!r}")
    return v


def check_positive(name: str, value: float) -> float:
    """Return ``value`` if it is finite and strictly positive."""
    return check_range(name, value, 0.0, None, low_inclusive=False)


def check_choice(name: str, value: object, allowed: Iterable[object]) -> object:
    """Return ``value`` if it is one of ``allowed``, else raise ValueError listing the choices."""
    choices = tuple(allowed)
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")
    return value


def dataclass_from_mapping(cls: type[T], value: Mapping[str, Any] | T | None, what: str) -> T:
    """An instance of the dataclass ``cls`` from a partial mapping of its fields (lists become
    tuples), the instance itself, or None for the defaults. An unknown key is a ValueError naming
    ``what`` and the allowed keys, so a typo never silently drops a setting."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(value) - names  # type: ignore[arg-type]
    if unknown:
        raise ValueError(f"{what} has unknown keys {sorted(unknown)}; allowed: {sorted(names)}")
    items = value.items()  # type: ignore[union-attr]
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in items})
