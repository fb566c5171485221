"""`jaxinterp animate KEY0 KEY1 KEY2 ... --times ... --spline ... --fps ... --out DIR`.

Keyframe animation through several poses (`jaxinterp.Keyframes`), with the output of
`jaxinterp interpolate`: the frames (frame_000.obj, ...) at `t = t_0 + k / fps` up to the last
key time, an animation playing at `fps`, the figures errors.png (texture, |K_err|, |D_err| of
the middle frame), histograms.png and curves.png (log K and log D over time, mean and max over
the faces, with the key times marked), and report.json. Every file is written atomically;
`--resume` finishes an interrupted run (the complete frames are kept).

The errors of a frame (report, figures, colours): for `--spline piecewise` Eq. (5)-(6) against
its segment's keys; for `--spline bspline` the hull bound of `jaxinterp.pose_distortion_error`
(relative to the first key: `log K` within `[0, max_i log K_i]`, `log D` within the range of
the keys' `log D_i`; Eq. 5-6 for two keys).
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
from typing import Any

from . import _run_record
from ._args import BLENDS, _positive_float, _positive_int
from ._batches import _frame_writer, _run_interpolation
from ._figures import (
    _error_figures,
    _fixed_axes,
    _preload_plotting,
    _save_figure,
    _write_animation,
)
from ._inputs import (
    InputError,
    _check_exists,
    _check_ffmpeg,
    _check_outputs,
    _jax,
    _load_raw,
    _one_line,
    _prepare_out_dir,
)
from ._realize_names import realization_names
from ._report import _finish_run, _frame_summary, _g, _number, _run_summary
from ._resume import _check_resumable, _start_run

SPLINES = ("bspline", "piecewise")


class _Solver:
    """What `_batches._solve_frames` needs of an interpolator: `solve(t)` and `V0`."""

    def __init__(self, kf, V0):
        self.kf, self.V0 = kf, V0

    def solve(self, t):
        return self.kf.solve(t)


def _times(args, n: int):
    import numpy as np

    if args.times is None:
        return np.arange(n, dtype=np.float64)
    try:
        times = np.array([float(x) for x in args.times.split(",")], dtype=np.float64)
    except ValueError:
        raise InputError(
            f"--times must be {n} comma-separated numbers, got {args.times!r}"
        ) from None
    if times.shape != (n,) or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise InputError(
            f"--times must be {n} finite, strictly increasing seconds (one a key), got"
            f" {args.times!r}"
        )
    return times


def _load_keys(paths):
    import numpy as np

    import jaxinterp as ji

    V0, F_file = _load_raw(paths[0], "key 0")
    keys = [V0]
    for i, path in enumerate(paths[1:], start=1):
        V, F = _load_raw(path, f"key {i}")
        try:
            ji.check_same_faces(F_file, F, names=(str(paths[0]), str(path)))
        except ValueError as err:
            raise InputError(_one_line(err)) from None
        if V.shape != V0.shape:
            raise InputError(f"{path} has {V.shape[0]} vertices, {paths[0]} {V0.shape[0]}")
        keys.append(V)
    F = F_file
    for i, V in enumerate(keys[1:], start=1):
        try:
            _, _, F = ji.check_pair(V0, V, F_file, names=(str(paths[0]), str(paths[i])))
        except ValueError as err:
            raise InputError(_one_line(err)) from None
    return np.stack(keys), F_file, F


def _errors(kf, keys, X, ts, F, spline):
    """Per frame `(|K_err|, |D_err|, flipped)`, `(T, F)` each (see the module docstring)."""
    jax = _jax()
    import numpy as np

    import jaxinterp as ji

    jnp = jax.numpy
    if spline == "piecewise":
        times = np.asarray(kf.times)
        k = np.clip(np.searchsorted(times, ts, side="right") - 1, 0, len(times) - 2)
        one = lambda A, B, Vt: ji.distortion_error(A, B, Vt, F)
        K, D = jax.jit(jax.vmap(one))(keys[k], keys[k + 1], jnp.asarray(X))
    else:
        K, D = jax.jit(jax.vmap(lambda Vt: ji.pose_distortion_error(kf.blend, Vt)))(X)
    flip = jax.jit(jax.vmap(lambda Vt: ji.flipped_faces(Vt, F)))(jnp.asarray(X))
    return np.abs(np.asarray(K)), np.abs(np.asarray(D)), np.asarray(flip)


def _curves(out, keys, X, ts, times, F, title):
    import numpy as np

    from ..plot._common import distortion as _distortion

    fig, axes = _fixed_axes((11.0, 3.8), 2, (0.75, 0.12, 0.5, 0.4), 0.75)
    lK, lD = [], []
    for Vt in X:
        K, D = _distortion(keys[0], Vt, F)
        lK.append(np.log(K))
        lD.append(np.log(D))
    for ax, v, name in ((axes[0], np.array(lK), "log K"), (axes[1], np.array(lD), "log D")):
        ax.plot(ts, v.mean(axis=1), label="mean over faces")
        ax.plot(ts, v.max(axis=1), label="max")
        ax.plot(ts, v.min(axis=1), label="min")
        for tk in times:
            ax.axvline(tk, color="0.7", linewidth=0.8, zorder=0)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{name} (relative to key 0)")
        ax.legend(fontsize=8)
    fig.suptitle(title)
    _save_figure(fig, out / "curves.png")


def animate(args: argparse.Namespace) -> int:
    """The `animate` command; returns the exit status (errors raise `InputError`)."""
    import numpy as np

    paths = [pathlib.Path(p) for p in args.keys]
    if len(paths) < 2:
        raise InputError("animate needs at least 2 keyframes")
    if args.spline == "bspline":
        from ..poses._pose_blend import blends_poses
        from ..realize import registry

        ok = tuple(n for n, cls in registry().items() if blends_poses(cls))
        if args.realize not in ok:
            raise InputError(
                "--spline bspline blends poses per face or per edge: --realize must be one of"
                f" {ok} (a soup or edge-length realization, or Baxter), got {args.realize}"
            )
    times = _times(args, len(paths))
    n_frames = int(math.floor((times[-1] - times[0]) * args.fps + 1e-9)) + 1
    ts = times[0] + np.arange(n_frames) / args.fps
    if n_frames < 2 or ts[-1] < times[-1] - 1e-9:
        ts = np.append(ts, times[-1])
    T = len(ts)
    out = pathlib.Path(args.out)
    width = max(3, len(str(T - 1)))
    frame_names = [f"frame_{i:0{width}d}.{args.frame_format}" for i in range(T)]
    animation = None if args.no_animation else f"animation.{args.format}"
    figures = [] if args.no_figures else ["errors.png", "histograms.png", "curves.png"]
    names = frame_names + figures + ["report.json"] + ([animation] if animation else [])
    for p in paths:
        _check_exists(p, "keyframe")
    _prepare_out_dir(out, args.force or args.resume)
    _check_outputs([out / n for n in names], paths)
    _check_ffmpeg(animation, args.format)

    _jax()
    import jaxinterp as ji

    keys, F_file, F = _load_keys(paths)
    options = {
        "command": "animate",
        "times": times.tolist(),
        "spline": args.spline,
        "knots": args.knots,
        "blend": args.blend,
        "realize": args.realize,
        "frame_format": args.frame_format,
        "t": ts.tolist(),
        "n_vertices": int(keys.shape[1]),
        "n_faces": int(F.shape[0]),
    }
    identity = _run_record.identity(options, {f"key {i}": p for i, p in enumerate(paths)})
    manifest = _run_record.read_manifest(out) if out.is_dir() else None
    kept: dict[str, str] = {}
    if args.resume and out.is_dir():
        _, kept = _check_resumable(out, identity, frame_names, manifest)
    try:
        kf = ji.Keyframes(
            keys, times, F, spline=args.spline, blend=args.blend, realize=args.realize,
            knots=args.knots,
        )  # fmt: skip
    except ValueError as err:
        raise InputError(_one_line(err)) from None

    record, X, done, created = _start_run(
        args, out, identity, manifest, kept, paths, frame_names, keys.shape[1], F_file
    )
    with record.abandoned_on_error(created):
        return _animate_into(
            args, record, kf, keys, F_file, F, ts, times, X, done, frame_names, figures,
            animation, options,
        )  # fmt: skip


def _animate_into(
    args, record, kf, keys, F_file, F, ts, times, X, done, frame_names, figures, animation,
    options,
) -> int:  # fmt: skip
    """The frames, figures, animation and report of `animate`, each written complete into the
    run's temporary folder, recorded, then moved into place (`_run_record.RunRecord`)."""

    T = len(ts)
    todo = [i for i in range(T) if i not in set(done)]

    write_batch = _frame_writer(record, frame_names, X, F_file, "animation")
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    if figures or animation:
        _preload_plotting()  # matplotlib imported while JAX loads and runs the frame programs
    start = time.perf_counter()
    _, stats = _run_interpolation(
        _Solver(kf, keys[0]), ts, args.batch, progress, todo=todo, on_batch=write_batch,
        done=len(done),
    )  # fmt: skip
    elapsed = time.perf_counter() - start

    K, D, flip = _errors(kf, keys, X, ts, F, args.spline)
    rows = []
    for i in range(T):
        row: dict[str, Any] = {"index": i, "t": float(ts[i]), "file": frame_names[i]}
        row.update(_frame_summary(K[i], D[i], flip[i]))
        k = todo.index(i) if i in todo else None
        row["stats"] = None if k is None else {n: _number(v[k]) for n, v in stats.items()}
        if args.spline == "bspline":
            row["weights"] = _number(kf.weights(ts[i]))
        rows.append(row)
    mid = T // 2
    report = {
        **options,
        "keys": [str(p) for p in args.keys],
        "solve_seconds": elapsed,
        "fps": args.fps,
        "error_bound": "segment (Eq. 5-6)" if args.spline == "piecewise" else "hull of the keys",
        "summary": _run_summary(K, D, flip, mid),
        "animation": animation,
        "figures": figures,
        "frames": rows,
    }
    if args.resume:
        report["resumed_frames"] = done
    title = f"{args.spline} keyframes, {args.blend} blending, {args.realize}"
    if figures:
        frame_title = f"frame {mid} (t = {ts[mid]:.3g} s)"
        _error_figures(record, X, F, K, D, mid, keys[0], args, ("texture", title, frame_title))
        _curves(record.tmp, keys, X, ts, times, F, title)
        record.commit(figures)
    if animation:
        titles = [f"t = {t:.2f} s" for t in ts]
        _write_animation(record, animation, X, F, K, D, keys[0], titles, args)
    _finish_run(record, report)
    s = report["summary"]
    print(
        f"wrote {T} frame(s) of {F.shape[0]} faces through {len(args.keys)} keys to {record.out}"
        f" ({args.spline}, {args.blend} blending, {args.realize}, {elapsed:.1f} s): max |K_err|"
        f" {_g(s['max_abs_K_err'])}, max |D_err| {_g(s['max_abs_D_err'])}, at most"
        f" {s['max_flipped_faces']} flipped face(s)"
    )
    return 0


def add_parser(sub) -> None:
    """Adds the `animate` command to the `jaxinterp` parser's subcommands `sub` (`main` runs
    `animate` for it)."""
    a = sub.add_parser(
        "animate",
        help="animate through several keyframes (B-spline pose blending or key to key)",
        description=__doc__.split("\n\n", 1)[1],
    )
    a.add_argument("keys", metavar="KEY", nargs="+", help="keyframe meshes, in time order")
    a.add_argument("--out", "-o", required=True, metavar="DIR", help="the output folder")
    a.add_argument(
        "--times",
        default=None,
        metavar="T0,T1,...",
        help="the key times in seconds, comma-separated, increasing (default 0,1,2,...)",
    )
    a.add_argument(
        "--spline",
        choices=SPLINES,
        default="bspline",
        help=(
            "bspline: C2 cubic B-spline pose blending, the bounds of log blending at every t"
            " (approximates the inner keys); piecewise: the paper's method key to key (through"
            " the keys, C0 there); default bspline"
        ),
    )
    a.add_argument(
        "--knots",
        choices=("times", "uniform", "chordal"),
        default="times",
        help="the B-spline's knots (default times: averaging of the key times)",
    )
    a.add_argument("--blend", choices=BLENDS, default="log", help="the blending (default log)")
    a.add_argument(
        "--realize",
        choices=realization_names() or None,
        default="arap",
        help="the realization, by name (bspline: a soup, edge-length or Baxter); default arap",
    )
    a.add_argument("--fps", type=_positive_float, default=10.0, help="frames per second")
    a.add_argument("--force", "-f", action="store_true", help="write into a non-empty folder")
    a.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    a.add_argument("--format", choices=("gif", "mp4"), default="gif", help="animation format")
    a.add_argument("--no-animation", action="store_true", help="do not write the animation")
    a.add_argument("--no-figures", action="store_true", help="do not write the PNG figures")
    a.add_argument(
        "--color", choices=("D", "K", "texture", "none"), default="D", help="animation colours"
    )
    a.add_argument(
        "--color-max",
        type=_positive_float,
        default=None,
        metavar="X",
        help="the upper colour limit of |K_err|, |D_err| (default: the run's largest value)",
    )
    a.add_argument("--frame-format", choices=("obj", "off"), default="obj")
    a.add_argument("--batch", type=_positive_int, default=8, metavar="B", help="frames a call")
    a.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None)
