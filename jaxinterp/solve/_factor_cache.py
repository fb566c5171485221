"""The numeric factorizations a `jaxinterp.solve.HostSolver` keeps, per sparsity pattern.

Two levels, both owned by one solver:

- a `KeptPattern` per sparsity pattern (its `Pattern` and its factorizations), found by
  comparing the structure arrays (not by hashing them), at most `max_patterns` of them (least
  recently used first out);
- the numeric factorizations of a pattern, keyed by a hash of the matrix's values (weights and
  pins), so that repeated solves with one matrix (Local/Global's iterations, the backward solve
  of `jax.grad`) cost one back-substitution each. A call whose frames are the previous call's
  is recognized by comparing the arrays, without hashing.

Bounds: a pattern keeps at most `max(retain, 2 T)` factorizations (T: the most frames one call
has asked for since the last `clear`); beyond that, with a recyclable backend, the least
recently used one is refactored for the new matrix. Across patterns the cache holds at most
`max_factors` factorizations and about `max_bytes` bytes; the factorizations in use and those of
the latest call of each pattern are never freed.
"""

from __future__ import annotations

import collections
import hashlib
import threading
import time
from collections.abc import Callable

import numpy as np

from ._host_backends import BACKENDS, Factor
from ._host_pattern import Pattern

#: Numeric factorizations a pattern keeps at least (more when one call asks for more frames).
RETAIN = 8
#: Sparsity patterns kept (each with its factorizations); the least recently used go first.
MAX_PATTERNS = 8


def _content_key(backend: str, weights: np.ndarray, pins: np.ndarray) -> bytes:
    """A hash of everything a pattern's matrix depends on: the weights and the pins."""
    h = hashlib.blake2b(backend.encode(), digest_size=20)
    h.update(np.ascontiguousarray(weights).data)
    h.update(np.ascontiguousarray(pins).data)
    return h.digest()


class Entry:
    """A kept factorization, the values it was made from, and its solves in progress."""

    __slots__ = ("factor", "key", "weights", "pins", "users")

    def __init__(self, factor: Factor, key: bytes, weights: np.ndarray, pins: np.ndarray):
        self.factor, self.key, self.weights, self.pins = factor, key, weights, pins
        self.users = 0  # solves in progress with this factorization


class KeptPattern(Pattern):
    """A sparsity pattern with the numeric factorizations the cache keeps for it."""

    def __init__(self, edges, boundary, nxt, prv, n: int, lscm: bool):
        super().__init__(edges, boundary, nxt, prv, n, lscm)
        # numeric factorizations of this pattern: content key -> Entry, least recent first
        self.entries: collections.OrderedDict[bytes, Entry] = collections.OrderedDict()
        self.free: list[Factor] = []  # recyclable factorizations with stale values
        self.recent: list[Entry] = []  # the frames of the last call (protected from eviction)
        self.max_batch = 1

    @property
    def n_entries(self) -> int:
        return len(self.entries) + len(self.free)

    @property
    def n_bytes(self) -> int:
        return sum(e.factor.n_bytes for e in self.entries.values()) + sum(
            f.n_bytes for f in self.free
        )


#: `map(fn, items, releases_gil, pattern)`: `[fn(x) for x in items]`, possibly in threads.
Mapper = Callable[[Callable, list, bool, Pattern], list]


class FactorCache:
    """Sparsity patterns and their numeric factorizations, thread-safe (see the module docstring).

    Counters (cumulative until `clear`): `hits` and `misses` (frames whose factorization was
    found or made), `analyses` (factorizations made from scratch: ordering and symbolic analysis
    included), `refactors` (numeric refactorizations reusing a pattern's analysis), `factor_s`
    (seconds spent factoring, summed over threads).
    """

    def __init__(self, max_factors: int, max_bytes: float, retain: int, max_patterns: int):
        self.max_factors, self.max_bytes = max_factors, max_bytes
        self.retain, self.max_patterns = retain, max_patterns
        self.patterns: collections.OrderedDict[int, KeptPattern] = collections.OrderedDict()
        self.lock = threading.RLock()
        self.reset_counters()

    def reset_counters(self) -> None:
        self.hits = self.misses = self.analyses = self.refactors = 0
        self.factor_s = 0.0

    def clear(self, symbolic: bool = False) -> None:
        """Forgets every numeric factorization not in use; see `HostSolver.clear`."""
        with self.lock:
            for p in self.patterns.values():
                busy = [e for e in p.entries.values() if e.users]
                for e in p.entries.values():
                    if not e.users and e.factor.recyclable and not symbolic:
                        p.free.append(e.factor)
                p.entries = collections.OrderedDict((e.key, e) for e in busy)
                p.recent = []
                p.max_batch = 1
                if symbolic:
                    p.free.clear()
            if symbolic:
                self.patterns = collections.OrderedDict(
                    (k, p) for k, p in self.patterns.items() if p.entries
                )
            self.reset_counters()

    def pattern(self, edges, boundary, nxt, prv, n: int, lscm: bool) -> KeptPattern:
        with self.lock:
            for k, p in self.patterns.items():
                if p.matches(edges, boundary, nxt, prv, n, lscm):
                    self.patterns.move_to_end(k)
                    return p
        p = KeptPattern(edges, boundary, nxt, prv, n, lscm)
        with self.lock:
            self.patterns[id(p)] = p
            while len(self.patterns) > self.max_patterns:
                k = next(iter(self.patterns))
                old = self.patterns[k]
                if any(e.users for e in old.entries.values()):
                    break
                del self.patterns[k]
        return p

    @property
    def n_factors(self) -> int:
        return sum(p.n_entries for p in self.patterns.values())

    @property
    def n_bytes(self) -> int:
        return sum(p.n_bytes for p in self.patterns.values())

    def acquire(
        self, p: KeptPattern, backend: str, wb: np.ndarray, pb: np.ndarray, map_: Mapper
    ) -> list[Entry]:
        """The factorizations of the frames `k` with weights `wb[k]` and pins `pb[k]` (made
        where missing, through `map_`), marked in use: give them back with `release`."""
        T = wb.shape[0]
        # unbatched weights and pins under a batch of right-hand sides: one matrix for all
        shared = T > 1 and wb.strides[0] == 0 and pb.strides[0] == 0
        n_keys = 1 if shared else T
        known: dict[int, bytes] = {}
        with self.lock:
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
        with self.lock:
            p.max_batch = max(p.max_batch, len(unique))
            found: dict[bytes, Entry] = {}
            jobs: list[tuple[bytes, int, Factor | None]] = []
            for key in unique:
                e = p.entries.get(key)
                if e is not None and e.factor.backend == backend:
                    p.entries.move_to_end(key)
                    e.users += 1
                    found[key] = e
                    self.hits += 1
            keep = max(self.retain, 2 * p.max_batch)
            for key in unique:
                if key in found:
                    continue
                self.misses += 1
                jobs.append((key, first[key], self._recycled(p, backend, keep, len(jobs))))
        try:
            made = self._run(p, backend, wb, pb, jobs, map_)
        except BaseException:
            with self.lock:
                for e in found.values():
                    e.users -= 1
            raise
        with self.lock:
            for (key, k, _), factor in zip(jobs, made, strict=True):
                e = p.entries.get(key)
                if e is None or e.factor.backend != backend:
                    e = Entry(factor, key, np.array(wb[k]), np.array(pb[k]))
                    p.entries[key] = e
                elif factor.recyclable:  # made twice by concurrent calls
                    p.free.append(factor)
                e.users += 1
                found[key] = e
            out = [found[key] for key in keys]
            p.recent = [found[key] for key in unique]
            self._trim(p)
        return out

    def _recycled(self, p: KeptPattern, backend: str, keep: int, pending: int) -> Factor | None:
        """A factorization of `p` to refactor for a new matrix, or None (make a new one)."""
        if not BACKENDS[backend].recyclable:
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

    def _run(self, p, backend, wb, pb, jobs, map_: Mapper) -> list[Factor]:
        cls = BACKENDS[backend]

        def make(job) -> tuple[Factor, float, bool]:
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

        results = map_(make, jobs, cls.releases_gil, p)
        with self.lock:
            for _, seconds, fresh in results:
                self.factor_s += seconds
                if fresh:
                    self.analyses += 1
                else:
                    self.refactors += 1
        return [f for f, _, _ in results]

    def release(self, entries: list[Entry]) -> None:
        """Gives back the factorizations `acquire` returned (each distinct one was marked once)."""
        with self.lock:
            for e in {id(e): e for e in entries}.values():
                e.users -= 1

    def _trim(self, current: KeptPattern) -> None:
        """Frees factorizations until `max_factors` and `max_bytes` hold: the recyclable spares
        first, then the least recently used factorizations (never those in use or of the latest
        call of their pattern)."""
        count, size = self.n_factors, self.n_bytes

        def over() -> bool:
            return count > self.max_factors or size > self.max_bytes

        if not over():
            return
        order = [p for p in self.patterns.values() if p is not current] + [current]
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
