"""Smoothness of a plan's forces: knot-to-knot zigzags of the GRFs inside each stance and of the
thrust wrench over the horizon (runs of alternating second differences, :func:`alternation_run`),
and the GRFs' largest second difference inside a stance.
"""

from __future__ import annotations

import numpy as np

from wair_gym.collocation.result import CollocationResult
from wair_gym.hrom.dynamics import N_LEGS


def alternation_run(values: np.ndarray, threshold: float) -> int:
    """Longest run of consecutive sign alternations of the second differences of ``values`` (1-D)
    where both exceed ``threshold``.

    A knot-to-knot zigzag of amplitude A adds +-4A to the second differences, so they alternate
    even on a steep trend: a zigzag over n knots scores n - 3, a smooth signal 0, a single kink or
    step at most 2."""
    d = np.diff(np.asarray(values, float), n=2)
    alt = (d[1:] * d[:-1] < 0.0) & (np.minimum(np.abs(d[1:]), np.abs(d[:-1])) > threshold)
    best = run = 0
    for a in alt:
        run = run + 1 if a else 0
        best = max(best, run)
    return best


def _stance_runs(result: CollocationResult, leg: int) -> list[np.ndarray]:
    """Knot indices of each stance of ``leg`` (a run of intervals with the leg in stance)."""
    st = result.interval_stance[:, leg]
    runs, k = [], 0
    while k < result.n_intervals:
        if not st[k]:
            k += 1
            continue
        start = k
        while k < result.n_intervals and st[k]:
            k += 1
        runs.append(np.arange(start, k + 1))
    return runs


def grf_max_alternation_run(result: CollocationResult, threshold_N: float) -> int:
    """Longest zigzag (see :func:`alternation_run`) of any GRF component inside one stance."""
    worst = 0
    for leg in range(N_LEGS):
        for knots in _stance_runs(result, leg):
            for c in range(result.body.ng):
                worst = max(worst, alternation_run(result.grf_N[knots, leg, c], threshold_N))
    return worst


def thrust_max_alternation_run(
    result: CollocationResult, threshold_N: float, threshold_Nm: float
) -> int:
    """Longest zigzag of any thrust-wrench component over the horizon."""
    u, body = result.thrust_wrench, result.body
    return max(
        [alternation_run(u[:, i], threshold_N) for i in body.force_idx]
        + [alternation_run(u[:, i], threshold_Nm) for i in body.moment_idx]
    )


def grf_second_difference_N(result: CollocationResult) -> float:
    """Largest |f_{j+1} - 2 f_j + f_{j-1}| of a foot's knot GRFs inside one stance, N."""
    worst = 0.0
    for leg in range(N_LEGS):
        for knots in _stance_runs(result, leg):
            f = result.grf_N[knots, leg]
            if len(f) >= 3:
                worst = max(worst, float(np.max(np.abs(f[2:] - 2 * f[1:-1] + f[:-2]))))
    return worst


ZIGZAG_THRESHOLD_N = 0.5
"""Step size below which a sign change of a force's knot-to-knot step is not counted, N."""
ZIGZAG_THRESHOLD_NM = 0.05
"""The same for the thrust moment, N m."""
