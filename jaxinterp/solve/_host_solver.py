"""`HostSolver`: the state of the host sparse direct solves (`jaxinterp.Cholesky`), in one object.

A host solver owns its factor cache (the sparsity patterns it has seen and the numeric
factorizations of their matrices, `jaxinterp.solve._factor_cache`), its thread pool and its
counters. Every `Cholesky` has one (its own unless one is passed as `Cholesky(host=...)`), so
interpolators with different solvers never trim each other's factorizations.

Compiled programs do not depend on which solver they use: the frame's program passes the
solver's integer `handle` to the host callback as data, and the callback finds the solver in a
table of weak references (`lookup`). So every interpolator of one mesh size and realization runs
one compiled program, whichever solver it owns, and a solver is freed with the last object that
holds it. A program that outlives its solver (compiled by `jax.jit` of a function that builds the
`Cholesky` inside) is served by a solver adopted for its handle (`jaxinterp.solve._host_solve`).
"""

from __future__ import annotations

import atexit
import concurrent.futures
import dataclasses
import functools
import itertools
import math
import os
import threading
import time
import weakref

import numpy as np

from ._factor_cache import MAX_PATTERNS, RETAIN, FactorCache
from ._host_backends import BACKENDS, REFUSALS, resolve_backend
from ._host_pattern import Pattern

#: The frames of a call whose matrices have fewer nonzeros in all are factored and solved in the
#: calling thread (the thread pool's overhead would exceed its gain).
PARALLEL_NNZ = 20_000


@functools.cache
def host_threads() -> int:
    """The default number of threads of a host solver: the environment variable
    `JAXINTERP_HOST_THREADS` if set, else the cores this process may use (read once)."""
    env = os.environ.get("JAXINTERP_HOST_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclasses.dataclass(frozen=True)
class HostSolverStats:
    """A snapshot of a `HostSolver`'s counters (cumulative since its last `clear`).

    - `calls`: host callbacks served; `host_s`: their seconds (all of the host side);
    - `hits`, `misses`: frames whose factorization was found in the cache, or made;
    - `analyses`: factorizations made from scratch (ordering and symbolic analysis included);
    - `refactors`: numeric refactorizations into a kept symbolic analysis;
    - `factor_s`: seconds spent factoring (matrix assembly included), summed over threads;
    - `tasks`: chunks of frames given to the thread pool;
    - `factors`, `bytes`, `patterns`: what the cache holds now.
    """

    calls: int
    host_s: float
    hits: int
    misses: int
    analyses: int
    refactors: int
    factor_s: float
    tasks: int
    factors: int
    bytes: int
    patterns: int


_SOLVERS: weakref.WeakValueDictionary[int, HostSolver] = weakref.WeakValueDictionary()
_HANDLES = itertools.count(1)


def lookup(handle: int) -> HostSolver | None:
    """The live host solver with this `handle`, or None (collected)."""
    return _SOLVERS.get(handle)


class HostSolver:
    """The factor cache, thread pool and counters of host sparse direct solves.

    **Arguments:**

    - `max_factors`: at most how many numeric factorizations it keeps, over all the sparsity
      patterns it has seen (least recently used first out; the factorizations in use and those
      of the latest call of each pattern are kept regardless);
    - `max_bytes`: roughly how much memory those factorizations may take (each factor's size is
      estimated from its fill);
    - `threads`: the threads that factor and solve the frames of a batched call (default
      `host_threads()`: `JAXINTERP_HOST_THREADS`, else the cores; read when the solver is made);
    - `retain`: the factorizations a sparsity pattern keeps at least (more, `2 T`, after a call of
      `T` frames); beyond that the least recently used one is refactored for a new matrix;
    - `max_patterns`: the sparsity patterns it remembers (with their symbolic analyses);
    - `parallel_nnz`: a call whose matrices have fewer nonzeros in all runs in the calling
      thread.

    Memory: up to `max_factors` factors of about `16 nnz(L)` bytes each (QDLDL; `nnz(L)` about
    ten times the matrix's nonzeros on a 2D mesh), bounded by `max_bytes`; plus `max_patterns`
    patterns of a few arrays of the matrix's size. `clear()` frees the factorizations,
    `close()` everything including the thread pool (also on leaving a `with` block); a closed
    solver refuses to solve. The thread pool is made on the first batched call that needs it.
    """

    def __init__(
        self,
        *,
        max_factors: int = 256,
        max_bytes: float = 2e9,
        threads: int | None = None,
        retain: int = RETAIN,
        max_patterns: int = MAX_PATTERNS,
        parallel_nnz: int = PARALLEL_NNZ,
    ):
        for name, value, low in (
            ("max_factors", max_factors, 1),
            ("retain", retain, 1),
            ("max_patterns", max_patterns, 1),
            ("parallel_nnz", parallel_nnz, 0),
            ("threads", 1 if threads is None else threads, 1),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"HostSolver {name} must be an integer >= {low}, got {value!r}")
        if not max_bytes >= 0:
            raise ValueError(f"HostSolver max_bytes must be >= 0, got {max_bytes!r}")
        self.threads = host_threads() if threads is None else threads
        self.parallel_nnz = parallel_nnz
        self._cache = FactorCache(max_factors, float(max_bytes), retain, max_patterns)
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._lock = threading.Lock()
        self._calls = self._tasks = 0
        self._host_s = 0.0
        self.closed = False
        self.handle = next(_HANDLES)
        _SOLVERS[self.handle] = self

    @property
    def max_factors(self) -> int:
        return self._cache.max_factors

    @property
    def max_bytes(self) -> float:
        return self._cache.max_bytes

    def __repr__(self) -> str:
        state = "closed" if self.closed else f"{self._cache.n_factors} factors"
        return f"HostSolver(handle={self.handle}, max_factors={self.max_factors}, {state})"

    def stats(self) -> HostSolverStats:
        """The counters and the cache's contents now (see `HostSolverStats`)."""
        c = self._cache
        with c.lock, self._lock:
            return HostSolverStats(
                calls=self._calls,
                host_s=self._host_s,
                hits=c.hits,
                misses=c.misses,
                analyses=c.analyses,
                refactors=c.refactors,
                factor_s=c.factor_s,
                tasks=self._tasks,
                factors=c.n_factors,
                bytes=c.n_bytes,
                patterns=len(c.patterns),
            )

    def clear(self, symbolic: bool = False) -> None:
        """Forgets every numeric factorization not in use and resets the counters.

        Recyclable factorizations stay with their pattern, so a later matrix of that pattern is
        refactored without a new symbolic analysis; `symbolic=True` frees those and the
        patterns too (all the memory)."""
        self._cache.clear(symbolic)
        with self._lock:
            self._calls = self._tasks = 0
            self._host_s = 0.0

    def close(self) -> None:
        """Frees every factorization and pattern and shuts the thread pool down (waiting for
        its tasks); later solves raise `ValueError`. Closing twice does nothing."""
        with self._lock:
            self.closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)
        self._cache.clear(symbolic=True)

    def __enter__(self) -> HostSolver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _map(self, fn, items: list, releases_gil: bool, pattern: Pattern) -> list:
        """`[fn(x) for x in items]`: the factorizations or solves of a call's frames, split
        into one contiguous chunk per thread of the pool when the backend releases the GIL and
        the call's matrices have at least `parallel_nnz` nonzeros in all (one task per chunk,
        not per frame, so that small matrices gain too)."""
        n = min(len(items), self.threads)
        if n < 2 or not releases_gil or len(items) * pattern.nnz < self.parallel_nnz:
            return [fn(x) for x in items]
        bounds = np.linspace(0, len(items), n + 1).astype(int)
        chunks = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        with self._lock:
            if self.closed:
                raise ValueError("the HostSolver is closed")
            if self._pool is None:
                self._pool = concurrent.futures.ThreadPoolExecutor(
                    max_workers=self.threads, thread_name_prefix=f"jaxinterp-host{self.handle}"
                )
            pool = self._pool
            self._tasks += len(chunks)
        return [y for chunk in pool.map(lambda c: [fn(x) for x in c], chunks) for y in chunk]

    def solve(
        self,
        edges,
        weights,
        pins,
        boundary,
        nxt,
        prv,
        b,
        *,
        n: int,
        lscm: bool,
        backend: str,
        refused: str = "raise",
    ) -> np.ndarray:
        """Solves the pinned systems of one host callback (NumPy in, NumPy out, float64).

        `edges` `(E, 2)`, `weights` `(..., E)`, `pins` `(..., P)`, `b` `(..., V, 2)`, the leading
        axes those of `vmap` (broadcast against each other); `boundary`, `nxt`, `prv` the outer
        boundary and its neighbours for `lscm` (the pinned LSCM Hessian on interleaved unknowns),
        else empty (the pinned edge Laplacian, applied to each column of `b`). `n`: vertices;
        `backend`: a name of `jaxinterp.Cholesky`'s backends; `refused`: what a factorization
        that the backend refuses (a zero pivot of a singular matrix) does: `"raise"` the
        backend's error, or `"nan"`: its frame is solved as NaN and the others as usual (what
        the compiled solve uses, whose residual check then reports the frame).
        """
        if self.closed:
            raise ValueError(
                "the HostSolver is closed: make a new jaxinterp.Cholesky (or pass an open "
                "HostSolver as Cholesky(host=...))"
            )
        start = time.perf_counter()
        try:  # every callback counted, whatever its end
            # Under `vmap` (method "expand_dims") unbatched arguments carry leading axes of size 1.
            edges = np.asarray(edges).reshape(-1, 2)
            boundary, nxt, prv = (np.asarray(x).reshape(-1) for x in (boundary, nxt, prv))
            weights = np.asarray(weights, dtype=np.float64)
            pins = np.asarray(pins)
            b = np.asarray(b, dtype=np.float64)
            batch = np.broadcast_shapes(weights.shape[:-1], pins.shape[:-1], b.shape[:-2])
            frames = math.prod(batch)  # not -1: a reshape cannot infer it when P (or E) is 0
            wb = np.broadcast_to(weights, batch + weights.shape[-1:]).reshape(
                frames, weights.shape[-1]
            )
            pb = np.broadcast_to(pins, batch + pins.shape[-1:]).reshape(frames, pins.shape[-1])
            b = np.broadcast_to(b, batch + b.shape[-2:])
            bb = b.reshape((-1,) + b.shape[-2:])
            out = np.empty(bb.shape)
            # Frames with no metric (all weights zero: the structure-only states that optimistix
            # fills with zeros, e.g. the linearization it keeps before its first step) solve to
            # zero, the pseudo-inverse's answer; frames with non-finite weights to NaN (the JAX
            # side's residual check reports them). Neither is factored: either would stop a
            # factorization made from scratch at a zero pivot, or fill a kept one with NaN.
            no_metric = ~np.any(wb != 0, axis=1)
            not_finite = ~np.all(np.isfinite(wb), axis=1)
            live = np.flatnonzero(~(no_metric | not_finite))
            out[no_metric] = 0.0
            out[not_finite] = np.nan
            if live.size == 0:
                return out.reshape(b.shape)
            if pb.shape[1] == 0:  # the Laplacian's constants (LSCM's similarities) stay free
                raise ValueError(
                    "a pinned system needs at least one pin: without pins its matrix is singular"
                    f" (got pins of shape {pins.shape})"
                )
            if live.size < wb.shape[0]:
                wb, pb, bb = wb[live], pb[live], bb[live]
            backend = resolve_backend(backend)
            if backend not in BACKENDS:
                raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {backend!r}")
            pattern = self._cache.pattern(edges, boundary, nxt, prv, n, lscm)
            try:
                self._solve_frames(pattern, backend, wb, pb, bb, out, live, lscm)
            except REFUSALS:
                if refused != "nan":
                    raise
                for k in range(live.size):  # again frame by frame: the refused ones to NaN
                    try:
                        one = slice(k, k + 1)
                        self._solve_frames(pattern, backend, wb[one], pb[one], bb[one], out,
                                           live[one], lscm)  # fmt: skip
                    except REFUSALS:
                        out[live[k]] = np.nan
            return out.reshape(b.shape)
        finally:
            with self._lock:
                self._calls += 1
                self._host_s += time.perf_counter() - start

    def _solve_frames(self, pattern, backend, wb, pb, bb, out, live, lscm: bool) -> None:
        """Factors the frames `k` (weights `wb[k]`, pins `pb[k]`) and solves `bb[k]` into
        `out[live[k]]`."""
        entries = self._cache.acquire(pattern, backend, wb, pb, self._map)
        try:

            def solve(k: int) -> None:
                rhs = bb[k].reshape(-1) if lscm else bb[k]
                x = entries[k].factor.solve(np.ascontiguousarray(rhs))
                out[live[k]] = x.reshape(bb[k].shape)

            self._map(solve, list(range(len(entries))), entries[0].factor.releases_gil, pattern)
        finally:
            self._cache.release(entries)


def _close_all() -> None:
    # Free the factors before the interpreter tears down their extension modules.
    for solver in list(_SOLVERS.values()):
        solver.close()


atexit.register(_close_all)
