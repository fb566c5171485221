"""Host sparse direct solves for symmetric positive-definite systems, behind `jax.pure_callback`.

The systems are given as an edge Laplacian (edges and weights), optionally coupled with the LSCM
area term, with pinned unknowns replaced by the identity. Every frame of one connectivity has the
same sparsity pattern, so the host keeps two levels of state:

- a `_Pattern` per sparsity pattern (found by comparing the structure arrays, not by hashing
  them): the CSC structure of the matrix and where each term lands in it, so that assembling a
  frame's matrix is one `bincount`, and the recyclable factorizations of that pattern;
- the numeric factorizations of the pattern, keyed by a hash of the matrix's values (weights and
  pins), so repeated solves with one matrix (Local/Global iterations, the backward pass of
  `jax.grad`) cost one back-substitution each. A call whose frames are the previous call's (the
  iterations of Local/Global) is recognized by comparing the arrays, without hashing.

With the default backend, QDLDL (an LDL^T factorization after an AMD ordering), a new matrix of a
known pattern refactors an existing factorization numerically (`qdldl.Solver.update`): its
ordering, elimination tree and storage are reused, which skips about half of the work at 10k
faces. A pattern keeps at most `max(RETAIN, 2 T)` numeric factorizations (T: the most frames one
call has asked for): beyond that the least recently used one is refactored for the new matrix.
The frames of a batched call (`vmap_method="expand_dims"`) are factored and solved in a thread
pool when the backend releases the GIL (QDLDL), so a batch uses every core.
"""

from __future__ import annotations

import atexit
import collections
import concurrent.futures
import hashlib
import os
import threading
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import Array, Float, Int

from ._linear_solve import Cholesky

#: Numeric factorizations a pattern keeps at least (more when one call asks for more frames).
RETAIN = 8
#: Sparsity patterns kept (each with its factorizations); the least recently used go first.
MAX_PATTERNS = 8
#: The frames of a call whose matrices have fewer nonzeros in all are factored and solved in the
#: calling thread (the thread pool's overhead would exceed its gain).
PARALLEL_NNZ = 20_000


def _backend(name: str) -> str:
    if name != "auto":
        return name
    for module, backend in (("qdldl", "qdldl"), ("cholespy", "cholespy")):
        try:
            __import__(module)
        except ImportError:
            continue
        return backend
    return "scipy"


# --------------------------------------------------------------------------------------------------
# assembly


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


class _Pattern:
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
        # numeric factorizations of this pattern: content key -> _Entry, least recent first
        self.entries: collections.OrderedDict[bytes, _Entry] = collections.OrderedDict()
        self.free: list[_Factor] = []  # recyclable factorizations with stale values
        self.recent: list[_Entry] = []  # the frames of the last call (protected from eviction)
        self.max_batch = 1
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

    @property
    def n_entries(self) -> int:
        return len(self.entries) + len(self.free)

    @property
    def n_bytes(self) -> int:
        return sum(e.factor.n_bytes for e in self.entries.values()) + sum(
            f.n_bytes for f in self.free
        )


def _assemble(edges, weights, n, boundary, nxt, prv, pins, lscm: bool) -> scipy.sparse.csc_matrix:
    """The pinned matrix as a SciPy CSC matrix (for tests and benchmarks)."""
    p = _Pattern(edges, boundary, nxt, prv, n, lscm)
    return p.matrix(p.values(np.asarray(weights, dtype=np.float64), np.asarray(pins)))


# --------------------------------------------------------------------------------------------------
# backends


class _Factor:
    """A numeric factorization of one matrix of a pattern."""

    backend = ""
    #: the factorization can be redone in place for new values of the same pattern
    recyclable = False
    #: factor and solve release the GIL (frames of a batch factor in parallel threads)
    releases_gil = False
    n_bytes = 0

    def refactor(self, pattern: _Pattern, data: np.ndarray) -> None:
        raise NotImplementedError

    def solve(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class _QDLDL(_Factor):
    """QDLDL's LDL^T with AMD ordering; `refactor` reuses the ordering and elimination tree."""

    backend = "qdldl"
    recyclable = True
    releases_gil = True

    def __init__(self, pattern: _Pattern, data: np.ndarray):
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

    def refactor(self, pattern: _Pattern, data: np.ndarray) -> None:
        np.take(data, pattern.upper, out=self._upper.data)
        self._solver.update(self._upper, upper=True)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if b.ndim == 1:
            return self._solver.solve(b)
        cols = [self._solver.solve(np.ascontiguousarray(b[:, j])) for j in range(b.shape[1])]
        return np.stack(cols, axis=1)


class _Cholespy(_Factor):
    """cholespy: CHOLMOD's simplicial Cholesky, nested-dissection ordering, from scratch."""

    backend = "cholespy"

    def __init__(self, pattern: _Pattern, data: np.ndarray):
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


class _SuperLU(_Factor):
    """SciPy's SuperLU, told that the matrix is symmetric (MMD on A + A^T, diagonal pivots)."""

    backend = "scipy"

    def __init__(self, pattern: _Pattern, data: np.ndarray):
        self._lu = scipy.sparse.linalg.splu(
            pattern.matrix(data),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        self.n_bytes = 10 * 12 * pattern.nnz

    def solve(self, b: np.ndarray) -> np.ndarray:
        return self._lu.solve(b)


class _CHOLMOD(_Factor):
    """CHOLMOD's supernodal Cholesky through CVXOPT (optional: `pip install cvxopt`, GPL)."""

    backend = "cholmod"
    recyclable = True

    def __init__(self, pattern: _Pattern, data: np.ndarray):
        from cvxopt import cholmod  # CVXOPT's default options: supernodal

        A = self._lower(pattern, data)
        self._F = cholmod.symbolic(A)
        cholmod.numeric(A, self._F)
        self.n_bytes = 10 * 12 * pattern.nnz

    @staticmethod
    def _lower(pattern: _Pattern, data: np.ndarray):
        from cvxopt import spmatrix

        lower = pattern.memo.get("cholmod_lower")
        if not isinstance(lower, np.ndarray):
            lower = pattern.memo["cholmod_lower"] = np.flatnonzero(pattern.rows >= pattern.cols)
        rows, cols = pattern.rows[lower], pattern.cols[lower]
        return spmatrix(data[lower], rows, cols, (pattern.size, pattern.size))

    def refactor(self, pattern: _Pattern, data: np.ndarray) -> None:
        from cvxopt import cholmod

        cholmod.numeric(self._lower(pattern, data), self._F)

    def solve(self, b: np.ndarray) -> np.ndarray:
        from cvxopt import cholmod, matrix

        B = matrix(np.array(b, dtype=np.float64, order="F").reshape(b.shape[0], -1))
        cholmod.solve(self._F, B)
        return np.array(B).reshape(b.shape)


_BACKENDS: dict[str, Callable[[_Pattern, np.ndarray], _Factor]] = {
    "qdldl": _QDLDL,
    "cholespy": _Cholespy,
    "scipy": _SuperLU,
    "cholmod": _CHOLMOD,
}


# --------------------------------------------------------------------------------------------------
# the cache


def _content_key(backend: str, weights: np.ndarray, pins: np.ndarray) -> bytes:
    """A hash of everything a pattern's matrix depends on: the weights and the pins."""
    h = hashlib.blake2b(backend.encode(), digest_size=20)
    h.update(np.ascontiguousarray(weights).data)
    h.update(np.ascontiguousarray(pins).data)
    return h.digest()


class _Entry:
    __slots__ = ("factor", "key", "weights", "pins", "users")

    def __init__(self, factor: _Factor, key: bytes, weights: np.ndarray, pins: np.ndarray):
        self.factor, self.key, self.weights, self.pins = factor, key, weights, pins
        self.users = 0  # solves in progress with this factorization


class _FactorCache:
    """Sparsity patterns and their numeric factorizations, thread-safe.

    Statistics (cumulative until `clear`): `hits` and `misses` (frames whose factorization was
    found or made), `analyses` (factorizations made from scratch: ordering and symbolic analysis
    included), `refactors` (numeric refactorizations reusing a pattern's analysis), `factor_s`
    (seconds spent factoring, summed over threads), `calls` (host calls) and `host_s` (their time).
    """

    def __init__(self) -> None:
        self._patterns: collections.OrderedDict[int, _Pattern] = collections.OrderedDict()
        self._lock = threading.RLock()
        self._reset_stats()

    def _reset_stats(self) -> None:
        self.hits = self.misses = self.analyses = self.refactors = self.calls = 0
        self.factor_s = self.host_s = 0.0

    def clear(self, symbolic: bool = False) -> None:
        """Forgets every numeric factorization (the next solve of any matrix refactors it).

        Recyclable factorizations stay with their pattern, so a later matrix of that pattern is
        refactored without a new symbolic analysis; `symbolic=True` frees those too (all
        memory)."""
        with self._lock:
            for p in self._patterns.values():
                busy = [e for e in p.entries.values() if e.users]
                for e in p.entries.values():
                    if not e.users and e.factor.recyclable and not symbolic:
                        p.free.append(e.factor)
                p.entries = collections.OrderedDict((e.key, e) for e in busy)
                p.recent = []
                if symbolic:
                    p.free.clear()
            if symbolic:
                self._patterns = collections.OrderedDict(
                    (k, p) for k, p in self._patterns.items() if p.entries
                )
            self._reset_stats()

    def pattern(self, edges, boundary, nxt, prv, n: int, lscm: bool) -> _Pattern:
        with self._lock:
            for k, p in self._patterns.items():
                if p.matches(edges, boundary, nxt, prv, n, lscm):
                    self._patterns.move_to_end(k)
                    return p
        p = _Pattern(edges, boundary, nxt, prv, n, lscm)
        with self._lock:
            self._patterns[id(p)] = p
            while len(self._patterns) > MAX_PATTERNS:
                k = next(iter(self._patterns))
                old = self._patterns[k]
                if any(e.users for e in old.entries.values()):
                    break
                del self._patterns[k]
        return p

    @property
    def n_factors(self) -> int:
        return sum(p.n_entries for p in self._patterns.values())

    @property
    def n_bytes(self) -> int:
        return sum(p.n_bytes for p in self._patterns.values())

    def acquire(
        self, p: _Pattern, backend: str, wb: np.ndarray, pb: np.ndarray, options: Cholesky
    ) -> list[_Entry]:
        """The factorizations of the frames `k` with weights `wb[k]` and pins `pb[k]` (made
        where missing, in parallel threads where the backend allows), marked in use: give
        them back with `release`."""
        T = wb.shape[0]
        # unbatched weights and pins under a batch of right-hand sides: one matrix for all
        shared = T > 1 and wb.strides[0] == 0 and pb.strides[0] == 0
        n_keys = 1 if shared else T
        known: dict[int, bytes] = {}
        with self._lock:
            recent = [e for e in p.recent if e.factor.backend == backend]
            for k in range(min(n_keys, len(recent))):
                # the previous call's frame k (Local/Global's next iteration): no hashing
                last = recent[k]
                if (
                    p.entries.get(last.key) is last
                    and np.array_equal(last.weights, wb[k])
                    and np.array_equal(last.pins, pb[k])
                ):
                    known[k] = last.key
        keys = [
            known[k] if k in known else _content_key(backend, wb[k], pb[k]) for k in range(n_keys)
        ]
        if shared:
            keys = keys * T
        unique = list(dict.fromkeys(keys))
        first = {key: keys.index(key) for key in unique}
        with self._lock:
            p.max_batch = max(p.max_batch, len(unique))
            found: dict[bytes, _Entry] = {}
            jobs: list[tuple[bytes, int, _Factor | None]] = []
            for key in unique:
                e = p.entries.get(key)
                if e is not None and e.factor.backend == backend:
                    p.entries.move_to_end(key)
                    e.users += 1
                    found[key] = e
                    self.hits += 1
            keep = max(RETAIN, 2 * p.max_batch)
            for key in unique:
                if key in found:
                    continue
                self.misses += 1
                jobs.append((key, first[key], self._recycled(p, backend, keep, len(jobs))))
        try:
            made = self._run(p, backend, wb, pb, jobs)
        except BaseException:
            with self._lock:
                for e in found.values():
                    e.users -= 1
            raise
        with self._lock:
            for (key, k, _), factor in zip(jobs, made, strict=True):
                e = p.entries.get(key)
                if e is None or e.factor.backend != backend:
                    e = _Entry(factor, key, np.array(wb[k]), np.array(pb[k]))
                    p.entries[key] = e
                elif factor.recyclable:  # made twice by concurrent calls
                    p.free.append(factor)
                e.users += 1
                found[key] = e
            out = [found[key] for key in keys]
            p.recent = [found[key] for key in unique]
            self._trim(options, p)
        return out

    def _recycled(self, p: _Pattern, backend: str, keep: int, pending: int) -> _Factor | None:
        """A factorization of `p` to refactor for a new matrix, or None (make a new one)."""
        cls = _BACKENDS[backend]
        if not getattr(cls, "recyclable", False):
            return None
        for i, f in enumerate(p.free):
            if f.backend == backend:
                return p.free.pop(i)
        if len(p.entries) + pending < keep:
            return None
        protected = {id(e) for e in p.recent}
        for key, e in p.entries.items():  # least recently used first
            if e.users == 0 and id(e) not in protected and e.factor.backend == backend:
                del p.entries[key]
                return e.factor
        return None

    def _run(self, p, backend, wb, pb, jobs) -> list[_Factor]:
        cls = _BACKENDS[backend]

        def make(job) -> tuple[_Factor, float, bool]:
            _, k, factor = job
            start = time.perf_counter()
            data = p.values(wb[k], pb[k])
            if factor is None:
                factor = cls(p, data)
                fresh = True
            else:
                factor.refactor(p, data)
                fresh = False
            return factor, time.perf_counter() - start, fresh

        results = _map(make, jobs, getattr(cls, "releases_gil", False), p)
        with self._lock:
            for _, seconds, fresh in results:
                self.factor_s += seconds
                if fresh:
                    self.analyses += 1
                else:
                    self.refactors += 1
        return [f for f, _, _ in results]

    def release(self, entries: list[_Entry]) -> None:
        """Gives back the factorizations `acquire` returned (each distinct one was marked once)."""
        with self._lock:
            for e in {id(e): e for e in entries}.values():
                e.users -= 1

    def _trim(self, options: Cholesky, current: _Pattern) -> None:
        """Frees factorizations until `options.cache_size` and `options.cache_bytes` hold: the
        recyclable spares first, then the least recently used factorizations (never those in
        use or of the latest call of their pattern)."""
        count, size = self.n_factors, self.n_bytes

        def over() -> bool:
            return count > options.cache_size or size > options.cache_bytes

        if not over():
            return
        order = [p for p in self._patterns.values() if p is not current] + [current]
        for p in order:
            while p.free and over():
                count, size = count - 1, size - p.free.pop(0).n_bytes
        for p in order:
            protected = {id(e) for e in p.recent}
            for key in list(p.entries):
                if not over():
                    return
                e = p.entries[key]
                if e.users == 0 and id(e) not in protected:
                    del p.entries[key]
                    count, size = count - 1, size - e.factor.n_bytes


CACHE = _FactorCache()
# Free the factors before the interpreter tears down their extension module.
atexit.register(lambda: CACHE.clear(symbolic=True))

_POOLS: dict[tuple[str, int], concurrent.futures.ThreadPoolExecutor] = {}
_POOLS_LOCK = threading.Lock()


def host_threads() -> int:
    """Threads that factor and solve a batch's frames: `JAXINTERP_HOST_THREADS`, else the cores."""
    env = os.environ.get("JAXINTERP_HOST_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _map(fn: Callable, items: list, releases_gil: bool, pattern: _Pattern) -> list:
    """`[fn(x) for x in items]`: the factorizations or solves of a call's frames, split into one
    contiguous chunk per thread of the pool when the backend releases the GIL and the call's
    matrices have at least `PARALLEL_NNZ` nonzeros in all (one task per chunk, not per frame,
    so that small matrices gain too)."""
    n = min(len(items), host_threads())
    if n < 2 or not releases_gil or len(items) * pattern.nnz < PARALLEL_NNZ:
        return [fn(x) for x in items]
    bounds = np.linspace(0, len(items), n + 1).astype(int)
    chunks = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    return [y for chunk in _pool().map(lambda c: [fn(x) for x in c], chunks) for y in chunk]


def thread_pool(name: str, threads: int) -> concurrent.futures.ThreadPoolExecutor:
    """The pool of `threads` threads named `jaxinterp-<name>`, made on first use. Work that waits
    on another pool's tasks needs a pool of its own (the frames of an eager batch, `"frames"`,
    wait on the host solves, `"host"`), or the waiting tasks could hold every thread."""
    with _POOLS_LOCK:
        if (name, threads) not in _POOLS:
            _POOLS[name, threads] = concurrent.futures.ThreadPoolExecutor(
                max_workers=threads, thread_name_prefix=f"jaxinterp-{name}"
            )
        return _POOLS[name, threads]


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    return thread_pool("host", host_threads())


# --------------------------------------------------------------------------------------------------
# the callback


def _unpack(ints, floats, *, sizes, rhs_shape):
    """The arguments of `_host` from the callback's two packed arrays: `ints` holds
    `(edges, boundary, next, prev, pins)` and `floats` `(weights, b)` (`sizes`: the numbers of
    edges and boundary vertices), each with the leading batch axes of `vmap`."""
    ints, floats = np.asarray(ints), np.asarray(floats)
    n_edges, n_boundary = sizes
    ends = np.cumsum([0, 2 * n_edges, n_boundary, n_boundary, n_boundary])
    first = ints.reshape(-1, ints.shape[-1])[0]  # the structure is the same in every frame
    edges, boundary, nxt, prv = (first[ends[k] : ends[k + 1]] for k in range(4))
    pins = ints[..., ends[4] :]
    b = floats[..., n_edges:].reshape(floats.shape[:-1] + rhs_shape)
    return edges, floats[..., :n_edges], pins, boundary, nxt, prv, b


def _host(edges, weights, pins, boundary, nxt, prv, b, *, n, lscm, options: Cholesky):
    start = time.perf_counter()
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
    # Frames with no metric (all weights zero: the structure-only states that optimistix fills
    # with zeros, e.g. the linearization it keeps before its first step) solve to zero, the
    # pseudo-inverse's answer; frames with non-finite weights to NaN (the JAX side's residual
    # check reports them). Neither is factored: either would stop a factorization made from
    # scratch at a zero pivot, or fill a kept one with NaN.
    no_metric = ~np.any(wb != 0, axis=1)
    not_finite = ~np.all(np.isfinite(wb), axis=1)
    live = np.flatnonzero(~(no_metric | not_finite))
    out[no_metric] = 0.0
    out[not_finite] = np.nan
    if live.size == 0:
        return out.reshape(b.shape)
    if live.size < wb.shape[0]:
        wb, pb, bb = wb[live], pb[live], bb[live]
    backend = _backend(options.backend)
    pattern = CACHE.pattern(edges, boundary, nxt, prv, n, lscm)
    entries = CACHE.acquire(pattern, backend, wb, pb, options)
    try:

        def solve(k: int) -> None:
            rhs = bb[k].reshape(-1) if lscm else bb[k]
            x = entries[k].factor.solve(np.ascontiguousarray(rhs))
            out[live[k]] = x.reshape(bb[k].shape)

        _map(solve, list(range(len(entries))), entries[0].factor.releases_gil, pattern)
    finally:
        CACHE.release(entries)
        with CACHE._lock:
            CACHE.calls += 1
            CACHE.host_s += time.perf_counter() - start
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

    # Two packed arguments rather than seven: `pure_callback` moves each argument to a device
    # array before the callback sees it (~60 us apiece), a cost paid on every solve.
    parts = (edges, boundary, boundary_next, boundary_prev, pins)
    ints = jnp.concatenate([x.ravel().astype(edges.dtype) for x in parts])
    floats = jnp.concatenate([weights.astype(b.dtype), b.ravel()])
    sizes = (edges.shape[0], boundary.shape[0])

    def callback(ints, floats):
        args = _unpack(ints, floats, sizes=sizes, rhs_shape=b.shape)
        return _host(*args, n=n, lscm=lscm, options=options).astype(b.dtype)

    shape = jax.ShapeDtypeStruct(b.shape, b.dtype)
    return jax.pure_callback(callback, shape, ints, floats, vmap_method="expand_dims")
