"""Frames solved in batches of one fixed size, with a progress bar, each batch written to disk as
soon as it is computed.

One batch size means one compiled frame function for the whole run (the last batch is padded).
Writing every batch at once means that an interrupted run leaves its finished frames, which
`--resume` keeps. Used by `interpolate` and `animate` alike.
"""

from __future__ import annotations

import re
import sys
import time

from ._inputs import InputError, _one_line
from ._interrupts import check, deferred


def _progress(
    done: int, total: int, start: float, enabled: bool, note: str = "", width: int = 30
) -> None:
    """The progress bar on stderr, rewritten in place; `note` says what is under way."""
    if not enabled:
        return
    frac = done / total if total else 1.0
    bar = "#" * round(width * frac) + "." * (width - round(width * frac))
    elapsed = time.perf_counter() - start
    end = "\n" if done >= total else ""
    note = f"  ({note})" if note else ""
    sys.stderr.write(f"\r[{bar}] {done}/{total} frames  {elapsed:6.1f} s{note:<40}{end}")
    sys.stderr.flush()


def _solve_frames(interp, ts, batch: int, progress: bool, todo=None, on_batch=None, done=0):
    """The frames `todo` (indices into `ts`; default all) in batches of a fixed size (the last
    padded, so one compilation serves all), with a progress bar. `interp` has `solve(t)` and
    `V0`. `on_batch(indices, frames, stats)` is called after every batch (to write its frames at
    once); `done` frames are already complete (for the progress bar). Returns `(frames
    (len(todo), V, 2), stats {name: (n,)})`."""
    import jax.numpy as jnp
    import numpy as np

    T = len(ts)
    todo = list(range(T)) if todo is None else list(todo)
    batch = max(1, min(batch, max(len(todo), 1)))
    start = time.perf_counter()
    frames, stats = [], []
    # The first batch compiles the frame function (once per mesh size, realization and batch).
    _progress(done, T, start, progress, "compiling and solving the first batch")
    for lo in range(0, len(todo), batch):
        idx = todo[lo : lo + batch]
        chunk = np.asarray([ts[i] for i in idx], dtype=np.float64)
        n = chunk.size
        if n < batch:
            chunk = np.concatenate([chunk, np.full(batch - n, chunk[-1])])
        with deferred():  # a Ctrl-C takes effect when the batch is computed (`_interrupts`)
            frame = interp.solve(jnp.asarray(chunk))
            X = np.asarray(frame.vertices)[:n]
            st = {k: np.asarray(v)[:n] for k, v in frame.stats.items()}
        if on_batch is not None:
            on_batch(idx, X, st)
        frames.append(X)
        stats.append(st)
        _progress(done + lo + n, T, start, progress)
    check()  # a Ctrl-C that Python lost while the last batch was written
    if not frames:
        return np.zeros((0,) + tuple(np.shape(interp.V0)), dtype=np.float64), {}
    X = np.concatenate(frames)
    names = stats[0].keys()
    return X, {k: np.concatenate([s[k] for s in stats]) for k in names}


def _run_interpolation(interp, ts, batch: int, progress: bool, **kwargs):
    """`_solve_frames`, turning run-time solver errors into one-line `InputError`s."""
    try:
        return _solve_frames(interp, ts, batch, progress, **kwargs)
    except InputError:
        raise
    except Exception as err:  # equinox run-time errors (non-convergence, invalid lengths)
        from .._interpolate import raise_if_interrupted

        raise_if_interrupted(err)  # a Ctrl-C that landed in a host callback
        if progress:
            sys.stderr.write("\n")
        if isinstance(err, ValueError | RuntimeError) or type(err).__name__.endswith(
            "RuntimeError"
        ):
            msg = _one_line(err)
            # equinox wraps its message in stack traces and debugging advice; keep the message
            m = re.search(r"(?:Equinox|Eqx)RuntimeError:\s*(.*?)(?:\s*-{5,}|$)", msg)
            if m is None:
                m = re.search(r"^(.*?)(?:\s*-{5,}|$)", msg)
            raise InputError(f"the interpolation failed: {m.group(1) if m else msg}") from None
        raise


def _frame_writer(record, frame_names, X, F_file, what: str):
    """The `on_batch` of `_solve_frames`: refuses a batch with non-finite frames (naming them)
    before writing any of it, then writes each frame complete into the run's temporary folder,
    keeps it in `X` and records the batch (`record.commit`: moved into place)."""
    import numpy as np

    import jaxinterp as ji

    def write_batch(indices, frames, _stats):
        bad = [i for i, Vt in zip(indices, frames, strict=True) if not np.all(np.isfinite(Vt))]
        if bad:
            raise InputError(f"the {what} produced non-finite vertices in frames {bad[:5]}")
        for i, Vt in zip(indices, frames, strict=True):
            ji.save_mesh(record.temp_path(frame_names[i]), Vt, F_file)
            X[i] = Vt
        record.commit([frame_names[i] for i in indices])

    return write_batch
