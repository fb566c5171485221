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

Every file is written complete into the run's temporary folder inside the output folder, recorded
with its content hash in the run's manifest `.jaxinterp-run.json` (with the content hashes of the
inputs and the options), then renamed into place (`jaxinterp._run_record`): a run that is killed
leaves complete files, never a truncated frame. Frames are written batch by batch as they are
computed; `--resume` finishes an interrupted run: it refuses other inputs or options (saying which
differ), keeps the frames whose content is the recorded one and computes the others, and writes
report.json (with the errors of every frame, recomputed from the files) and the figures as an
uninterrupted run would. `--force` deletes only the files that a manifest records this tool
writing there (never an input). A single Ctrl-C stops the run with exit status 130. JSON reports
are strict JSON (`null`, with a `null_reason`, for a value that is not finite).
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

from . import _run_record
from ._realize_names import realization_names

PROG = "jaxinterp"
BLENDS = ("log", "linear", "sqrt")
FRAME_RE = re.compile(r"^frame_\d{3,}\.(obj|off)$")


class InputError(Exception):
    """An error in the user's input: reported as one line, exit status 1."""


# ------------------------------------------------------------------------------------------------
# set-up and small helpers


def _jax():
    import jax

    from .._cache import use_compilation_cache

    jax.config.update("jax_enable_x64", True)
    use_compilation_cache()  # compiled programs kept for the next run (JAXINTERP_CACHE_DIR)
    return jax


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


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
    from ..inputs._io import _write_atomically

    _write_atomically(path, text)


def _fsync(path: pathlib.Path) -> None:
    """Flush a file that another library wrote to the disk (before renaming it into place)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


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
    """Drop a constant z column; refuse a non-planar file: the library's own rule
    (`jaxinterp._mesh.PLANAR_RTOL`, relative to the bounding box, as `load_mesh` applies)."""
    from ..geometry._mesh import _check_vertices

    try:
        return _check_vertices(V, str(path))
    except ValueError as err:
        raise InputError(_one_line(err)) from None


def _size_hint(path: pathlib.Path) -> tuple[int, int]:
    """`(n_vertices, n_faces)` of a mesh file from a scan of its bytes, without parsing it (the
    counts of `v ` and `f ` lines of an OBJ file, the header of an OFF file), so that the memory
    check can refuse a mesh far too large before the parse and the mesh checks take minutes.
    `(3, 1)` (no refusal) when the file does not look like either."""
    try:
        data = path.read_bytes()
    except OSError:
        return 3, 1
    if path.suffix.lower() == ".obj":
        count = lambda key: data.count(b"\n" + key) + data.startswith(key)
        return max(3, count(b"v ")), max(1, count(b"f "))
    for line in data[:4096].splitlines()[1:]:  # the counts after the OFF header
        tokens = line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            try:
                return max(3, int(tokens[0])), max(1, int(tokens[1]))
            except ValueError:
                break
    return 3, 1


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
    """Mean and max `|K_err|`, `|D_err|` and the flipped faces of a frame; a value that is not
    finite (a face collapsed in the frame has an infinite distortion) is `None`, and
    `"null_reason"` says why (report.json is strict JSON)."""
    row = {
        "mean_abs_K_err": float(K.mean()),
        "max_abs_K_err": float(K.max()),
        "mean_abs_D_err": float(D.mean()),
        "max_abs_D_err": float(D.max()),
        "flipped_faces": int(flip.sum()),
    }
    return _nulls(row)


def _nulls(row: dict[str, Any]) -> dict[str, Any]:
    bad = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        for k in bad:
            row[k] = None
        row["null_reason"] = (
            f"{', '.join(bad)} not finite: a face of the frame is collapsed (zero area), so its"
            " distortion is infinite"
        )
    return row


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
    # The first batch compiles the frame function (once per mesh size, realization and batch).
    _progress(done, T, start, progress, "compiling and solving the first batch")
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


# ------------------------------------------------------------------------------------------------
# resuming an interrupted run

# The run's record in its output folder (`jaxinterp._run_record`): the inputs' content hashes,
# the options, and every file the run wrote with its content hash.
MANIFEST = _run_record.MANIFEST


def _run_identity(args, ts, n_vertices: int, n_faces: int) -> dict[str, Any]:
    """The options a resumed run must share with the run it finishes."""
    return {
        "blend": args.blend,
        "realize": args.realize,
        "frame_format": args.frame_format,
        "t": [float(t) for t in ts],
        "n_vertices": n_vertices,
        "n_faces": n_faces,
    }


def _check_resumable(
    out: pathlib.Path, mine: dict[str, Any], frame_names, manifest: dict[str, Any] | None
) -> tuple[dict | None, dict[str, str]]:
    """Refuse to resume into a folder whose frames another run (other inputs, times, blend,
    ...) wrote, saying what differs. Returns `(report, kept)`: the earlier report.json when the
    recorded run completed (its solver statistics are kept for the frames not recomputed), and
    the files the manifest records with their current content."""
    has_frames = any((out / n).exists() for n in frame_names)
    if manifest is None:
        if has_frames:
            raise InputError(
                f"--resume: cannot tell which run wrote the frames in {out} (no {MANIFEST} of"
                " this version of jaxinterp records them); rerun with --force into an empty"
                " folder, or remove them"
            )
        return None, {}
    diff = _run_record.differences(manifest["identity"], mine)
    if diff and (has_frames or manifest["written"]):
        raise InputError(
            f"--resume: the frames in {out} come from a different run ({'; '.join(diff)});"
            " resume with the same inputs and options, or rerun with --force to recompute them"
        )
    kept = _run_record.recorded_files(out, manifest)
    report = None
    if manifest.get("complete") and "report.json" in kept:
        try:
            report = json.loads((out / "report.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            report = None
    return report, kept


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


#: Bytes the command line holds per frame besides the frames themselves: its report row (a
#: dict, then JSON text), the frame's name and statistics (measured: about 2 kB).
CLI_FRAME_BYTES = 2500

_CLI_ADVICE = (
    "compute fewer frames (--frames, or several runs), fewer per call (a smaller --batch), or"
    " use a coarser mesh"
)


def _check_run_memory(ji, n_vertices: int, n_faces: int, realize: str, T: int, batch: int):
    """Refuses (one line, exit 1) a run whose estimated memory exceeds the available memory:
    all `T` frames, `batch` per call (the host solver's factor cache grows across calls), with
    the default options of `realize` on this machine, plus what the command line keeps per
    frame (the frames, their errors, report rows). `JAXINTERP_MEMORY_LIMIT` sets the memory
    taken as available, or turns the check off (`off`). Called first with the sizes counted in
    the source file's lines (`_size_hint`, before it is parsed), then with the parsed mesh."""
    from ..realize import realization
    from ..solve._memory import check_interpolation_memory

    extra = T * (CLI_FRAME_BYTES + 4 * 16 * n_vertices + 17 * n_faces)
    try:
        check_interpolation_memory(
            n_vertices, n_faces, realization(realize), T, batch=max(1, min(batch, T)),
            extra=extra, advice=_CLI_ADVICE,
        )  # fmt: skip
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
        # before any per-frame list, and before the files are parsed (their line counts)
        _check_run_memory(None, *_size_hint(source), args.realize, args.frames, args.batch)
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

    if args.t is not None:  # one frame: before parsing, from the file's line counts
        _check_run_memory(ji, *_size_hint(source), args.realize, T, args.batch)
    V0, V1, F_file, F = _load_pair(source, target)
    _check_run_memory(ji, V0.shape[0], F.shape[0], args.realize, T, args.batch)
    inputs = [source, target]
    options = _run_identity(args, ts, int(V0.shape[0]), int(F.shape[0]))
    identity = _run_record.identity(options, {"source": source, "target": target})
    manifest = _run_record.read_manifest(out) if out.is_dir() else None
    previous: dict | None = None
    kept: dict[str, str] = {}
    if args.resume and out.is_dir():
        previous, kept = _check_resumable(out, identity, frame_names, manifest)
    try:
        interp = ji.Interpolator(V0, V1, F, blend=args.blend, realize=args.realize)
    except ValueError as err:
        raise InputError(_one_line(err)) from None
    try:
        from .._interpolate import _check_extrapolation

        _check_extrapolation(interp, ts.reshape(()) if args.t is not None else ts)  # before writing
    except ValueError as err:
        raise InputError(_one_line(err)) from None

    record, X, done, created = _start_run(
        args, out, identity, manifest, kept, inputs, frame_names, V0.shape[0], F_file
    )
    try:
        return _interpolate_into(
            args, record, interp, ts, X, done, V0, V1, F_file, F, frame_names, figures,
            animation, previous,
        )  # fmt: skip
    except BaseException:
        record.abandon(created)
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


def _write_animation(record, name, X, F, K, D, V0, titles, args) -> None:
    """The run's animation `name`, coloured as `--color` says (|D_err|, |K_err| on the run's
    scale, `_color_max`; the checkerboard of `V0`; nothing), written and recorded."""
    from ..plot import _plot

    values = {"D": D, "K": K}.get(args.color)
    _plot.save_animation(
        X, F, record.temp_path(name), values=values, fps=args.fps, titles=titles,
        texture_from=V0 if args.color == "texture" else None,
        label=f"|{args.color}_err|" if values is not None else None,
        vmin=0.0, vmax=None if values is None else _color_max(values, args),
        size=_animation_size(F.shape[0]),
    )  # fmt: skip
    record.commit([name])


def _finish_run(record, report: dict[str, Any]) -> None:
    """Writes and records report.json (strict JSON), then marks the run complete."""
    _atomic_write_text(record.temp_path("report.json"), _run_record.strict_json(report))
    record.commit(["report.json"])
    record.finish()


def _start_run(args, out, identity, manifest, kept, inputs, frame_names, n_vertices, F_file):
    """Opens the run's record in `out` (`_run_record.RunRecord`) after removing the temporary
    folders of recorded runs and, with `--force` (not `--resume`), the files they recorded.
    Returns `(record, X, done, created)`: the frames `X` `(T, V, 2)` with the rows `done`
    filled from the complete frames that `--resume` keeps (recorded with their content), and
    whether `out` was created (for `record.abandon`)."""
    import numpy as np

    X = np.zeros((len(frame_names), n_vertices, 2), dtype=np.float64)
    done = []
    created = not out.exists()
    if out.is_dir():
        _run_record.remove_temp_folders(out, manifest, inputs)
        if args.force and not args.resume:
            _run_record.remove_recorded(out, manifest, inputs)
    if args.resume:
        for i, name in enumerate(frame_names):
            Vt = _complete_frame(out / name, n_vertices, F_file) if name in kept else None
            if Vt is not None:
                X[i] = Vt
                done.append(i)
    out.mkdir(parents=True, exist_ok=True)
    record = _run_record.RunRecord(out, identity, previous=manifest, kept=kept)
    record.start()
    return record, X, done, created


def _interpolate_into(
    args, record, interp, ts, X, done, V0, V1, F_file, F, frame_names, figures, animation, previous
) -> int:
    """The frames, figures, animation and report of `_interpolate`, each written complete into
    the run's temporary folder, recorded, then moved into place (`_run_record.RunRecord`)."""
    import numpy as np

    source, target = pathlib.Path(args.source), pathlib.Path(args.target)
    out = record.out
    T = len(ts)
    kept = set(done)
    todo = [i for i in range(T) if i not in kept]

    write_batch = _frame_writer(record, frame_names, X, F_file, "interpolation")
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
    if previous is not None and len(previous.get("frames", [])) == T:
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
    summary = _nulls(
        {
            "max_abs_K_err": float(K.max()),
            "max_abs_D_err": float(D.max()),
            "mean_abs_K_err": float(K.mean()),
            "mean_abs_D_err": float(D.mean()),
            "max_flipped_faces": int(flip.sum(axis=1).max()),
            "middle_frame": mid,
        }
    )
    report = {
        "source": str(source),
        "target": str(target),
        "blend": args.blend,
        "realize": args.realize,
        "n_vertices": int(V0.shape[0]),
        "n_faces": int(F.shape[0]),
        "n_frames": T,
        "solve_seconds": elapsed,
        "summary": summary,
        "animation": animation,
        "figures": figures,
        "frames": frames_report,
    }
    if args.resume:
        report["resumed_frames"] = done  # kept from the interrupted run, not recomputed

    if figures:
        _write_figures(record, V0, V1, F, X, ts, K, D, mid, args)
        record.commit(figures)
    if animation:
        titles = [f"t = {t:.3f}" for t in ts]
        _write_animation(record, animation, X, F, K, D, V0, titles, args)
    _finish_run(record, report)

    s = report["summary"]
    resumed = f", {len(done)} kept from the interrupted run" if args.resume else ""
    print(
        f"wrote {T} frame(s) of {F.shape[0]} faces to {out} ({args.blend} blending, {args.realize}"
        f" realization, {elapsed:.1f} s{resumed}): max |K_err| {_g(s['max_abs_K_err'])}, max"
        f" |D_err| {_g(s['max_abs_D_err'])}, at most {s['max_flipped_faces']} flipped face(s)"
    )
    return 0


def _write_figures(record, V0, V1, F, X, ts, K, D, mid, args) -> None:
    from ..plot import _plot

    out = record.tmp

    t = ts[mid]
    fig = _plot._figure(figsize=(13.0, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    _plot.frame_errors(X[mid], F, None, ax=axes[0], texture_from=V0, title=f"texture, t = {t:.3g}")
    for ax, E, name in ((axes[1], K, "|K_err|"), (axes[2], D, "|D_err|")):
        hi = _color_max(E, args)  # the animation's scale, so that the two can be compared
        _plot.frame_errors(X[mid], F, E[mid], ax=ax, title=name, vmin=0.0, vmax=hi)
    fig.suptitle(f"{args.blend} blending, {args.realize}: frame {mid} (t = {t:.3g})")
    _save_figure(fig, out / "errors.png")
    fig = _plot.error_histograms(K[mid], D[mid], title=f"frame {mid} (t = {t:.3g})")
    _save_figure(fig, out / "histograms.png")
    if len(ts) >= 2:
        fig = _plot.distortion_curves(
            V0, V1, X, ts, F, title=f"{args.blend} blending, {args.realize}"
        )
        _save_figure(fig, out / "curves.png")


def _color_max(E, args) -> float | None:
    """The run's upper colour limit of the absolute errors `E` `(T, F)`: `--color-max`, or the
    largest finite value over all frames (`None` when every error is zero: the colour bar then
    says "all faces 0")."""
    import numpy as np

    if args.color_max is not None:
        return float(args.color_max)
    finite = E[np.isfinite(E)]
    hi = float(finite.max()) if finite.size else 0.0
    return hi if hi > 0 else None


def _animation_size(n_faces: int) -> float:
    """The animation's frame size in inches (at 100 dpi): larger for finer meshes, so that their
    faces stay visible (4 in up to 3000 faces, 6 in from 30000)."""
    import numpy as np

    return float(np.clip(4.0 + 2.0 * np.log10(max(n_faces, 1) / 3000.0), 4.0, 6.0))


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
        json_path.parent.mkdir(parents=True, exist_ok=True)
        _atomic_write_text(json_path, text)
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
        choices=realization_names() or None,
        default="arap",
        help="the realization, by its name in jaxinterp.realize.registry(); default arap",
    )
    p.add_argument(
        "--force",
        "-f",
        action="store_true",
        help=(
            "write into a non-empty output folder: the files an earlier run recorded writing there"
            " (in .jaxinterp-run.json, with their content) are deleted first; inputs and files"
            " the tool did not write are never deleted"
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
        "--color-max",
        type=_positive_float,
        default=None,
        metavar="X",
        help=(
            "the upper colour limit of |K_err| and |D_err| in errors.png and the animation"
            " (default: their largest value over all frames of the run, one scale per error);"
            " give the same X to runs that are to be compared by eye"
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
    from ._animate import add_parser as add_animate  # the `animate` command (keyframes)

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
    except OSError as err:  # an unwritable --out or --json: a folder under a file, read-only
        where = f" {err.filename}" if err.filename else ""
        print(f"{PROG}: error: cannot use{where}: {err.strerror or err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
