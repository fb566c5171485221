"""The sparsity pattern of a host solve: the pinned edge Laplacian, or the pinned LSCM Hessian
`[[L, -C], [C, L]]` on interleaved unknowns `(x_0, y_0, x_1, ...)`, assembled in CSC order.

Every frame of one connectivity has the same pattern (pinned rows and columns keep their zero
entries), so the structure is computed once per pattern: where each term of the matrix lands in
the CSC arrays, so that a frame's matrix is one `bincount` of its weights. The factorizations a
`jaxinterp.solve.HostSolver` keeps for a pattern are the factor cache's (`_factor_cache`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse


def _coo_structure(edges, n, boundary, nxt, prv, lscm: bool) -> tuple[np.ndarray, np.ndarray]:
    """The rows and columns of the matrix's terms, in the order of `_coo_values`."""
    i, j = edges[:, 0].astype(np.int64), edges[:, 1].astype(np.int64)
    d = np.arange(n, dtype=np.int64)
    r, c = np.concatenate([i, j, d]), np.concatenate([j, i, d])
    if not lscm:
        return r, c
    # Unknowns interleaved (x0, y0, x1, y1, ...): H = [[L, -C], [C, L]] per vertex pair.
    b, bn, bp = (x.astype(np.int64) for x in (boundary, nxt, prv))
    rows = [2 * r, 2 * r + 1, 2 * b + 1, 2 * b + 1, 2 * b, 2 * b]
    cols = [2 * c, 2 * c + 1, 2 * bn, 2 * bp, 2 * bn + 1, 2 * bp + 1]
    return np.concatenate(rows), np.concatenate(cols)


def _coo_values(edges, weights, n, n_boundary: int, lscm: bool) -> np.ndarray:
    i, j = edges[:, 0], edges[:, 1]
    diag = np.bincount(i, weights, n) + np.bincount(j, weights, n)
    d = np.concatenate([-weights, -weights, diag])
    if not lscm:
        return d
    # (C x)_b = (x_next - x_prev) / 2: rows (b, y) get +C, rows (b, x) get -C on y.
    half = np.full(n_boundary, 0.5)
    return np.concatenate([d, d, half, -half, -half, half])


class Pattern:
    """The sparsity pattern of one system on one connectivity (LSCM 2V or Laplacian).

    Pinned rows and columns keep their (zero) entries, so the pattern does not depend on the pins:
    every frame of a connectivity has the same one.
    """

    def __init__(self, edges, boundary, nxt, prv, n: int, lscm: bool):
        self.edges, self.boundary, self.nxt, self.prv = (
            np.array(x) for x in (edges, boundary, nxt, prv)
        )
        self.n, self.lscm = n, lscm
        self.size = size = 2 * n if lscm else n
        r, c = _coo_structure(self.edges, n, self.boundary, self.nxt, self.prv, lscm)
        # CSC order: by column, then row; duplicates summed into one slot.
        uniq, slot = np.unique(c * size + r, return_inverse=True)
        self.slot = slot.reshape(-1)
        self.cols, self.rows = np.divmod(uniq, size)
        self.nnz = uniq.size
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(self.cols, minlength=size))])
        self.diag = np.searchsorted(uniq, np.arange(size, dtype=np.int64) * (size + 1))
        upper = self.rows <= self.cols
        self.upper = np.flatnonzero(upper)
        self.upper_indices = self.rows[upper]
        self.upper_indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(self.cols[upper], minlength=size))]
        )
        self.memo: dict[str, object] = {}  # per-backend constants of the pattern

    def matches(self, edges, boundary, nxt, prv, n: int, lscm: bool) -> bool:
        return (
            n == self.n
            and lscm == self.lscm
            and np.array_equal(edges, self.edges)
            and np.array_equal(boundary, self.boundary)
            and np.array_equal(nxt, self.nxt)
            and np.array_equal(prv, self.prv)
        )

    def values(self, weights: np.ndarray, pins: np.ndarray) -> np.ndarray:
        """The CSC values of the pinned matrix (full, both triangles)."""
        d = _coo_values(self.edges, weights, self.n, self.boundary.size, self.lscm)
        data = np.bincount(self.slot, d, self.nnz)
        pinned = np.concatenate([2 * pins, 2 * pins + 1]) if self.lscm else pins
        mask = np.zeros(self.size, dtype=bool)
        mask[pinned] = True
        data[mask[self.rows] | mask[self.cols]] = 0.0
        data[self.diag[pinned]] = 1.0
        return data

    def matrix(self, data: np.ndarray) -> scipy.sparse.csc_matrix:
        return scipy.sparse.csc_matrix(
            (data, self.rows.astype(np.int32), self.indptr.astype(np.int32)),
            shape=(self.size, self.size),
        )

    def upper_matrix(self, data: np.ndarray) -> scipy.sparse.csc_matrix:
        return scipy.sparse.csc_matrix(
            (data[self.upper], self.upper_indices, self.upper_indptr), shape=(self.size,) * 2
        )
