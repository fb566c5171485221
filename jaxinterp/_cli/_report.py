"""The distortion report: the errors of frames (Eq. 5-6), report.json, and the `report` command.

Per frame, the mean and max of `|K_err|` and `|D_err|` over the faces and the number of flipped
faces, computed from the vertices as written to the files. JSON reports are strict JSON: a value
that is not finite (a collapsed face has an infinite distortion) is `null`, with a `null_reason`.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
from typing import Any

from . import _run_record
from ._inputs import (
    InputError,
    _check_exists,
    _check_outputs,
    _jax,
    _load_raw,
    _load_same_faces,
    _one_line,
)


def _number(x: Any) -> Any:
    """A NumPy/JAX scalar as a JSON-safe Python number (bool, int, float; NaN/Inf as None)."""
    import numpy as np

    x = np.asarray(x)
    if x.ndim:
        return [_number(v) for v in x.tolist()]
    v = x.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _errors_of_frames(V0, V1, frames, F):
    """Per-frame (|K_err|, |D_err|, flipped) as NumPy arrays, `(T, F)` each.

    One program over all frames, whose run-time checks (a non-finite vertex) are a status it
    returns (`jaxinterp.solve._checks`, through `checkify`) rather than host callbacks, so that
    JAX's persistent compilation cache keeps it for the next run; a failed check raises
    `CheckFailed` with its message."""
    jax = _jax()
    import numpy as np
    from jax.experimental import checkify

    import jaxinterp as ji

    from ..solve._checks import Checks, recording

    checks = Checks()

    def errors(V0, V1, X, F):
        def one(Vt):
            K_err, D_err = ji.distortion_error(V0, V1, Vt, F)
            return jax.numpy.abs(K_err), jax.numpy.abs(D_err), ji.flipped_faces(Vt, F)

        with recording(checks):
            return jax.vmap(one)(X)

    program = jax.jit(checkify.checkify(errors, errors=checkify.user_checks))
    jnp = jax.numpy
    error, (K, D, flip) = program(jnp.asarray(V0), jnp.asarray(V1), jnp.asarray(frames), F)
    checks.raise_if_failed(error)
    return np.asarray(K), np.asarray(D), np.asarray(flip)


def _nulls(row: dict[str, Any]) -> dict[str, Any]:
    """`row` with every float that is not finite set to `None`, and a `"null_reason"`."""
    bad = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        for k in bad:
            row[k] = None
        row["null_reason"] = (
            f"{', '.join(bad)} not finite: a face of the frame is collapsed (zero area), so its"
            " distortion is infinite"
        )
    return row


def _frame_summary(K, D, flip) -> dict[str, Any]:
    """Mean and max `|K_err|`, `|D_err|` and the flipped faces of a frame (`_nulls`)."""
    row = {
        "mean_abs_K_err": float(K.mean()),
        "max_abs_K_err": float(K.max()),
        "mean_abs_D_err": float(D.mean()),
        "max_abs_D_err": float(D.max()),
        "flipped_faces": int(flip.sum()),
    }
    return _nulls(row)


def _run_summary(K, D, flip, mid: int) -> dict[str, Any]:
    """The summary of a run's report.json: the largest and mean errors over all `(T, F)`
    faces of all frames, the most flipped faces in a frame, and the middle frame's index."""
    return _nulls(
        {
            "max_abs_K_err": float(K.max()),
            "max_abs_D_err": float(D.max()),
            "mean_abs_K_err": float(K.mean()),
            "mean_abs_D_err": float(D.mean()),
            "max_flipped_faces": int(flip.sum(axis=1).max()),
            "middle_frame": mid,
        }
    )


def _g(x: Any) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def _cell(x: Any) -> str:
    return f"{'n/a':>12}" if x is None else f"{x:12.6g}"


def _table(rows: list[dict[str, Any]], first: str) -> str:
    head = (
        f"{first:>14} {'mean|K_err|':>12} {'max|K_err|':>12} {'mean|D_err|':>12}"
        f" {'max|D_err|':>12} {'flipped':>8}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['_label']:>14} {_cell(r['mean_abs_K_err'])} {_cell(r['max_abs_K_err'])}"
            f" {_cell(r['mean_abs_D_err'])} {_cell(r['max_abs_D_err'])} {r['flipped_faces']:8d}"
        )
    return "\n".join(lines)


def _finish_run(record, report: dict[str, Any]) -> None:
    """Writes and records report.json (strict JSON), then marks the run complete."""
    from ..inputs._atomic import write_atomically

    write_atomically(record.temp_path("report.json"), _run_record.strict_json(report))
    record.commit(["report.json"])
    record.finish()


def report(args: argparse.Namespace) -> int:
    """`jaxinterp report SOURCE TARGET FRAME... [--json PATH]`: the errors of frames that any
    tool made, as a table (or JSON on stdout with `--json -`)."""
    import numpy as np

    source, target = pathlib.Path(args.source), pathlib.Path(args.target)
    frames = [pathlib.Path(p) for p in args.frames]
    for p, what in [(source, "source"), (target, "target")] + [(f, "frame") for f in frames]:
        _check_exists(p, what)
    json_path = pathlib.Path(args.json) if args.json and args.json != "-" else None
    if json_path is not None:
        _check_outputs([json_path], [source, target, *frames])
        if json_path.exists() and not json_path.is_file():
            raise InputError(f"--json {json_path} exists and is not a file")

    _jax()
    import jaxinterp as ji

    V0, F0, V1 = _load_same_faces(source, target)
    try:
        V0, F = ji.validate_mesh(V0, F0, name=str(source))
    except ValueError as err:
        raise InputError(_one_line(err)) from None
    if V1.shape != V0.shape:
        raise InputError(f"{target} has {V1.shape[0]} vertices, the source {V0.shape[0]}")
    Xs = []
    for f in frames:
        Vt, Ft = _load_raw(f, "frame")
        try:
            ji.check_same_faces(F0, Ft, names=(str(source), str(f)))
        except ValueError as err:
            raise InputError(_one_line(err)) from None
        if Vt.shape != V0.shape:
            raise InputError(f"{f} has {Vt.shape[0]} vertices, the source {source} {V0.shape[0]}")
        if not np.all(np.isfinite(Vt)):
            raise InputError(f"{f}: non-finite vertex coordinates")
        Xs.append(Vt)
    K, D, flip = _errors_of_frames(V0, V1, np.stack(Xs), F)
    rows = []
    for i, f in enumerate(frames):
        row = {"file": str(f)}
        row.update(_frame_summary(K[i], D[i], flip[i]))
        rows.append(row)
    report = {
        "source": str(source),
        "target": str(target),
        "n_vertices": int(V0.shape[0]),
        "n_faces": int(F.shape[0]),
        "frames": rows,
    }
    text = _run_record.strict_json(report)
    if args.json == "-":
        sys.stdout.write(text)
        return 0
    for r in rows:
        name = pathlib.Path(r["file"]).name
        r["_label"] = name if len(name) <= 14 else "..." + name[-11:]
    print(_table(rows, "frame"))
    for r in rows:
        del r["_label"]
    if json_path is not None:
        from ..inputs._atomic import write_atomically

        json_path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(json_path, text)
    return 0
