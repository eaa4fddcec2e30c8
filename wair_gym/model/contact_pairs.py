"""Which foot a MuJoCo contact pair belongs to: the one rule the trot and the contact sensor share."""

from __future__ import annotations

import numpy as np

from wair_gym._compiled.jit import kernel


@kernel
def foot_ground_pair(
    leg_of_geom: np.ndarray, is_ground: np.ndarray, geom1: int, geom2: int
) -> tuple[int, bool]:
    """(leg, foot_is_geom1) of a contact between a foot geom and the ground, or (-1, False) for
    any other pair. ``leg_of_geom`` (ngeom,) is each geom's leg or -1, ``is_ground`` (ngeom,)
    marks the ground's geoms."""
    if leg_of_geom[geom1] >= 0 and is_ground[geom2]:
        return leg_of_geom[geom1], True
    if leg_of_geom[geom2] >= 0 and is_ground[geom1]:
        return leg_of_geom[geom2], False
    return -1, False
