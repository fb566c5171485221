"""`jaxinterp interpolate SOURCE TARGET --out DIR ...`: load and check, solve in batches, write.

The order of the work is the order of the refusals: the arguments and the memory estimate of the
whole run (from the source file's line counts, before it is parsed), the inputs and the output
folder, the parsed meshes and the memory estimate again, the extrapolation range of `--t`, then
`--resume`'s check; only then is anything written or computed. The frames are solved in batches
and written as they come (`_batches`); report.json (the errors of every frame, recomputed from
the files), the figures and the animation follow. A failure or an interrupt abandons the run's
record (`_run_record.RunRecord.abandon`), so that the next run is not refused.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
from typing import Any

from . import _run_record
from ._batches import _frame_writer, _run_interpolation
from ._figures import _curves_figure, _error_figures, _preload_plotting, _write_animation
from ._inputs import (
    InputError,
    _check_exists,
    _check_ffmpeg,
    _check_outputs,
    _jax,
    _load_pair,
    _one_line,
    _prepare_out_dir,
    _size_hint,
)
from ._report import _errors_of_frames, _finish_run, _frame_summary, _g, _number, _run_summary
from ._resume import _check_resumable, _run_identity, _start_run

#: Bytes the command line holds per frame besides the frames themselves: its report row (a
#: dict, then JSON text), the frame's name and statistics.
CLI_FRAME_BYTES = 2500


def _cli_advice(n_vertices: int, n_faces: int, realize: str, T: int, batch: int, extra: int) -> str:
    """What a refused run can change on the command line (it has no solver options): fewer
    frames per call, fewer frames, a coarser mesh, or the realization the model deems cheapest
    for this run (`extra`: the command line's own bytes), where that is not `realize`."""
    from ..solve._memory import MODELS, estimate_memory

    ways = []
    if batch > 1:
        ways.append(f"fewer frames per call (--batch {batch // 2}, or --batch 1)")
    if T > 1:
        ways.append("fewer frames (a smaller --frames, or several runs)")
    ways.append("a coarser mesh")
    if realize in MODELS:
        need = {m: estimate_memory(n_vertices, n_faces, m, T, batch=batch) + extra for m in MODELS}
        cheapest = min(need, key=need.__getitem__)
        if need[cheapest] < need[realize]:
            ways.append(
                f"a realization that needs less memory (--realize {cheapest}: about"
                f" {need[cheapest] / 1e9:.3g} GB)"
            )
    return "use " + ", ".join(ways[:-1]) + " or " + ways[-1]


def _check_run_memory(n_vertices: int, n_faces: int, realize: str, T: int, batch: int):
    """Refuses (one line, exit 1) a run whose estimated memory exceeds the available memory:
    all `T` frames, `batch` per call (the host solver's factor cache grows across calls), with
    the default options of `realize` on this machine, plus what the command line keeps per
    frame (the frames, their errors, report rows). `JAXINTERP_MEMORY_LIMIT` sets the memory
    taken as available, or turns the check off (`off`). Called first with the sizes counted in
    the source file's lines (`_size_hint`, before it is parsed), then with the parsed mesh."""
    from ..realize import realization
    from ..solve._memory import check_interpolation_memory

    extra = T * (CLI_FRAME_BYTES + 4 * 16 * n_vertices + 17 * n_faces)
    batch = max(1, min(batch, T))
    try:
        advice = _cli_advice(n_vertices, n_faces, realize, T, batch, extra)
        check_interpolation_memory(
            n_vertices, n_faces, realization(realize), T, batch=batch, extra=extra, advice=advice
        )
    except ValueError as err:
        raise InputError(_one_line(err)) from None


def interpolate(args: argparse.Namespace) -> int:
    """The `interpolate` command; returns the exit status (errors raise `InputError`)."""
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
        _check_run_memory(*_size_hint(source), args.realize, args.frames, args.batch)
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
    _check_ffmpeg(animation, args.format)

    _jax()
    import jaxinterp as ji

    if args.t is not None:  # one frame: before parsing, from the file's line counts
        _check_run_memory(*_size_hint(source), args.realize, T, args.batch)
    V0, V1, F_file, F = _load_pair(source, target)
    _check_run_memory(V0.shape[0], F.shape[0], args.realize, T, args.batch)
    inputs = [source, target]
    options = _run_identity(args, ts, int(V0.shape[0]), int(F.shape[0]))
    identity = _run_record.identity(options, {"source": source, "target": target})
    manifest = _run_record.read_manifest(out) if out.is_dir() else None
    previous: dict | None = None
    kept: dict[str, str] = {}
    if args.resume and out.is_dir():
        previous, kept = _check_resumable(out, identity, frame_names, manifest)
    try:
        interp = ji.Interpolator(
            V0, V1, F, blend=args.blend, realize=args.realize, check_memory=False
        )  # the whole run was checked above, with advice in the command line's terms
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
    with record.abandoned_on_error(created):
        return _interpolate_into(
            args, record, interp, ts, X, done, V0, V1, F_file, F, frame_names, figures,
            animation, previous,
        )  # fmt: skip


def _interpolate_into(
    args, record, interp, ts, X, done, V0, V1, F_file, F, frame_names, figures, animation, previous
) -> int:
    """The frames, figures, animation and report of `interpolate`, each written complete into
    the run's temporary folder, recorded, then moved into place (`_run_record.RunRecord`)."""
    import numpy as np

    source, target = pathlib.Path(args.source), pathlib.Path(args.target)
    out = record.out
    T = len(ts)
    kept = set(done)
    todo = [i for i in range(T) if i not in kept]

    write_batch = _frame_writer(record, frame_names, X, F_file, "interpolation")
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    if figures or animation:
        _preload_plotting()  # matplotlib imported while JAX loads and runs the frame programs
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
    report = {
        "source": str(source),
        "target": str(target),
        "blend": args.blend,
        "realize": args.realize,
        "n_vertices": int(V0.shape[0]),
        "n_faces": int(F.shape[0]),
        "n_frames": T,
        "solve_seconds": elapsed,
        "summary": _run_summary(K, D, flip, mid),
        "animation": animation,
        "figures": figures,
        "frames": frames_report,
    }
    if args.resume:
        report["resumed_frames"] = done  # kept from the interrupted run, not recomputed

    if figures:
        title = f"{args.blend} blending, {args.realize}"
        when = f"t = {ts[mid]:.3g}"
        _error_figures(
            record, X, F, K, D, mid, V0, args, (f"texture, {when}", title, f"frame {mid} ({when})")
        )
        if len(ts) >= 2:
            _curves_figure(record, V0, V1, X, ts, F, title)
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
