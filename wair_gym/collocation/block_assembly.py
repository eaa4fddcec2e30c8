"""An NLP made of small SX blocks, and its exact derivatives assembled from theirs.

A block (:class:`_Block`) is one SX function of a few decision variables and parameters, repeated
along the horizon by mapping it in an MX graph; the NLP's parameter vector is laid out in named
blocks (:class:`_Params`). The gradient, constraint Jacobian and Lagrangian Hessian IPOPT uses are
built from each block's local exact derivatives (:func:`_block_derivatives`) summed into the global
sparse matrices (:func:`_scatter`): exactly equal to differentiating the whole graph, but small to
build and evaluate. The collocation problem's own blocks are in :mod:`.blocks`, their assembly into
its NLP in :mod:`.transcription`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np


class _Params:
    """Named blocks of the NLP parameter vector (C-order flattening of each block)."""

    def __init__(self, shapes: dict[str, tuple[int, ...]]):
        self.slices: dict[str, slice] = {}
        self.shapes = shapes
        n = 0
        for name, shape in shapes.items():
            size = int(np.prod(shape))
            self.slices[name] = slice(n, n + size)
            n += size
        self.size = n
        self.sym = ca.MX.sym("p", n)

    def index(self, name: str) -> np.ndarray:
        """Indices of the block's entries in the parameter vector, with the block's shape."""
        s = self.slices[name]
        return np.arange(s.start, s.stop).reshape(self.shapes[name])

    def pack(self, values: dict[str, np.ndarray]) -> np.ndarray:
        out = np.zeros(self.size)
        for name, s in self.slices.items():
            v = np.asarray(values[name], float)
            if v.shape != self.shapes[name]:
                raise ValueError(f"parameter {name} has shape {v.shape}, need {self.shapes[name]}")
            out[s] = v.ravel()
        return out


def _gather(sym: ca.MX, idx: np.ndarray) -> ca.MX:
    """Columns of ``sym`` entries: ``idx`` (count, dim) -> MX (dim, count)."""
    idx = np.asarray(idx)
    count = idx.shape[0]
    dim = int(np.prod(idx.shape[1:])) if idx.ndim > 1 else 1
    return ca.reshape(sym[idx.reshape(count, dim).ravel().tolist()], dim, count)


@dataclass(frozen=True)
class _Block:
    """One kind of small NLP piece, repeated ``count`` times along the horizon.

    ``fun(v, p) -> (g_rows, cost)`` is an SX function of the piece's own decision variables ``v``
    (global indices ``v_idx``, shape (count, nv)) and parameters ``p`` (``p_idx``, (count, np)).
    Building the NLP from such pieces keeps every derivative small: the Lagrangian Hessian is
    assembled from each piece's local Hessian instead of being differentiated as one big graph.
    """

    fun: ca.Function
    v_idx: np.ndarray
    p_idx: np.ndarray
    kinds: tuple[str, ...]
    """Kind of each constraint row of all instances, instance-major (sets their bounds)."""
    labels: tuple[tuple[Any, ...], ...]
    """Time-stamped name of each row (kind, knot time, leg or component): lets a later solve on
    a shifted horizon reuse the multipliers of the rows it shares."""

    @property
    def count(self) -> int:
        return int(self.v_idx.shape[0])


def _nonzeros(expr: ca.SX) -> tuple[ca.SX, np.ndarray, np.ndarray]:
    """Structural nonzeros of a sparse SX matrix with their (row, col), column-major."""
    r_list, c_list = expr.sparsity().get_triplet()
    values = ca.vertcat(*expr.nonzeros()) if r_list else ca.SX(0, 1)
    return values, np.array(r_list, dtype=int), np.array(c_list, dtype=int)


@dataclass(frozen=True)
class _BlockDerivatives:
    """A block's local derivative functions and where their nonzeros sit (local indices)."""

    jac: ca.Function
    """(v, p) -> nonzeros of dg/dv."""
    jac_rc: tuple[np.ndarray, np.ndarray]
    grad: ca.Function
    """(v, p) -> nonzeros of d cost / dv."""
    grad_r: np.ndarray
    hess: ca.Function
    """(v, p, sigma, mu) -> nonzeros of triu d^2/dv^2 (sigma cost + mu . g)."""
    hess_rc: tuple[np.ndarray, np.ndarray]


def _block_derivatives(fun: ca.Function) -> _BlockDerivatives:
    v = ca.SX.sym("v", fun.size1_in(0))
    p = ca.SX.sym("p", fun.size1_in(1))
    g, cost = fun(v, p)
    sigma = ca.SX.sym("sigma")
    mu = ca.SX.sym("mu", g.numel())
    jv, jr, jc = _nonzeros(ca.jacobian(g, v))
    gv, gr, _ = _nonzeros(ca.jacobian(cost, v).T)
    hv, hr, hc = _nonzeros(ca.triu(ca.hessian(sigma * cost + ca.dot(mu, g), v)[0]))
    name = fun.name()
    return _BlockDerivatives(
        jac=ca.Function("jac_" + name, [v, p], [jv]),
        jac_rc=(jr, jc),
        grad=ca.Function("grad_" + name, [v, p], [gv]),
        grad_r=gr,
        hess=ca.Function("hess_" + name, [v, p, sigma, mu], [hv]),
        hess_rc=(hr, hc),
    )


def _scatter(
    values: list[ca.MX], rows: list[np.ndarray], cols: list[np.ndarray], shape: tuple[int, int]
) -> ca.MX:
    """Sparse MX matrix summing ``values`` into (rows, cols); duplicates add up."""
    nrow, ncol = shape
    r = np.concatenate(rows).astype(np.int64)
    c = np.concatenate(cols).astype(np.int64)
    keys = c * nrow + r
    uniq, inverse = np.unique(keys, return_inverse=True)
    summation = ca.DM(
        ca.Sparsity.triplet(len(uniq), len(keys), inverse.tolist(), list(range(len(keys)))), 1.0
    )
    nz = ca.mtimes(summation, ca.vertcat(*values))
    # Sorted keys are column-major, the nonzero order of a CasADi sparsity.
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    return ca.MX(sp, nz)
