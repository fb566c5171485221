"""Host sparse direct solves for symmetric positive-definite systems, behind `jax.pure_callback`.

The systems are given as an edge Laplacian (edges and weights), optionally coupled with the LSCM
area term, with pinned unknowns replaced by the identity. The host assembles the matrix, factors it
(cholespy's sparse Cholesky, or SciPy's SuperLU) and caches the factor by a hash of everything the
matrix depends on, so repeated solves with the same matrix (Local/Global iterations, the backward
pass of `jax.grad`) cost one back-substitution each.
"""

import atexit
import collections
import hashlib
import threading

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import Array, Float, Int

from ._linear_solve import Cholesky


class _FactorCache:
    """A thread-safe least-recently-used map from a matrix's hash to its factorization."""

    def __init__(self) -> None:
        self._items: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key, make, capacity: int, max_bytes: float):
        """The cached value of `key`, or `make()`'s (a `(value, n_bytes)` pair), kept within
        `capacity` items and `max_bytes` (the least recently used go first; the newest stays)."""
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                self.hits += 1
                return self._items[key][0]
        value, n_bytes = make()
        with self._lock:
            self.misses += 1
            self._items[key] = (value, n_bytes)
            total = sum(b for _, b in self._items.values())
            while len(self._items) > 1 and (len(self._items) > capacity or total > max_bytes):
                _, (_, b) = self._items.popitem(last=False)
                total -= b
        return value

    def clear(self):
        with self._lock:
            self._items.clear()
            self.hits = self.misses = 0


CACHE = _FactorCache()
# Free the factors before the interpreter tears down their extension module.
atexit.register(CACHE.clear)


def _backend(name: str) -> str:
    if name != "auto":
        return name
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return "scipy"
    return "cholespy"


def _assemble(edges, weights, n, boundary, nxt, prv, pins, lscm: bool) -> scipy.sparse.csc_matrix:
    i, j = edges[:, 0], edges[:, 1]
    diag = np.bincount(i, weights, n) + np.bincount(j, weights, n)
    rows = [i, j, np.arange(n)]
    cols = [j, i, np.arange(n)]
    data = [-weights, -weights, diag]
    if lscm:
        # Unknowns interleaved (x0, y0, x1, y1, ...): H = [[L, -C], [C, L]] per vertex pair.
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        d = np.concatenate(data)
        rows = [2 * r, 2 * r + 1]
        cols = [2 * c, 2 * c + 1]
        data = [d, d]
        half = np.full(boundary.shape, 0.5)
        # (C x)_b = (x_next - x_prev) / 2: rows (b, y) get +C, rows (b, x) get -C on y.
        rows += [2 * boundary + 1, 2 * boundary + 1, 2 * boundary, 2 * boundary]
        cols += [2 * nxt, 2 * prv, 2 * nxt + 1, 2 * prv + 1]
        data += [half, -half, -half, half]
        size = 2 * n
        pinned = np.concatenate([2 * pins, 2 * pins + 1])
    else:
        size = n
        pinned = pins
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    d = np.concatenate(data)
    mask = np.zeros(size, dtype=bool)
    mask[pinned] = True
    d = np.where(mask[r] | mask[c], 0.0, d)
    r = np.concatenate([r, pinned])
    c = np.concatenate([c, pinned])
    d = np.concatenate([d, np.ones(pinned.shape)])
    return scipy.sparse.coo_matrix((d, (r, c)), shape=(size, size)).tocsc()


class _Factor:
    def __init__(self, A: scipy.sparse.csc_matrix, backend: str):
        self.backend = backend
        if backend == "cholespy":
            from cholespy import CholeskySolverD, MatrixType

            A.sort_indices()
            self._solver = CholeskySolverD(
                A.shape[0],
                A.indptr.astype(np.int32),
                A.indices.astype(np.int32),
                A.data.astype(np.float64),
                MatrixType.CSC,
            )
        else:
            self._lu = scipy.sparse.linalg.splu(A)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.backend == "cholespy":
            b = np.array(b, dtype=np.float64, order="C")  # a writable copy
            x = np.zeros_like(b)
            self._solver.solve(b, x)
            return x
        return self._lu.solve(b)


def _host(edges, weights, pins, boundary, nxt, prv, b, *, n, lscm, options: Cholesky):
    # Under `vmap` (method "expand_dims") unbatched arguments carry leading axes of size 1.
    edges = np.asarray(edges).reshape(-1, 2)
    boundary, nxt, prv = (np.asarray(x).reshape(-1) for x in (boundary, nxt, prv))
    weights = np.asarray(weights, dtype=np.float64)
    pins = np.asarray(pins)
    b = np.asarray(b, dtype=np.float64)
    batch = np.broadcast_shapes(weights.shape[:-1], pins.shape[:-1], b.shape[:-2])
    wb = np.broadcast_to(weights, batch + weights.shape[-1:]).reshape(-1, weights.shape[-1])
    pb = np.broadcast_to(pins, batch + pins.shape[-1:]).reshape(-1, pins.shape[-1])
    b = np.broadcast_to(b, batch + b.shape[-2:])
    bb = b.reshape((-1,) + b.shape[-2:])
    out = np.empty(bb.shape)
    backend = _backend(options.backend)
    # The factor depends on the structure (edges, boundary, size, kind), weights and pins.
    structure = edges.tobytes() + boundary.tobytes() + repr((n, lscm, backend)).encode()
    for k in range(bb.shape[0]):
        content = structure + wb[k].tobytes() + pb[k].tobytes()
        key = hashlib.blake2b(content, digest_size=20).digest()

        def make(k=k):
            A = _assemble(edges, wb[k], n, boundary, nxt, prv, pb[k], lscm)
            # A rough size of the factor: the fill of a 2D mesh's Cholesky factor is about
            # 10 times the matrix's nonzeros (measured with cholespy on our meshes).
            return _Factor(A, backend), 10 * 12 * A.nnz

        factor = CACHE.get(key, make, options.cache_size, options.cache_bytes)
        rhs = bb[k].reshape(-1) if lscm else bb[k]
        x = factor.solve(rhs)
        out[k] = x.reshape(bb[k].shape)
    return out.reshape(b.shape)


def host_spd_solve(
    edges: Int[Array, "E 2"],
    weights: Float[Array, " E"],
    pins: Int[Array, " P"],
    b: Float[Array, "V 2"],
    *,
    n: int,
    options: Cholesky,
    lscm: bool = False,
    boundary: Int[Array, " B"] | None = None,
    boundary_next: Int[Array, " B"] | None = None,
    boundary_prev: Int[Array, " B"] | None = None,
) -> Float[Array, "V 2"]:
    """Solves the pinned system on the host (not differentiable: `spd_solve` wraps it).

    Without `lscm`, the matrix is the edge Laplacian with the `pins` rows and columns replaced by
    the identity, applied to each column of `b`; with `lscm`, it is the pinned LSCM Hessian of
    `jaxinterp._lscm` on the interleaved unknowns `(x_0, y_0, x_1, ...)`.
    """
    empty = jnp.zeros(0, dtype=edges.dtype)
    boundary = empty if boundary is None else boundary
    boundary_next = empty if boundary_next is None else boundary_next
    boundary_prev = empty if boundary_prev is None else boundary_prev

    def callback(edges, weights, pins, boundary, nxt, prv, b):
        return _host(
            edges, weights, pins, boundary, nxt, prv, b, n=n, lscm=lscm, options=options
        ).astype(b.dtype)

    shape = jax.ShapeDtypeStruct(b.shape, b.dtype)
    return jax.pure_callback(
        callback,
        shape,
        edges,
        weights,
        pins,
        boundary,
        boundary_next,
        boundary_prev,
        b,
        vmap_method="expand_dims",
    )
