"""The numeric factorizations behind `jaxinterp.Cholesky`, one class per backend.

Each `Factor` factors one matrix of a `Pattern` and solves with it. A `recyclable` one can be
refactored in place for new values of the same pattern (QDLDL reuses its AMD ordering,
elimination tree and storage; CHOLMOD its symbolic analysis); the others are made from scratch
for every matrix. `releases_gil` says whether factor and solve run outside the GIL, so that the
frames of a batch can be factored in parallel threads. `n_bytes` is the factor's approximate
memory, which bounds a `HostSolver`'s cache.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg

from ._host_pattern import Pattern

#: What the backends raise for a matrix they cannot factor (QDLDL and cholespy: `ValueError`,
#: SuperLU: `RuntimeError`, CHOLMOD through CVXOPT: `ArithmeticError`).
REFUSALS = (ValueError, RuntimeError, ArithmeticError)


def resolve_backend(name: str) -> str:
    """`"auto"`: QDLDL, else cholespy, else SciPy, whichever is installed first."""
    if name != "auto":
        return name
    for module, backend in (("qdldl", "qdldl"), ("cholespy", "cholespy")):
        try:
            __import__(module)
        except ImportError:
            continue
        return backend
    return "scipy"


class Factor:
    """A numeric factorization of one matrix of a pattern."""

    backend = ""
    #: the factorization can be redone in place for new values of the same pattern
    recyclable = False
    #: factor and solve release the GIL (frames of a batch factor in parallel threads)
    releases_gil = False
    n_bytes = 0

    def __init__(self, pattern: Pattern, data: np.ndarray):
        raise NotImplementedError

    def refactor(self, pattern: Pattern, data: np.ndarray) -> None:
        raise NotImplementedError

    def solve(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class _QDLDL(Factor):
    """QDLDL's LDL^T with AMD ordering; `refactor` reuses the ordering and elimination tree."""

    backend = "qdldl"
    recyclable = True
    releases_gil = True

    def __init__(self, pattern: Pattern, data: np.ndarray):
        import qdldl

        self._upper = pattern.upper_matrix(data)  # its values are overwritten by `refactor`
        try:
            self._solver = qdldl.Solver(self._upper, upper=True)
        except RuntimeError as err:  # a zero pivot (cholespy's message, for the same failure)
            raise ValueError(f"Matrix is not positive definite! (QDLDL: {err})") from err
        size, nnz = pattern.size, pattern.upper.size
        fill = pattern.memo.get("qdldl_fill")
        if not isinstance(fill, int):  # the factor's size is the same for the whole pattern
            fill = pattern.memo["qdldl_fill"] = int(self._solver.factors()[0].nnz)
        # L (values and row indices), the permuted matrix and its map, 13 vectors of size n.
        self.n_bytes = 16 * fill + 24 * nnz + 8 * 13 * size

    def refactor(self, pattern: Pattern, data: np.ndarray) -> None:
        np.take(data, pattern.upper, out=self._upper.data)
        self._solver.update(self._upper, upper=True)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if b.ndim == 1:
            return self._solver.solve(b)
        cols = [self._solver.solve(np.ascontiguousarray(b[:, j])) for j in range(b.shape[1])]
        return np.stack(cols, axis=1)


class _Cholespy(Factor):
    """cholespy: CHOLMOD's simplicial Cholesky, nested-dissection ordering, from scratch."""

    backend = "cholespy"

    def __init__(self, pattern: Pattern, data: np.ndarray):
        from cholespy import CholeskySolverD, MatrixType

        self._solver = CholeskySolverD(
            pattern.size,
            pattern.indptr.astype(np.int32),
            pattern.rows.astype(np.int32),
            data,
            MatrixType.CSC,
        )
        # A rough size: the fill of a 2D mesh's factor is about 10 times the matrix's nonzeros.
        self.n_bytes = 10 * 12 * pattern.nnz

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.array(b, dtype=np.float64, order="C")  # a writable copy
        x = np.zeros_like(b)
        self._solver.solve(b, x)
        return x


class _SuperLU(Factor):
    """SciPy's SuperLU, told that the matrix is symmetric (MMD on A + A^T, diagonal pivots)."""

    backend = "scipy"

    def __init__(self, pattern: Pattern, data: np.ndarray):
        self._lu = scipy.sparse.linalg.splu(
            pattern.matrix(data),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        self.n_bytes = 10 * 12 * pattern.nnz

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(b)


class _CHOLMOD(Factor):
    """CHOLMOD's supernodal Cholesky through CVXOPT (optional: `pip install cvxopt`, GPL)."""

    backend = "cholmod"
    recyclable = True

    def __init__(self, pattern: Pattern, data: np.ndarray):
        from cvxopt import cholmod  # CVXOPT's default options: supernodal

        A = self._lower(pattern, data)
        self._F = cholmod.symbolic(A)
        cholmod.numeric(A, self._F)
        self.n_bytes = 10 * 12 * pattern.nnz

    @staticmethod
    def _lower(pattern: Pattern, data: np.ndarray):
        from cvxopt import spmatrix

        lower = pattern.memo.get("cholmod_lower")
        if not isinstance(lower, np.ndarray):
            lower = pattern.memo["cholmod_lower"] = np.flatnonzero(pattern.rows >= pattern.cols)
        rows, cols = pattern.rows[lower], pattern.cols[lower]
        return spmatrix(data[lower], rows, cols, (pattern.size, pattern.size))

    def refactor(self, pattern: Pattern, data: np.ndarray) -> None:
        from cvxopt import cholmod

        cholmod.numeric(self._lower(pattern, data), self._F)

    def solve(self, b: np.ndarray) -> np.ndarray:
        from cvxopt import cholmod, matrix

        B = matrix(np.array(b, dtype=np.float64, order="F").reshape(b.shape[0], -1))
        cholmod.solve(self._F, B)
        return np.array(B).reshape(b.shape)


BACKENDS: dict[str, type[Factor]] = {
    "qdldl": _QDLDL,
    "cholespy": _Cholespy,
    "scipy": _SuperLU,
    "cholmod": _CHOLMOD,
}
