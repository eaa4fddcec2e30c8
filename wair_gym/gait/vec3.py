"""Small vector kernels of the trot step: 3-vectors, 3 x 3 matrices and rotations.

Scalar loops, because NumPy's own operations cost a microsecond or more each on arrays of three
or nine numbers (``@`` goes through BLAS, ``np.linalg.solve`` through LAPACK); :func:`solve3`
pivots as LAPACK's gesv does. A rotation matrix is MuJoCo's ``xmat`` row, (9,) row-major, where a
function does not say (3, 3).
"""

from __future__ import annotations

import math

import numpy as np

from wair_gym._compiled.jit import kernel


@kernel
def pitch_of(rot: np.ndarray) -> float:
    """Pitch (rotation about world +y) of a body rotation matrix (9,) row-major, from its x axis."""
    return math.atan2(-rot[6], rot[0])


@kernel
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@kernel
def mat_vec(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r (9,) row-major times v."""
    out = np.empty(3)
    for i in range(3):
        out[i] = r[3 * i] * v[0] + r[3 * i + 1] * v[1] + r[3 * i + 2] * v[2]
    return out


@kernel
def mat_t_vec(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """r (9,) row-major, transposed, times v."""
    out = np.empty(3)
    for i in range(3):
        out[i] = r[i] * v[0] + r[3 + i] * v[1] + r[6 + i] * v[2]
    return out


@kernel
def mat3_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for (3, 3) arrays (NumPy's matmul would go through BLAS for nine numbers)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


@kernel
def set_mat_t_vec(out: np.ndarray, row: int, r: np.ndarray, x: float, y: float, z: float) -> None:
    """out[row] = r (9,) row-major, transposed, times (x, y, z)."""
    for i in range(3):
        out[row, i] = r[i] * x + r[3 + i] * y + r[6 + i] * z


@kernel
def norm(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@kernel
def solve3(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """Solution of the 3 x 3 system a x = b by Gaussian elimination with partial pivoting (as
    LAPACK's gesv); ok is False when a pivot is exactly zero (singular)."""
    m = a.copy()
    x = b.copy()
    for c in range(3):
        p = c
        for r in range(c + 1, 3):
            if abs(m[r, c]) > abs(m[p, c]):
                p = r
        if m[p, c] == 0.0:
            return x, False
        if p != c:
            for k in range(3):
                m[c, k], m[p, k] = m[p, k], m[c, k]
            x[c], x[p] = x[p], x[c]
        for r in range(c + 1, 3):
            f = m[r, c] / m[c, c]
            for k in range(c, 3):
                m[r, k] -= f * m[c, k]
            x[r] -= f * x[c]
    for c in range(2, -1, -1):
        s = x[c]
        for k in range(c + 1, 3):
            s -= m[c, k] * x[k]
        x[c] = s / m[c, c]
    return x, True


@kernel
def rotation_vector(r: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of a (3, 3) rotation matrix."""
    cos_a = min(max(0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0), -1.0), 1.0)
    angle = math.acos(cos_a)
    v = np.empty(3)
    v[0], v[1], v[2] = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    sn = math.sin(angle)
    if sn < 1e-9:
        return 0.5 * v  # small angles (the near-pi case does not occur in walking)
    return v * (0.5 * angle / sn)
