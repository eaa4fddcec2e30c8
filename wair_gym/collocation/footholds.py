"""Frontal-plane foot placement for the 3-D collocation problem: every stance may land its foot
up to ``CollocationConfig.lateral_foothold_range_m`` across the walk from the gait's planned
foothold, which the hip frontal joints (the HROM's gamma) make possible.

One decision variable per stance (a run of intervals with the foot down) moves the foothold by
dy along (0, 1, -n_y / n_z): across the walk on the foothold's own ground plane (the shift does
not follow the ground over the ramp's crease; footholds near it move on the plane they were
planned on). A swing foot blends the shifts of the stance it lifted from and the one it lands in
linearly in time, so its planned path (and its reach) moves with them.

Every foot sample (a knot or an interval midpoint) reads two of these variables with two weights:
a stance foot (its own, a per-leg zero) with (1, 0), a swing foot (before, after) with
(1 - sigma, sigma). The zero slots are fixed at 0 by bounds and always weighted 0, so a sample
never depends on one variable twice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wair_gym.hrom.dynamics import N_LEGS


@dataclass(frozen=True)
class LateralFootholds:
    """The stances of a horizon and how each foot sample reads their lateral shifts."""

    runs: tuple[tuple[int, int, int], ...]
    """(leg, first interval, last interval) of every stance in the horizon."""
    knot_pairs: np.ndarray
    """(N + 1, 4, 2) the two shift slots each foot reads at each knot."""
    knot_weights: np.ndarray
    """(N + 1, 4, 2) their weights."""
    mid_pairs: np.ndarray
    """(N, 4, 2) the same at the interval midpoints."""
    mid_weights: np.ndarray
    """(N, 4, 2)."""

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def n_slots(self) -> int:
        """Shift slots: one per stance and one zero per leg."""
        return self.n_runs + N_LEGS

    def zero_slot(self, leg: int) -> int:
        return self.n_runs + leg


def stance_runs(interval_stance: np.ndarray) -> list[tuple[int, int, int]]:
    """(leg, first interval, last interval) of every run of stance intervals, leg-major."""
    runs = []
    n = interval_stance.shape[0]
    for leg in range(N_LEGS):
        k = 0
        while k < n:
            if not interval_stance[k, leg]:
                k += 1
                continue
            start = k
            while k < n and interval_stance[k, leg]:
                k += 1
            runs.append((leg, start, k - 1))
    return runs


def lateral_footholds(times_s: np.ndarray, interval_stance: np.ndarray) -> LateralFootholds:
    """The slots and weights of a grid (knot times ``times_s``, stance pattern per interval)."""
    runs = stance_runs(interval_stance)
    n = interval_stance.shape[0]
    n_runs = len(runs)
    mids = 0.5 * (times_s[1:] + times_s[:-1])

    def sample(
        leg: int, t: float, in_run: int | None
    ) -> tuple[tuple[int, int], tuple[float, float]]:
        zero = n_runs + leg
        if in_run is not None:
            return (in_run, zero), (1.0, 0.0)
        before = [r for r, (lg, _, last) in enumerate(runs) if lg == leg and times_s[last + 1] <= t]
        after = [r for r, (lg, first, _) in enumerate(runs) if lg == leg and times_s[first] >= t]
        if before and after:
            a, b = before[-1], after[0]
            t0, t1 = times_s[runs[a][2] + 1], times_s[runs[b][1]]
            sigma = (t - t0) / (t1 - t0)
            return (a, b), (1.0 - sigma, sigma)
        if before or after:
            return ((before[-1] if before else after[0]), zero), (1.0, 0.0)
        return (zero, zero), (0.0, 0.0)

    run_of = np.full((n, N_LEGS), -1)
    for r, (leg, first, last) in enumerate(runs):
        run_of[first : last + 1, leg] = r
    knot_pairs = np.zeros((n + 1, N_LEGS, 2), dtype=int)
    knot_weights = np.zeros((n + 1, N_LEGS, 2))
    mid_pairs = np.zeros((n, N_LEGS, 2), dtype=int)
    mid_weights = np.zeros((n, N_LEGS, 2))
    for leg in range(N_LEGS):
        for j in range(n + 1):
            # At a knot a foot stands on the stance that contains it on either side.
            r = run_of[j, leg] if j < n and run_of[j, leg] >= 0 else (
                run_of[j - 1, leg] if j > 0 and run_of[j - 1, leg] >= 0 else -1
            )
            knot_pairs[j, leg], knot_weights[j, leg] = sample(
                leg, float(times_s[j]), int(r) if r >= 0 else None
            )
        for k in range(n):
            r = run_of[k, leg]
            mid_pairs[k, leg], mid_weights[k, leg] = sample(
                leg, float(mids[k]), int(r) if r >= 0 else None
            )
    return LateralFootholds(tuple(runs), knot_pairs, knot_weights, mid_pairs, mid_weights)


def shift_directions(normals: np.ndarray) -> np.ndarray:
    """(..., 3) the displacement of a foothold per metre across the walk on its ground plane."""
    n = np.asarray(normals, float)
    out = np.zeros(n.shape)
    out[..., 1] = 1.0
    out[..., 2] = -n[..., 1] / n[..., 2]
    return out


def offsets(pairs: np.ndarray, weights: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """(..., 4) lateral shift of each foot for slot values ``slots`` (n_slots,)."""
    return np.sum(weights * slots[pairs], axis=-1)


def shifted_contacts(
    contact_m: np.ndarray,
    foot_centre_knots_m: np.ndarray,
    foot_centre_mids_m: np.ndarray,
    knot_normals: np.ndarray,
    mid_normals: np.ndarray,
    lf: LateralFootholds,
    slots: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(contact_m, foot_centre_knots_m, foot_centre_mids_m) moved by the slot values."""
    d_mid = offsets(lf.mid_pairs, lf.mid_weights, slots)[..., None] * shift_directions(mid_normals)
    d_knot = offsets(lf.knot_pairs, lf.knot_weights, slots)[..., None] * shift_directions(
        knot_normals
    )
    return contact_m + d_mid, foot_centre_knots_m + d_knot, foot_centre_mids_m + d_mid
