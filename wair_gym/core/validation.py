"""Checks on user input that fail early with a message naming the value and what is allowed."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

Rule = Callable[[str, Any], Any]
"""Checks one value: ``rule(name, value)`` returns the (normalised) value or raises ValueError
whose message starts with ``name``. A config field has one rule, and the command line, a YAML
file and the constructor all check with it under their own name for the value (a flag, a key)."""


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


def integer_rule(low: int, high: int | None = None) -> Rule:
    """An integer in [low, high] (high None: no upper bound)."""

    def rule(name: str, value: Any) -> int:
        # bool is an int subclass, but "epochs: true" in a YAML file is a mistake, not 1 epoch.
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        hb = "inf" if high is None else str(high)
        if value < low or (high is not None and value > high):
            raise ValueError(f"{name} must be an integer in [{low}, {hb}], got {value!r}")
        return int(value)

    return rule


def real_rule(
    low: float | None,
    high: float | None = None,
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> Rule:
    """A finite real number in the interval (see :func:`check_range`)."""

    def rule(name: str, value: Any) -> float:
        if isinstance(value, bool):
            raise ValueError(f"{name} must be a real number, got {value!r}")
        return check_range(
            name, value, low, high, low_inclusive=low_inclusive, high_inclusive=high_inclusive
        )

    return rule


def optional_rule(inner: Rule) -> Rule:
    """None, or a value ``inner`` accepts."""

    def rule(name: str, value: Any) -> Any:
        return None if value is None else inner(name, value)

    return rule


def choice_rule(choices: tuple[str, ...]) -> Rule:
    """One of ``choices``."""

    def rule(name: str, value: Any) -> str:
        return str(check_choice(name, value, choices))

    return rule


def boolean_rule(name: str, value: Any) -> bool:
    """True or false (not 0 or 1)."""
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be true or false, got {value!r}")
    return bool(value)


def mapping_rule(name: str, value: Any) -> dict[str, Any]:
    """A mapping of keyword arguments (keys made strings)."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a mapping of keyword arguments, got {value!r}")
    return {str(k): v for k, v in value.items()}
