"""Shared timing helpers for the benchmark scripts.

- `median_time(fn, *args, repeats=20)`: median wall time of `fn(*args)` after warm-up, blocking on
  JAX results (`block_until_ready`), so that asynchronous dispatch is not mistaken for speed.
- `compile_jit(fn, *args, **static)`: jit-compiles `fn` ahead of time for `args` and returns the
  compiled callable with the compile time (tracing + lowering + XLA compilation), kept apart from
  the steady-state runs.
- `print_table(rows, columns)` and `write_json(path, payload)`: a plain-text table and a JSON file.
- `environment()`: the versions and devices, to store beside the numbers.
"""

from __future__ import annotations

import json
import pathlib
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax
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
