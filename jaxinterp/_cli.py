"""The `jaxinterp` command line.

    jaxinterp interpolate SOURCE TARGET --frames 16 --blend log --realize arap --out DIR [--resume]
    jaxinterp report SOURCE TARGET FRAME... [--json PATH]
    jaxinterp demo [--out DIR] [--faces N] [--frames N]
    jaxinterp animate KEY0 KEY1 KEY2 ... --times 0,1,3 --spline bspline --fps 10 --out DIR

Exit status: 0 on success, 2 for a usage error (argparse), 1 for an input error (a missing or
malformed file, mismatched connectivity, a flipped target face, an output that would overwrite an
input or a non-empty output folder, a mesh too large for the available memory), reported as one
line on stderr. The memory estimate (`jaxinterp._memory`) is checked for the whole run before
anything is computed; `JAXINTERP_MEMORY_LIMIT` sets the memory taken as available (`2G`, `512M`)
or turns the check off (`off`).

Every file is written atomically (a temporary file in the same folder, flushed, then renamed over
the final name), so a run that is killed leaves complete files and temporary ones, never a
truncated frame. Frames are written batch by batch as they are computed; `--resume` finishes an
interrupted run: it removes the temporary files, keeps the frames that are complete and computes
the others, and writes report.json (with the errors of every frame, recomputed from the files)
and the figures as an uninterrupted run would.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import re
import secrets
import sys
import time
from collections.abc import Sequence
from typing import Any

PROG = "jaxinterp"
BLENDS = ("log", "linear", "sqrt")
REALIZATIONS = ("lscm", "arap", "aeap", "baxter", "bff", "cetm")
FRAME_RE = re.compile(r"^frame_\d{3,}\.(obj|off)$")


class InputError(Exception):
    """An error in the user's input: reported as one line, exit status 1."""


# ------------------------------------------------------------------------------------------------
# set-up and small helpers


def _jax():
    import jax

    jax.config.update("jax_enable_x64", True)
    return jax


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


def _progress(done: int, total: int, start: float, enabled: bool, width: int = 30) -> None:
    if not enabled:
        return
    frac = done / total if total else 1.0
    bar = "#" * round(width * frac) + "." * (width - round(width * frac))
    elapsed = time.perf_counter() - start
    end = "\n" if done >= total else ""
    sys.stderr.write(f"\r[{bar}] {done}/{total} frames  {elapsed:6.1f} s{end}")
    sys.stderr.flush()


def _same_file(a: pathlib.Path, b: pathlib.Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _check_outputs(outputs: Sequence[pathlib.Path], inputs: Sequence[pathlib.Path]) -> None:
    """Refuse any output that is (or resolves to) one of the inputs."""
    resolved_inputs = {p.resolve() for p in inputs}
    for out in outputs:
        if out.resolve() in resolved_inputs or any(_same_file(out, p) for p in inputs):
            raise InputError(f"refusing to overwrite the input file {out}")


def _atomic_write_text(path: pathlib.Path, text: str) -> None:
    """Write `text` to a temporary file next to `path` (flushed to disk), then rename it over
    `path`: an interrupted run leaves the old file or the new one, never a truncated one."""
    from ._io import _write_atomically

    _write_atomically(path, text)


def _fsync(path: pathlib.Path) -> None:
    """Flush a file that another library wrote to the disk (before renaming it into place)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# The temporary names of the atomic writers: `.NAME.HEX.tmp` (`save_mesh`, `_atomic_write_text`)
# and `.STEM.HEX.tmp.SUFFIX` (figures, `_plot.save_animation`).
_TEMP_RE = re.compile(r"^\.(?P<base>.+)\.[0-9a-f]{8,}\.tmp(?P<suffix>\.[A-Za-z0-9]+)?$")


def _remove_temp_files(out: pathlib.Path, names: Sequence[str]) -> list[str]:
    """Delete the temporary files that an interrupted run writing `names` into `out` left."""
    wanted = set(names)
    removed = []
    for p in out.iterdir():
        m = _TEMP_RE.match(p.name)
        if m is None or not p.is_file():
            continue
        base, suffix = m.group("base"), m.group("suffix") or ""
        if base in wanted or base + suffix in wanted:
            p.unlink()
            removed.append(p.name)
    return removed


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


def _check_exists(path: pathlib.Path, what: str) -> None:
    if not path.exists():
        raise InputError(f"{what} file not found: {path}")
    if not path.is_file():
        raise InputError(f"{what} is not a file: {path}")


def _planar(V, path: pathlib.Path):
    """Drop a constant z column (as `load_mesh` does); refuse a non-planar file."""
    import numpy as np

    if V.shape[1] == 3:
        z = V[:, 2]
        scale = float(np.ptp(V[:, :2], axis=0).max()) if len(V) else 1.0
        if len(z) and np.ptp(z) > 1e-9 * max(scale, 1.0):
            raise InputError(f"{path}: the mesh is not planar (z varies by {np.ptp(z):.3g})")
        V = V[:, :2]
    return np.ascontiguousarray(V, dtype=np.float64)


def _load_raw(path: pathlib.Path, what: str):
    """`(V (n, 2), F as in the file)`; InputError for a missing, unreadable or malformed file."""
    import jaxinterp as ji

    _check_exists(path, what)
    try:
        V, F = ji.load_mesh_raw(path)
    except ji.MeshFormatError as err:
        raise InputError(f"malformed {what} file: {_one_line(err)}") from None
    except (OSError, ValueError) as err:
        raise InputError(f"cannot read the {what} file: {_one_line(err)}") from None
    return _planar(V, path), F


def _load_pair(source: pathlib.Path, target: pathlib.Path):
    """Load and check a source/target pair: `(V0, V1, F_file, F_ccw)`."""
    import jaxinterp as ji

    V0, F0 = _load_raw(source, "source")
    V1, F1 = _load_raw(target, "target")
    try:
        ji.check_same_faces(F0, F1, names=(str(source), str(target)))
    except ValueError as err:
        raise InputError(_one_line(err)) from None
    if V0.shape != V1.shape:
        raise InputError(
            f"{source} and {target} do not share vertices: {V0.shape[0]} and {V1.shape[0]}"
        )
    try:
        V0, V1, F = ji.check_pair(V0, V1, F0, names=(str(source), str(target)))
    except ValueError as err:
        raise InputError(_one_line(err)) from None
    return V0, V1, F0, F


def _prepare_out_dir(out: pathlib.Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError(
            f"the output folder {out} is not empty; pass --force to write into it (or --resume"
            " to finish an interrupted run there)"
        )


def _errors_of_frames(V0, V1, frames, F):
    """Per-frame (|K_err|, |D_err|, flipped) as NumPy arrays, `(T, F)` each."""
    jax = _jax()
    import numpy as np

    import jaxinterp as ji

    def one(Vt):
        K_err, D_err = ji.distortion_error(V0, V1, Vt, F)
        return jax.numpy.abs(K_err), jax.numpy.abs(D_err), ji.flipped_faces(Vt, F)

    K, D, flip = jax.jit(jax.vmap(one))(jax.numpy.asarray(frames))
    return np.asarray(K), np.asarray(D), np.asarray(flip)


def _frame_summary(K, D, flip) -> dict[str, Any]:
    return {
        "mean_abs_K_err": float(K.mean()),
        "max_abs_K_err": float(K.max()),
        "mean_abs_D_err": float(D.mean()),
        "max_abs_D_err": float(D.max()),
        "flipped_faces": int(flip.sum()),
    }


def _table(rows: list[dict[str, Any]], first: str) -> str:
    head = (
        f"{first:>14} {'mean|K_err|':>12} {'max|K_err|':>12} {'mean|D_err|':>12}"
        f" {'max|D_err|':>12} {'flipped':>8}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['_label']:>14} {r['mean_abs_K_err']:12.6g} {r['max_abs_K_err']:12.6g}"
            f" {r['mean_abs_D_err']:12.6g} {r['max_abs_D_err']:12.6g} {r['flipped_faces']:8d}"
        )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# interpolate


def _solve_frames(interp, ts, batch: int, progress: bool, todo=None, on_batch=None, done=0):
    """The frames `todo` (indices into `ts`; default all) in batches of a fixed size (the last
    padded, so one compilation serves all), with a progress bar. `on_batch(indices, frames,
    stats)` is called after every batch (to write its frames at once); `done` frames are already
    complete (for the progress bar). Returns `(frames (len(todo), V, 2), stats {name: (n,)})`."""
    import jax.numpy as jnp
    import numpy as np

    T = len(ts)
    todo = list(range(T)) if todo is None else list(todo)
    batch = max(1, min(batch, max(len(todo), 1)))
    start = time.perf_counter()
    frames, stats = [], []
    _progress(done, T, start, progress)
    for lo in range(0, len(todo), batch):
        idx = todo[lo : lo + batch]
        chunk = np.asarray([ts[i] for i in idx], dtype=np.float64)
        n = chunk.size
        if n < batch:
            chunk = np.concatenate([chunk, np.full(batch - n, chunk[-1])])
        frame = interp.solve(jnp.asarray(chunk))
        X = np.asarray(frame.vertices)[:n]
        st = {k: np.asarray(v)[:n] for k, v in frame.stats.items()}
        if on_batch is not None:
            on_batch(idx, X, st)
        frames.append(X)
        stats.append(st)
        _progress(done + lo + n, T, start, progress)
    if not frames:
        return np.zeros((0,) + tuple(np.shape(interp.V0)), dtype=np.float64), {}
    X = np.concatenate(frames)
    names = stats[0].keys()
    return X, {k: np.concatenate([s[k] for s in stats]) for k in names}


def _run_interpolation(interp, ts, batch: int, progress: bool, **kwargs):
    """`_solve_frames`, turning run-time solver errors into InputError-like one-line failures."""
    try:
        return _solve_frames(interp, ts, batch, progress, **kwargs)
    except InputError:
        raise
    except Exception as err:  # equinox run-time errors (non-convergence, invalid lengths)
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


# ------------------------------------------------------------------------------------------------
# resuming an interrupted run

# Written (atomically) into the output folder when a run starts, removed when it completes: it
# tells `--resume` which run the frames there belong to when report.json is not written yet.
MANIFEST = ".jaxinterp-run.json"


def _run_identity(args, ts, n_vertices: int, n_faces: int) -> dict[str, Any]:
    """What a resumed run must share with the run it finishes."""
    return {
        "blend": args.blend,
        "realize": args.realize,
        "frame_format": args.frame_format,
        "t": [float(t) for t in ts],
        "n_vertices": n_vertices,
        "n_faces": n_faces,
    }


def _report_identity(report: dict[str, Any]) -> dict[str, Any]:
    frames = report["frames"]
    return {
        "blend": report["blend"],
        "realize": report["realize"],
        "frame_format": pathlib.Path(frames[0]["file"]).suffix[1:] if frames else None,
        "t": [float(r["t"]) for r in frames],
        "n_vertices": report["n_vertices"],
        "n_faces": report["n_faces"],
    }


def _check_resumable(out: pathlib.Path, mine: dict[str, Any], frame_names) -> dict | None:
    """Refuse to resume into a folder whose frames another run (other times, blend, ...) wrote.

    The run that wrote `out` is named by its manifest (a run that did not complete) or else by
    its report.json (a completed run). Returns that report when it describes this very run (its
    solver statistics are kept for the frames that are not recomputed), else `None`."""
    report = identity = None
    try:
        report = json.loads((out / "report.json").read_text(encoding="utf-8"))
        report_identity = _report_identity(report)
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
        report = report_identity = None
    try:
        identity = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        identity = report_identity
    has_frames = any((out / n).exists() for n in frame_names)
    if not isinstance(identity, dict):
        if has_frames:
            raise InputError(
                f"--resume: cannot tell which run wrote the frames in {out} (no report.json and"
                f" no {MANIFEST}); rerun with --force to recompute them"
            )
        return None
    diff = [k for k in mine if identity.get(k) != mine[k]]
    if diff and has_frames:
        what = ", ".join(
            "the frame times" if k == "t" else f"{k} {identity.get(k)!r} -> {mine[k]!r}"
            for k in diff
        )
        raise InputError(
            f"--resume: the frames in {out} come from a different run ({what}); resume with the"
            " same options, or rerun with --force to recompute them"
        )
    return report if report_identity == mine else None


def _complete_frame(path: pathlib.Path, n_vertices: int, F_file):
    """The vertices `(V, 2)` of a frame file that is complete (loads, the source's vertex count
    and faces, finite), else `None`."""
    import numpy as np

    import jaxinterp as ji

    if not path.is_file():
        return None
    try:
        V, F = ji.load_mesh_raw(path)
    except (OSError, ValueError):
        return None
    if V.shape[0] != n_vertices or F.shape != F_file.shape or not np.array_equal(F, F_file):
        return None
    if V.shape[1] == 3:
        if np.any(V[:, 2] != 0):
            return None
        V = V[:, :2]
    if not np.all(np.isfinite(V)):
        return None
    return np.ascontiguousarray(V, dtype=np.float64)


def _check_run_memory(ji, n_vertices: int, n_faces: int, realize: str, T: int, batch: int):
    """Refuses (one line, exit 1) a run whose estimated memory exceeds the available memory:
    all `T` frames, `batch` per call (the host solver's factor cache grows across calls), with
    the default options of `realize` on this machine. `JAXINTERP_MEMORY_LIMIT` sets the memory
    taken as available, or turns the check off (`off`)."""
    from ._memory import check_interpolation_memory
    from ._realization import realization

    try:
        check_interpolation_memory(
            n_vertices, n_faces, realization(realize), T, batch=max(1, min(batch, T))
        )
    except ValueError as err:
        raise InputError(_one_line(err)) from None


def _interpolate(args: argparse.Namespace) -> int:
    import numpy as np

    source, target = pathlib.Path(args.source), pathlib.Path(args.target)
    out = pathlib.Path(args.out)
    if args.t is not None:
        ts = np.array([args.t], dtype=np.float64)
        if not math.isfinite(args.t):
            raise InputError(f"--t must be a finite number, got {args.t}")
    else:
        if args.frames < 2:
            raise InputError(
                f"--frames must be at least 2 (or use --t for one frame), got {args.frames}"
            )
        ts = np.linspace(0.0, 1.0, args.frames)
    T = len(ts)
    width = max(3, len(str(T - 1)))
    frame_names = [f"frame_{i:0{width}d}.{args.frame_format}" for i in range(T)]
    animation = None if (args.no_animation or T < 2) else f"animation.{args.format}"
    figures = [] if args.no_figures else ["errors.png", "histograms.png"]
    if not args.no_figures and T >= 2:
        figures.append("curves.png")
    names = frame_names + figures + ["report.json"] + ([animation] if animation else [])
    outputs = [out / n for n in names]

    # Inputs before anything is written or computed.
    _check_exists(source, "source")
    _check_exists(target, "target")
    _prepare_out_dir(out, args.force or args.resume)
    _check_outputs(outputs, [source, target])
    if animation and args.format == "mp4":
        import shutil

        if shutil.which("ffmpeg") is None:
            raise InputError(
                "ffmpeg not found on the PATH, needed for --format mp4; use --format gif"
            )

    _jax()
    import jaxinterp as ji

    V0, V1, F_file, F = _load_pair(source, target)
    _check_run_memory(ji, V0.shape[0], F.shape[0], args.realize, T, args.batch)
    identity = _run_identity(args, ts, int(V0.shape[0]), int(F.shape[0]))
    previous = None
    if args.resume and out.is_dir():
        previous = _check_resumable(out, identity, frame_names)
    try:
        interp = ji.Interpolator(V0, V1, F, blend=args.blend, realize=args.realize)
    except ValueError as err:
        raise InputError(_one_line(err)) from None

    # The frames already complete (--resume), the temporary files of an interrupted run.
    X = np.zeros((T,) + V0.shape, dtype=np.float64)
    done: list[int] = []
    if out.is_dir() and (args.resume or args.force):
        _remove_temp_files(out, names + [MANIFEST])
    if args.resume and out.is_dir():
        for i, name in enumerate(frame_names):
            Vt = _complete_frame(out / name, V0.shape[0], F_file)
            if Vt is not None:
                X[i] = Vt
                done.append(i)
    out.mkdir(parents=True, exist_ok=True)
    if args.force and not args.resume:  # frames of an earlier run that this one does not rewrite
        keep = set(frame_names)
        for p in out.iterdir():
            if FRAME_RE.match(p.name) and p.name not in keep and p.is_file():
                _check_outputs([p], [source, target])
                p.unlink()
    _atomic_write_text(out / MANIFEST, json.dumps(identity, indent=2) + "\n")

    kept = set(done)
    todo = [i for i in range(T) if i not in kept]

    def write_batch(indices, frames, _stats):
        bad = [i for i, Vt in zip(indices, frames, strict=True) if not np.all(np.isfinite(Vt))]
        if bad:
            raise InputError(f"the interpolation produced non-finite vertices in frames {bad[:5]}")
        for i, Vt in zip(indices, frames, strict=True):
            ji.save_mesh(out / frame_names[i], Vt, F_file)  # atomic: temporary file, rename
            X[i] = Vt

    progress = sys.stderr.isatty() if args.progress is None else args.progress
    t_start = time.perf_counter()
    _, new_stats = _run_interpolation(
        interp, ts, args.batch, progress, todo=todo, on_batch=write_batch, done=len(done)
    )
    elapsed = time.perf_counter() - t_start

    # Solver statistics: of this run's frames, and of the kept frames from the earlier report.
    stats_rows: list[dict[str, Any] | None] = [None] * T
    for k, i in enumerate(todo):
        stats_rows[i] = {name: _number(v[k]) for name, v in new_stats.items()}
    if previous is not None and len(previous["frames"]) == T:
        for i in done:
            old = previous["frames"][i]
            if old.get("file") == frame_names[i] and isinstance(old.get("stats"), dict):
                stats_rows[i] = old["stats"]

    # The errors of every frame, computed from the vertices as written (bit-exact in the files).
    K, D, flip = _errors_of_frames(V0, V1, X, F)
    frames_report = []
    for i in range(T):
        row = {"index": i, "t": float(ts[i]), "file": frame_names[i]}
        row.update(_frame_summary(K[i], D[i], flip[i]))
        row["stats"] = stats_rows[i]
        frames_report.append(row)
    mid = int(np.argmin(np.abs(ts - 0.5)))
    report = {
        "source": str(source),
        "target": str(target),
        "blend": args.blend,
        "realize": args.realize,
        "n_vertices": int(V0.shape[0]),
        "n_faces": int(F.shape[0]),
        "n_frames": T,
        "solve_seconds": elapsed,
        "summary": {
            "max_abs_K_err": float(K.max()),
            "max_abs_D_err": float(D.max()),
            "mean_abs_K_err": float(K.mean()),
            "mean_abs_D_err": float(D.mean()),
            "max_flipped_faces": int(flip.sum(axis=1).max()),
            "middle_frame": mid,
        },
        "animation": animation,
        "figures": figures,
        "frames": frames_report,
    }
    if args.resume:
        report["resumed_frames"] = done  # kept from the interrupted run, not recomputed

    if figures:
        _write_figures(out, V0, V1, F, X, ts, K, D, mid, args)
    if animation:
        from . import _plot

        titles = [f"t = {t:.3f}" for t in ts]
        values = {"D": D, "K": K}.get(args.color)
        _plot.save_animation(
            X, F, out / animation, values=values, fps=args.fps, titles=titles,
            texture_from=V0 if args.color == "texture" else None,
            label=f"|{args.color}_err|" if values is not None else None,
        )  # fmt: skip
    _atomic_write_text(out / "report.json", json.dumps(report, indent=2) + "\n")
    (out / MANIFEST).unlink(missing_ok=True)  # the run is complete: report.json names it now

    s = report["summary"]
    resumed = f", {len(done)} kept from the interrupted run" if args.resume else ""
    print(
        f"wrote {T} frame(s) of {F.shape[0]} faces to {out} ({args.blend} blending, {args.realize}"
        f" realization, {elapsed:.1f} s{resumed}): max |K_err| {s['max_abs_K_err']:.4g}, max"
        f" |D_err| {s['max_abs_D_err']:.4g}, at most {s['max_flipped_faces']} flipped face(s)"
    )
    return 0


def _write_figures(out, V0, V1, F, X, ts, K, D, mid, args) -> None:
    from . import _plot

    t = ts[mid]
    fig = _plot._figure(figsize=(13.0, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    _plot.frame_errors(X[mid], F, None, ax=axes[0], texture_from=V0, title=f"texture, t = {t:.3g}")
    _plot.frame_errors(X[mid], F, K[mid], ax=axes[1], title="|K_err|")
    _plot.frame_errors(X[mid], F, D[mid], ax=axes[2], title="|D_err|")
    fig.suptitle(f"{args.blend} blending, {args.realize}: frame {mid} (t = {t:.3g})")
    _save_figure(fig, out / "errors.png")
    fig = _plot.error_histograms(K[mid], D[mid], title=f"frame {mid} (t = {t:.3g})")
    _save_figure(fig, out / "histograms.png")
    if len(ts) >= 2:
        fig = _plot.distortion_curves(
            V0, V1, X, ts, F, title=f"{args.blend} blending, {args.realize}"
        )
        _save_figure(fig, out / "curves.png")


def _save_figure(fig, path: pathlib.Path) -> None:
    tmp = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        _fsync(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# ------------------------------------------------------------------------------------------------
# report


def _report(args: argparse.Namespace) -> int:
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

    V0, F0 = _load_raw(source, "source")
    V1, F1 = _load_raw(target, "target")
    try:
        ji.check_same_faces(F0, F1, names=(str(source), str(target)))
    except ValueError as err:
        raise InputError(_one_line(err)) from None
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
    text = json.dumps(report, indent=2) + "\n"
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
        json_path.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write_text(json_path, json.dumps(report, indent=2) + "\n")
    return 0


# ------------------------------------------------------------------------------------------------
# demo


def _demo(args: argparse.Namespace) -> int:
    _jax()
    from ._demo import run_demo

    kwargs = {"n_faces": args.faces, "n_frames": args.frames, "deformation": args.deformation}
    try:
        run_demo(
            pathlib.Path(args.out),
            progress=_demo_progress,
            **{k: v for k, v in kwargs.items() if v is not None},
        )
    except (ValueError, OSError) as err:
        raise InputError(_one_line(err)) from None
    return 0


def _demo_progress(line: str) -> None:
    print(line, flush=True)


# ------------------------------------------------------------------------------------------------
# the parser


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def _face_count(text: str) -> int:
    n = _positive_int(text)
    if n < 8:
        raise argparse.ArgumentTypeError(f"must be at least 8, got {n}")
    return n


def _frame_count(text: str) -> int:
    n = _positive_int(text)
    if n < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2 (use --t for one frame), got {n}")
    return n


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return x


def _finite_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return x


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Planar shape interpolation with logarithmic metric blending (Feldman & Ben-Chen,"
            " SIGGRAPH 2025). Interpolate between two poses of a triangle mesh, and measure the"
            " conformal (K) and area (D) distortion errors of the frames (Eq. 5-6)."
        ),
        epilog=(
            "Exit status: 0 on success, 2 for a usage error, 1 for an input error (missing or"
            " malformed file, mismatched connectivity, flipped target face, an output that would"
            " overwrite an input or a non-empty output folder without --force, a mesh too large"
            " for the available memory; JAXINTERP_MEMORY_LIMIT=2G sets the memory taken as"
            " available, JAXINTERP_MEMORY_LIMIT=off skips that check)."
        ),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "interpolate",
        help="interpolate between two meshes; write frames, an animation and a distortion report",
        description=(
            "Interpolate from SOURCE to TARGET (OBJ or OFF planar triangle meshes with the same"
            " faces, no face flipped in the target) and write into --out: the frames"
            " (frame_000.obj, ...), an animation (animation.gif), the figures errors.png (texture,"
            " |K_err| and |D_err| at the frame nearest t = 0.5), histograms.png and curves.png"
            " (log K(t), log D(t) of selected faces), and report.json (per frame: t, mean and max"
            " |K_err| and |D_err|, flipped faces and the solver statistics)."
        ),
    )
    p.add_argument("source", metavar="SOURCE", help="the source mesh (.obj or .off), t = 0")
    p.add_argument("target", metavar="TARGET", help="the target mesh (.obj or .off), t = 1")
    p.add_argument(
        "--out",
        "-o",
        required=True,
        metavar="DIR",
        help="the output folder (created if missing; must be empty unless --force)",
    )
    when = p.add_mutually_exclusive_group()
    when.add_argument(
        "--frames",
        "-n",
        type=_frame_count,
        default=16,
        metavar="N",
        help="the number of frames, at t = linspace(0, 1, N) (default 16; at least 2)",
    )
    when.add_argument(
        "--t",
        type=_finite_float,
        default=None,
        metavar="T",
        help=(
            "compute one frame at this time instead (no animation, no curves); t outside [0, 1] "
            "extrapolates"
        ),
    )
    p.add_argument(
        "--blend",
        choices=BLENDS,
        default="log",
        help=(
            "the blending: log (the paper's, Eq. 3), linear (Chen et al. 2013, Eq. 2) or sqrt "
            "(Alexa et al. 2000, Eq. 4); default log"
        ),
    )
    p.add_argument(
        "--realize",
        choices=REALIZATIONS,
        default="arap",
        help=(
            "the realization: lscm, Local/Global arap or aeap, baxter (Baxter et al. 2008), or the "
            "edge-length realizations bff and cetm; default arap"
        ),
    )
    p.add_argument(
        "--force",
        "-f",
        action="store_true",
        help=(
            "write into a non-empty output folder (overwriting earlier results there; inputs are "
            "never overwritten)"
        ),
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help=(
            "finish an interrupted run in --out (no --force needed): frames already there that are"
            " complete (they load, with the source's vertices and faces) are kept, the others"
            " computed; report.json and the figures cover all frames. The options must be those"
            " of the interrupted run"
        ),
    )
    p.add_argument(
        "--format",
        choices=("gif", "mp4"),
        default="gif",
        help="the animation format: gif (Pillow) or mp4 (needs ffmpeg on the PATH); default gif",
    )
    p.add_argument("--no-animation", action="store_true", help="do not write the animation")
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="do not write the PNG figures (report.json is still written)",
    )
    p.add_argument(
        "--color",
        choices=("D", "K", "texture", "none"),
        default="D",
        help=(
            "what colours the animation's faces: |D_err| (default), |K_err|, a checkerboard "
            "texture of the source, or nothing"
        ),
    )
    p.add_argument(
        "--fps",
        type=_positive_float,
        default=10.0,
        help="frames per second of the animation (default 10)",
    )
    p.add_argument(
        "--frame-format",
        choices=("obj", "off"),
        default="obj",
        help="the file type of the frames (default obj)",
    )
    p.add_argument(
        "--batch",
        type=_positive_int,
        default=8,
        metavar="B",
        help=(
            "frames computed per batched (vmapped) call; the progress bar advances per batch "
            "(default 8)"
        ),
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="show a progress bar on stderr (default: when stderr is a terminal)",
    )
    p.set_defaults(func=_interpolate)

    r = sub.add_parser(
        "report",
        help="the distortion errors of frames made by any tool",
        description=(
            "Compute the distortion errors (Eq. 5-6) of FRAME meshes between SOURCE and TARGET:"
            " per frame the mean and max |K_err| and |D_err| and the number of flipped faces."
            " Every file must have the source's vertices count and faces, row for row."
        ),
    )
    r.add_argument("source", metavar="SOURCE", help="the source mesh (.obj or .off)")
    r.add_argument("target", metavar="TARGET", help="the target mesh (.obj or .off)")
    r.add_argument("frames", metavar="FRAME", nargs="+", help="frame meshes to measure")
    r.add_argument(
        "--json",
        metavar="PATH",
        default=None,
        help="also write the report as JSON to PATH ('-': print only the JSON, on stdout)",
    )
    r.set_defaults(func=_report)

    d = sub.add_parser(
        "demo",
        help="run the demo on a built-in shape",
        description=(
            "Interpolate a built-in shape (a figure outline) to a deformed pose of it with every"
            " blending and realization, write the frames, animations and a summary into --out"
            " (files there are overwritten), and print a table of the distortion errors at"
            " t = 0.5."
        ),
    )
    d.add_argument(
        "--out",
        "-o",
        default="demo_out",
        metavar="DIR",
        help="the output folder of the demo (default demo_out)",
    )
    d.add_argument(
        "--faces",
        type=_face_count,
        default=1000,
        metavar="N",
        help="faces of the built-in mesh, about (default 1000; at least 8)",
    )
    d.add_argument(
        "--frames",
        type=_frame_count,
        default=None,
        metavar="N",
        help="frames per method of the demo's animations (default: the demo's, 9)",
    )
    d.add_argument(
        "--deformation",
        choices=("tutte", "arap", "cauchy"),
        default="tutte",
        help=(
            "the built-in target: tutte (high distortion, the default), arap (handles: low "
            "distortion) or cauchy (conformal)"
        ),
    )
    d.set_defaults(func=_demo)
    from ._cli_animate import add_parser as add_animate  # the `animate` command (keyframes)

    add_animate(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the `jaxinterp` command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
