"""What a plan asks of the four EDFs: its thrust wrench in body axes, the load of the minimum-norm
split among the EDFs, and the thrusts the controllers' allocation within the EDFs' limits would
command along the plan (with the wrench they then miss).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wair_gym.collocation.result import CollocationResult
from wair_gym.core.params import EDF_NAMES
from wair_gym.model.thrusters import ThrustAllocator


def body_frame_wrench(result: CollocationResult, u: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A world wrench ``u`` as (force (3,), moment (3,)) in the body axes of state ``x``, (6,)
    (:meth:`~wair_gym.collocation.body.BodyForm.wrench_body`)."""
    return result.body.wrench_body(x, u)


def _plan_body_wrenches(result: CollocationResult, times_s: np.ndarray) -> np.ndarray:
    """(T, 6) the plan's thrust wrench at ``times_s`` in body axes at the plan's own attitude."""
    model = result.model
    return np.array(
        [body_frame_wrench(result, result.thrust_at(float(t)), result.state_at(float(t), model))
         for t in times_s]
    )


def edf_min_norm_load(result: CollocationResult) -> float:
    """Largest per-EDF thrust over its maximum when every knot's wrench is split among the four
    EDFs by the minimum-norm allocation (<= 1 means that split is realisable)."""
    alloc = ThrustAllocator(result.params)
    body = np.array(
        [body_frame_wrench(result, u, x)
         for u, x in zip(result.thrust_wrench, result.states, strict=True)]
    )
    f = (body @ alloc.pseudo_inverse.T).reshape(-1, len(EDF_NAMES), 3)
    return float(np.linalg.norm(f, axis=2).max() / result.params.max_thrust_per_edf_N)


@dataclass(frozen=True)
class EdfCommands:
    """What the four EDFs are asked for along a plan (see :func:`edf_commands`)."""

    times_s: np.ndarray
    """(T,) the knots and every interval's midpoint."""
    fraction_of_limit: np.ndarray
    """(T, 4) each EDF's thrust norm over its limit, EDF_NAMES order."""
    wrench_error: np.ndarray
    """(T,) largest component of |achieved - planned wrench| (N, N m)."""


def edf_commands(result: CollocationResult) -> EdfCommands:
    """The EDF thrusts the controllers would command along the plan, at its knots and interval
    midpoints: :meth:`~wair_gym.model.thrusters.ThrustAllocator.allocate_within_limits` of the
    planned wrench in body axes at the planned attitude. Its wrench error is where the plan asks
    more than the EDFs make."""
    t = result.times_s
    times = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])]))
    alloc = ThrustAllocator(result.params)
    allocations = [alloc.allocate_within_limits(w) for w in _plan_body_wrenches(result, times)]
    return EdfCommands(
        times,
        np.stack([a.command_fraction(alloc.max_thrust_N) for a in allocations]),
        np.array([np.max(np.abs(a.wrench_error)) for a in allocations]),
    )
