"""The compiled programs of interpolators: one per structure, shared, visible and clearable.

A frame program depends on an interpolator's structure (its pytree definition and non-array
leaves: mesh size, blend, realization options), never on its vertex values, which are arguments.
So interpolators of the same size and options share one program per batch shape: `Programs`
keeps a `jax.jit` per structure, and dispatches a concrete call through it with the
interpolator's array leaves, split by one flatten (less work per call than `equinox.filter_jit`,
which partitions the interpolator and hashes its static part on every call). With `padding`
(`jaxinterp._padding.Buckets`), the sizes are those of the mesh's size bucket, so that meshes of
similar size share the program too.

It also owns the threads that run the chunks of an eager batch on the CPU
(`jaxinterp._batching`), and turns a run-time failure into one readable
`equinox.EquinoxRuntimeError` from the error itself, without running the call again
(`jaxinterp._runtime_errors`). Its programs return their run-time checks as a status rather
than host callbacks (`_compile`), so that JAX's persistent compilation cache can keep them.

Every `Interpolator` uses `Programs.shared()` unless given its own (`programs=`); `clear()`
drops the compiled programs and stops the threads (they are made again on the next call).
"""

import concurrent.futures
import threading
import weakref
from collections.abc import Callable, Hashable, Mapping
from typing import Any, ClassVar

import equinox as eqx
import jax
import numpy as np
from jax.experimental import checkify

from ._batching import CHUNK_FACES, concatenate, in_chunks
from ._padding import Buckets
from ._program_store import Entry, ProgramStore, store_folder
from ._runtime_errors import (
    CALLBACK_LOG,
    ON_ERROR,
    RUNTIME_ERRORS,
    QuietCallbackFailure,
    finished,
    readable,
)
from .solve._checks import Checks, flatten_error, recording
from .solve._ffi import registered_targets
from .solve._host_solve import host_threads


class Programs:
    """Compiled frame programs, one per `(frame function, interpolator structure)`, kept in
    order of first use up to `max_size` (the oldest dropped first), and the threads that solve
    an eager batch's chunks.

    **Arguments:**

    - `max_size`: how many programs to keep (each holds an XLA executable per batch shape).
    - `threads`: threads for the chunks of an eager batch on the CPU; default the host solver's
      thread count (`JAXINTERP_HOST_THREADS`, else the cores), read on first use.
    - `chunk_faces`: faces in the frames of one chunk (`jaxinterp._batching.CHUNK_FACES`).
    - `padding`: the size buckets (`jaxinterp.Buckets`) that the meshes of the interpolators
      built with these programs are padded up to, so that meshes of similar size share one
      compiled program per batch shape (a new mesh of a known bucket compiles nothing); `None`
      runs every mesh at its own size (one compilation per mesh size). Default `Buckets()`:
      steps of about 1.26 (`docs/performance.md` measures what a frame costs padded and what a
      second mesh saves). Realizations that do not declare `pads` are never padded.
    - `compiler_options`: XLA options for every frame program these programs compile
      (`jax.jit(..., compiler_options=...)`); default `None`, XLA's defaults. On the CPU,
      `{"xla_cpu_use_fusion_emitters": False}` (XLA's element-wise emitters) trades steady
      speed for compile time: first frames compile faster and later frames run somewhat slower
      (`docs/performance.md`, "The first call", measures both). An option XLA does not know
      fails the first frame with XLA's "No such compile option".
    - `store`: keep the frame programs traced here, and load those that an earlier process
      traced, in the folder `jaxinterp-programs` of JAX's persistent compilation cache
      (`jaxinterp.use_compilation_cache`), so that a warm first frame neither traces nor
      lowers its program (`jaxinterp._program_store`, which says what its key covers);
      used only while that cache is on. Remove the folder to clear it.

    Pass one to `Interpolator(..., programs=...)` to keep an interpolator's programs apart from
    the others'; `Programs.shared()` is the one every other interpolator uses.
    """

    _shared: ClassVar["Programs | None"] = None
    _shared_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(
        self,
        max_size: int = 64,
        threads: int | None = None,
        chunk_faces: int = CHUNK_FACES,
        padding: Buckets | None = Buckets(),
        compiler_options: Mapping[str, str | bool | int | float] | None = None,
        store: bool = True,
    ):
        if int(max_size) < 1:
            raise ValueError(f"max_size must be at least 1, got {max_size}")
        if threads is not None and int(threads) < 1:
            raise ValueError(f"threads must be at least 1, got {threads}")
        if padding is not None and not isinstance(padding, Buckets):
            raise ValueError(f"padding must be a jaxinterp.Buckets or None, got {padding!r}")
        if compiler_options is not None and not (
            isinstance(compiler_options, Mapping)
            and all(isinstance(k, str) for k in compiler_options)
        ):
            raise ValueError(
                "compiler_options must be a mapping of XLA option names to values, got"
                f" {compiler_options!r}"
            )
        self.compiler_options = None if compiler_options is None else dict(compiler_options)
        self.store = bool(store)
        self._store: ProgramStore | None = None
        self.max_size = int(max_size)
        self.padding = padding
        self.chunk_faces = int(chunk_faces)
        self._threads = None if threads is None else int(threads)
        self._compiled: dict[Hashable, Callable] = {}
        self._filtered: dict[Callable, Callable] = {}
        self._padded: dict[int, tuple[weakref.ref, Any]] = {}
        self._pool: _FrameThreads | None = None
        self._lock = threading.Lock()
        self._join = jax.jit(concatenate, static_argnums=(1, 2))

    @classmethod
    def shared(cls) -> "Programs":
        """The programs every interpolator built without `programs=` uses."""
        with cls._shared_lock:
            if cls._shared is None:
                cls._shared = cls()
            return cls._shared

    def __len__(self) -> int:
        """The number of programs kept."""
        return len(self._compiled)

    def __repr__(self) -> str:
        return (
            f"Programs({len(self)} of max_size={self.max_size}, threads={self.threads},"
            f" padding={self.padding})"
        )

    @property
    def threads(self) -> int:
        if self._threads is None:
            self._threads = host_threads()
        return self._threads

    def clear(self) -> None:
        """Drops every compiled program and stops the threads. Safe while a batch runs in
        another thread: that batch finishes on the threads it took (they stop when its chunks
        are done), and the next batch makes new ones."""
        with self._lock:
            self._compiled.clear()
            self._filtered.clear()
            self._padded.clear()
            pool, self._pool = self._pool, None
            self._join = jax.jit(concatenate, static_argnums=(1, 2))
            if pool is not None:
                pool.retire()

    def _thread_pool(self) -> concurrent.futures.ThreadPoolExecutor:
        """The threads of an eager batch (`in_chunks`, which submits its chunks to them at
        once with one `map`), taken for that batch: `clear()` does not stop them under it."""
        with self._lock:
            if self._pool is None:
                self._pool = _FrameThreads(self._lock, self.threads)
            self._pool.users += 1
            return self._pool

    def padded(self, interp: Any, pad: Callable[[Any], Any]) -> Any:
        """`pad(interp)`: a concrete interpolator on its padded mesh (`jaxinterp._padding`),
        made on its first call and kept while `interp` lives (an interpolator is immutable), so
        that a call does not pad its arrays again."""
        key = id(interp)
        entry = self._padded.get(key)
        if entry is not None and entry[0]() is interp:
            return entry[1]
        run = pad(interp)
        forget = lambda _, key=key, padded=self._padded: padded.pop(key, None)
        with self._lock:
            self._padded[key] = (weakref.ref(interp, forget), run)
        return run

    def filtered(self, fn: Callable) -> Callable:
        """`equinox.filter_jit(fn)`, kept: the path of calls under a transformation (where it
        is traced into the caller's program) and of structures that cannot be hashed."""
        with self._lock:
            if fn not in self._filtered:
                self._filtered[fn] = eqx.filter_jit(fn)
            return self._filtered[fn]

    def __call__(
        self,
        fn: Callable,
        interp: Any,
        t: np.ndarray,
        traced: Callable | None = None,
        by_frame: bool = False,
    ) -> Any:
        """`fn(interp, t)` compiled, for a concrete `t` (a scalar or 1-D NumPy array); an eager
        batch on the CPU runs in chunks. With `by_frame` (`fn` of a 1-D `t` is the `vmap` of
        `fn` over its times, as the frames are), a chunk of one frame runs `fn`'s program of a
        scalar `t` (`jaxinterp._batching.in_chunks`). A run-time check that fails raises
        `equinox.EquinoxRuntimeError` with its message (and, for a batch, the frames solved).
        An interpolator with traced leaves (under a transformation) goes through
        `filtered(traced or fn)`, traced into the caller's program."""
        leaves, treedef = jax.tree.flatten(interp)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self.filtered(traced or fn)(interp, t)
        dynamic = tuple(eqx.is_array(x) for x in leaves)
        arrays = [x for x, d in zip(leaves, dynamic, strict=True) if d]
        static = tuple(x for x, d in zip(leaves, dynamic, strict=True) if not d)
        try:
            batch_checks = getattr(getattr(interp, "realization", None), "batch_checks", True)
            run = self._program(fn, treedef, dynamic, static, batch_checks)
        except TypeError:  # an unhashable static leaf
            run = None
        quiet = QuietCallbackFailure()
        CALLBACK_LOG.addFilter(quiet)
        try:
            if run is None:
                return finished(self.filtered(fn)(interp, t))
            if (
                np.ndim(t) == 1
                and len(t) > (0 if by_frame else 1)
                and jax.default_backend() == "cpu"
            ):
                return in_chunks(
                    run,
                    arrays,
                    t,
                    interp.conn.n_faces,
                    self._thread_pool,
                    self.threads,
                    self._join,
                    self.chunk_faces,
                    by_frame,
                )
            return finished(run(arrays, t))
        except eqx.EquinoxRuntimeError:
            raise  # already readable (a chunk's, or `filter_jit`'s)
        except RUNTIME_ERRORS as err:
            raise readable(err, t) from None
        finally:
            CALLBACK_LOG.removeFilter(quiet)

    def _program(
        self, fn: Callable, treedef, dynamic: tuple, static: tuple, batch_checks: bool = True
    ) -> Callable:
        key = (fn, treedef, dynamic, static)
        run = self._compiled.get(key)  # TypeError for an unhashable static leaf
        if run is None:
            with self._lock:
                run = self._compiled.get(key)
                if run is None:
                    if len(self._compiled) >= self.max_size:
                        del self._compiled[next(iter(self._compiled))]
                    run = self._compiled[key] = _compile(
                        fn,
                        treedef,
                        dynamic,
                        static,
                        self.compiler_options,
                        self._program_store(),
                        batch_checks,
                    )
        return run

    def _program_store(self) -> ProgramStore | None:
        """The store of the compilation cache's folder now (`store`), else `None`."""
        folder = store_folder() if self.store else None
        if folder is None:
            return None
        if self._store is None or self._store.folder != folder:
            self._store = ProgramStore(folder)
        return self._store


class _FrameThreads(concurrent.futures.ThreadPoolExecutor):
    """The threads of `Programs._thread_pool`, counting the batches that took them and have not
    submitted yet (`users`, under the programs' lock). `retire()` (by `Programs.clear()`) stops
    them at once when there are none, else the last of those batches does, after its `map` has
    submitted every chunk (`shutdown(wait=False)` runs the work already submitted): never
    "cannot schedule new futures after shutdown" for a batch under way."""

    def __init__(self, lock: threading.Lock, threads: int):
        super().__init__(max_workers=threads, thread_name_prefix="jaxinterp-frames")
        self.lock, self.users, self.retired = lock, 0, False

    def retire(self) -> None:
        """Stop when the batches that took the threads have submitted (caller holds `lock`)."""
        self.retired = True
        if self.users == 0:
            self.shutdown(wait=False)

    def map(self, fn, *iterables, timeout=None, chunksize=1):
        with self.lock:
            try:
                return super().map(fn, *iterables, timeout=timeout, chunksize=chunksize)
            finally:
                self.users = max(0, self.users - 1)
                if self.retired and self.users == 0:
                    self.shutdown(wait=False)


def _compile(
    fn: Callable,
    treedef,
    dynamic: tuple[bool, ...],
    static: tuple,
    options: dict | None = None,
    store: ProgramStore | None = None,
    batch_checks: bool = True,
) -> Callable:
    """`jax.jit` of `fn` over the array leaves of an interpolator of this structure, with the
    XLA compiler `options`.

    Its run-time checks are returned by the program as a status (`jaxinterp.solve._checks`:
    functionalized by `checkify`, recorded while the program of each argument shape is traced),
    not host callbacks, so that JAX's persistent compilation cache can keep it; a failed check
    raises `CheckFailed` with its message after the call. With a `store`
    (`jaxinterp._program_store`), each shape's program is loaded from it, or traced, exported
    and stored, and runs as the exported program. Where checkify cannot functionalize a program
    (it refuses a `vmap`-ed `while_loop`: the batches of the iterative realizations and
    solvers), the calls of that kind (every batch, or every single frame) run a program with
    `equinox.error_if` without trying again (the batches of a realization that declares so,
    `batch_checks=False`, without trying at all), as do all of them in equinox's other
    `EQX_ON_ERROR` modes (the checks act inside the program)."""

    def run(arrays, t):
        a, s = iter(arrays), iter(static)
        leaves = [next(a) if d else next(s) for d in dynamic]
        return fn(jax.tree.unflatten(treedef, leaves), t)

    plain = jax.jit(run, compiler_options=options)
    if ON_ERROR != "raise":
        return plain
    checked: dict[tuple, Callable] = {}  # by the arguments' shapes and dtypes
    # `ndim(t)` of the calls whose checks checkify refused (or would: `batch_checks`)
    refused: set[int] = set() if batch_checks else {1}
    lock = threading.Lock()

    def call(arrays, t):
        kind = np.ndim(t)
        if kind in refused:
            return plain(arrays, t)
        avals = tuple((np.shape(x), str(x.dtype)) for x in (t, *arrays))
        program = checked.get(avals)
        if program is None:
            with lock:
                program = checked.get(avals)
                if program is None and kind not in refused:
                    try:
                        program = checked[avals] = _checked(
                            fn, run, treedef, static, arrays, t, avals, options, store
                        )
                    except ValueError as err:  # raised while tracing, before anything ran
                        if "Checkify does not support" not in str(err):
                            raise
                        refused.add(kind)
            if program is None:
                return plain(arrays, t)
        return program(arrays, t)

    return call


def _checked(fn, run, treedef, static, arrays, t, avals, options, store) -> Callable:
    """The checked program of one argument shape: `call(arrays, t)` gives the frames, or
    raises `CheckFailed`. Its flat results are the error's arrays, then the frames'. A stored
    entry that this process cannot compile (another platform, a target not registered) is
    traced again and written anew."""
    key = None if store is None else store.key(fn, treedef, static, avals, options, ON_ERROR)
    entry = None if key is None else store.load(key)
    if entry is not None:
        try:
            return _runner(
                entry.exported.call, Checks(entry.messages), entry.layout, options, arrays, t
            )
        except Exception:  # noqa: BLE001  (any failure of a stored program: traced again)
            entry = None
    checks, layout = Checks(), {}

    def recorded(arrays, t):
        with recording(checks):
            return run(arrays, t)

    program = checkify.checkify(recorded, errors=checkify.user_checks)

    def flat(arrays, t):
        error, out = program(arrays, t)
        errors, layout["error"] = flatten_error(error)
        leaves = jax.tree.leaves(out)
        # The frames' structure as an instance with 0 leaves: a tree structure itself does
        # not survive pickling (equinox's modules compare their sentinels by identity).
        layout["out"] = jax.tree.map(lambda _: 0, out)
        layout["n_error"] = len(errors)
        return (*errors, *leaves)

    exported = None if key is None else _export(flat, arrays, t)
    if exported is None:  # traced here (checkify's refusal is raised here)
        return _runner(flat, checks, layout, options, arrays, t)
    store.save(key, Entry(exported, layout, checks.messages()))
    return _runner(exported.call, checks, layout, options, arrays, t)


def _runner(flat: Callable, checks: Checks, layout: dict, options, arrays, t) -> Callable:
    """`flat` compiled now for these arguments (ahead of its first call), and the call that
    reads its results: the checks' error, then the frames."""
    runner = jax.jit(flat, compiler_options=options).trace(arrays, t).lower().compile()
    n, structure = layout["n_error"], jax.tree.structure(layout["out"])

    def call(arrays, t):
        results = runner(arrays, t)
        checks.raise_if_failed_flat(layout["error"], results[:n])
        return jax.tree.unflatten(structure, results[n:])

    return call


def _export(flat: Callable, arrays, t) -> Any:
    """`jax.export` of the program (its custom calls are the package's own FFI targets), or
    `None` when it cannot be exported (then it runs as it was traced, and is not stored);
    checkify's refusal is raised."""
    disabled = [jax.export.DisabledSafetyCheck.custom_call(n) for n in registered_targets()]
    try:
        return jax.export.export(jax.jit(flat), disabled_checks=disabled)(arrays, t)
    except ValueError as err:
        if "Checkify does not support" in str(err):
            raise
        return None
    except (TypeError, NotImplementedError):
        return None
