"""Shared timing helpers for the benchmark scripts.

- `median_time(fn, *args, repeats=20)`: median wall time of `fn(*args)` after warm-up, blocking on
  JAX results (`block_until_ready`), so that asynchronous dispatch is not mistaken for speed.
- `compile_jit(fn, *args, **static)`: jit-compiles `fn` ahead of time for `args` and returns the
  compiled callable with the compile time (tracing + lowering + XLA compilation), kept apart from
  the steady-state runs.
- `print_table(rows, columns)` and `write_json(path, payload)`: a plain-text table and a JSON file.
- `environment()`: the versions and devices, to store beside the numbers.
- `Peak`: the resident-set high-water mark of a block (`/proc/self/status` `VmHWM` after
  resetting it through `/proc/self/clear_refs`; `getrusage` where it cannot be reset).
- `ours(make, ts)` and `baseline(fn, ts)`: the convention of `run.py`'s rows, one of ours and one
  baseline measured in the same run on the same mesh: ours is built, called once at `t = 0.5`
  (compilation apart, `compile_s`), then timed as the median over the times `ts` with the
  factorizations forgotten before each call (`clear_factor_cache`); a baseline gets one warm-up
  call and the median over the same `ts`. Both inside a `Peak` block.
"""

from __future__ import annotations

import gc
import json
import pathlib
import platform
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def block(x: Any) -> Any:
    """Waits for every JAX array in the pytree `x` (NumPy values pass through)."""
    return jax.block_until_ready(x)


def median_time(
    fn: Callable[..., Any], *args: Any, repeats: int = 20, warmup: int = 2, min_time: float = 0.0
) -> dict[str, float]:
    """Median (and min, max) wall-clock seconds of `fn(*args)` over `repeats` steady-state runs.

    `warmup` calls run first and are not timed. With `min_time > 0`, more repeats run until their
    total exceeds it (for very fast calls). Results are blocked with `block_until_ready`.
    """
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    for _ in range(warmup):
        block(fn(*args))
    times: list[float] = []
    total = 0.0
    while len(times) < repeats or total < min_time:
        start = time.perf_counter()
        block(fn(*args))
        elapsed = time.perf_counter() - start
        times.append(elapsed)
        total += elapsed
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "repeats": float(len(times)),
    }


def compile_jit(
    fn: Callable[..., Any], *args: Any, static_argnames: Sequence[str] = (), **static: Any
) -> tuple[Callable[..., Any], float]:
    """Ahead-of-time `jax.jit(fn).lower(*args, **static).compile()`; returns (compiled, seconds).

    The compiled callable takes the dynamic `args` only (the `static` keywords are baked in).
    """
    names = tuple(static_argnames) or tuple(static)
    jitted = jax.jit(fn, static_argnames=names)
    start = time.perf_counter()
    compiled = jitted.lower(*args, **static).compile()
    return compiled, time.perf_counter() - start


def first_call_time(fn: Callable[..., Any], *args: Any) -> float:
    """Seconds of one blocked call (e.g. the first call of a `jax.jit` function: compile + run)."""
    start = time.perf_counter()
    block(fn(*args))
    return time.perf_counter() - start


def format_value(value: Any) -> str:
    if isinstance(value, float | np.floating):
        value = float(value)
        if value == 0 or 1e-3 <= abs(value) < 1e6:
            return f"{value:.4g}"
        return f"{value:.3e}"
    return str(value)


def print_table(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """Prints `rows` (dicts) as an aligned plain-text table and returns the text."""
    if not rows:
        return ""
    columns = list(columns) if columns is not None else list(rows[0])
    cells = [[format_value(row.get(c, "")) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    lines = [
        "  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True)),
        "  ".join("-" * w for w in widths),
    ]
    lines += ["  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    text = "\n".join(lines)
    print(text)
    return text


def environment() -> dict[str, Any]:
    """Versions and devices, stored with the results."""
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
    }


def write_json(path: str | pathlib.Path, payload: dict[str, Any]) -> pathlib.Path:
    """Writes `payload` (with `environment()` added under "environment") as indented JSON."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"environment": environment(), **payload}
    path.write_text(json.dumps(data, indent=2, default=float) + "\n")
    return path


def clear_factor_cache() -> None:
    """Forget the numeric factorizations of every live host solver (their symbolic analyses are
    kept), so that no timed call reuses another's factor."""
    from _host_solvers import CACHE

    CACHE.clear()


# memory: the resident-set high-water mark of one case


def _status_kib(field: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _maxrss_kib() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB on Linux


class Peak:
    """`with Peak() as m: ...`; then `m.peak_mib` (high-water RSS) and `m.plus_mib` (excess)."""

    def __enter__(self) -> Peak:
        gc.collect()
        self.exact = _reset_hwm() and _status_kib("VmHWM") is not None
        self.start = _status_kib("VmRSS") or 0
        self.max_before = _maxrss_kib()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.exact:
            peak = _status_kib("VmHWM") or 0
            self.peak_mib = peak / 1024
            self.plus_mib = max(peak - self.start, 0) / 1024
        else:
            peak = _maxrss_kib()
            self.peak_mib = peak / 1024
            self.plus_mib = max(peak - self.max_before, 0) / 1024

    def fmt(self) -> tuple[float, float | str]:
        return self.peak_mib, (self.plus_mib if self.exact else f"~{self.plus_mib:.4g}")


# --------------------------------------------------------------------------------------------------
# timing


def steady(fn: Callable[[Any], Any], ts: Any, clear: bool = True) -> tuple[float, Any]:
    """Median seconds of `fn(t)` over the times `ts` (cache cleared before each), last result."""
    times, out = [], None
    for t in ts:
        if clear:
            clear_factor_cache()
        start = time.perf_counter()
        out = block(fn(t))
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def strong(t: float) -> jax.Array:
    """`t` as a float64 array that is not weakly typed (so warm-up and timed calls share a trace:
    a Python float is weakly typed and a NumPy scalar is not, and `jax.jit` retraces on that)."""
    return jnp.asarray(np.float64(t))


def once(fn: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    out = block(fn())
    return time.perf_counter() - start, out


def baseline(fn: Callable[[Any], Any], ts: Any) -> dict[str, Any]:
    """One warm-up call, then the median over `ts`, in a `Peak` block."""
    with Peak() as mem:
        fn(ts[0])
        s, out = steady(fn, ts, clear=False)
    return {"s": s, "out": out, "mem": mem}


def ours(make: Callable[[], Any], ts: Any) -> dict[str, Any]:
    """Builds the interpolator, first call at t = 0.5 (compile), then the median over `ts`."""
    with Peak() as mem:
        interp = make()
        clear_factor_cache()
        first, _ = once(lambda: interp.solve(0.5))
        s, frame = steady(interp.solve, ts)
    return {
        "s": s,
        "compile_s": max(first - s, 0.0),
        "frame": frame,
        "mem": mem,
        "interp": interp,
    }
