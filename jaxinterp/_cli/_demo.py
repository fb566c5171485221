r"""The demo: several blendings and realizations on a built-in figure and a built-in deformation.

`run_demo` meshes the built-in gingerbread figure (`jaxinterp.demo_mesh("figure", n_faces)`),
deforms it (by default its Tutte embedding onto a circle of the same area, the paper's
high-distortion case, where log blending's smaller area error shows best; or an ARAP handle
deformation that raises its right arm and swings its left leg outwards), interpolates source and
target with every requested blending (Alg. 1/2) and realization (Sec. 6.1), one batched
`Interpolator` call per method, and writes the frames (OBJ), one animated GIF per method coloured
by the area error `D_err` (Eq. 6), figures of both errors `K_err`, `D_err` (Eq. 5-6) at
`t = 0.5` and of their curves over `t`, and a summary of the distortion errors at `t = 0.5`
(`summary.json`), whose table it also returns.
"""

from __future__ import annotations

import json
import pathlib
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import _run_record

__all__ = ["DEFORMATIONS", "demo_deformation", "figure_handles", "run_demo"]

DEFORMATIONS = ("arap", "tutte", "cauchy")

#: The built-in ARAP pose: the right hand turns about the shoulder by this angle (degrees,
#: counter-clockwise: the arm goes up) and the left foot about the hip by `LEG_ANGLE` (clockwise:
#: the leg swings outwards).
ARM_ANGLE = 55.0
LEG_ANGLE = -30.0


def _rotate(P: np.ndarray, center: np.ndarray, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (P - center) @ R.T + center


def figure_handles(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Handles and targets of the built-in pose of the figure mesh `V` (any resolution).

    Regions are found from the outline's bounding box `[x_lo, x_hi] x [y_lo, y_hi]` (height
    `H`), so they exist at every mesh resolution: the head (`y > y_hi - 0.12 H`), the left hand
    (`x < 0.88 x_lo`) and the right foot (`y < y_lo + 0.1 H`, `x > 0`) stay; the right hand
    (`x > 0.88 x_hi`) turns by `ARM_ANGLE` about the shoulder `(0.27 x_hi, y of the hand's
    centroid)`, and the left foot by `LEG_ANGLE` about the hip `(0.7 x of the foot's centroid,
    y_lo + 0.45 H)`. Each region moves rigidly.

    **Returns:** `(handles (H,), targets (H, 2))`.
    """
    V = np.asarray(V, dtype=np.float64)
    lo, hi = V.min(axis=0), V.max(axis=0)
    height = hi[1] - lo[1]
    head = np.flatnonzero(V[:, 1] > hi[1] - 0.12 * height)
    left_hand = np.flatnonzero(V[:, 0] < 0.88 * lo[0])
    right_hand = np.flatnonzero(V[:, 0] > 0.88 * hi[0])
    feet = V[:, 1] < lo[1] + 0.10 * height
    left_foot = np.flatnonzero(feet & (V[:, 0] < 0))
    right_foot = np.flatnonzero(feet & (V[:, 0] > 0))
    regions = (head, left_hand, right_hand, left_foot, right_foot)
    if any(r.size == 0 for r in regions):
        raise ValueError("figure_handles: V does not look like the built-in figure mesh")
    shoulder = np.array([0.27 * hi[0], V[right_hand, 1].mean()])
    hip = np.array([0.7 * V[left_foot, 0].mean(), lo[1] + 0.45 * height])
    handles = np.concatenate(regions)
    targets = np.concatenate(
        [
            V[head],
            V[left_hand],
            _rotate(V[right_hand], shoulder, ARM_ANGLE),
            _rotate(V[left_foot], hip, LEG_ANGLE),
            V[right_foot],
        ]
    )
    return handles, targets


def demo_deformation(V: np.ndarray, F: np.ndarray, kind: str = "arap") -> np.ndarray:
    r"""The target of the demo for the figure mesh `(V, F)`.

    - `"arap"`: `jaxinterp.deform.arap` with `figure_handles(V)` (raised arm, swung leg);
      moderate conformal and area distortion.
    - `"tutte"`: `jaxinterp.deform.tutte` (boundary on a circle of the same area): large
      distortion, the paper's hard case.
    - `"cauchy"`: `jaxinterp.deform.cauchy` with a 16-gon cage whose vertices turn about the
      centre by an angle growing linearly with height (a conformal twist of the upper body).
    """
    from ..deform import arap, cage_around, cauchy, tutte

    if kind == "arap":
        handles, targets = figure_handles(V)
        return arap(V, F, handles, targets)
    if kind == "tutte":
        return tutte(V, F)
    if kind == "cauchy":
        cage = cage_around(V, 16, margin=0.15)
        c = 0.5 * (cage.min(axis=0) + cage.max(axis=0))
        half = 0.5 * (cage[:, 1].max() - cage[:, 1].min())
        angle = 0.35 * (cage[:, 1] - c[1]) / half  # radians, -0.35 at the bottom, 0.35 at the top
        z = (cage[:, 0] - c[0] + 1j * (cage[:, 1] - c[1])) * np.exp(1j * angle)
        new_cage = np.stack([z.real, z.imag], axis=1) + c
        return cauchy(V, cage, new_cage, F=F)
    raise ValueError(f"deformation must be one of {DEFORMATIONS}, got {kind!r}")


def _names(values: Sequence[str], what: str, check: Callable[[str], Any]) -> tuple[str, ...]:
    if isinstance(values, str):
        values = (values,)
    values = tuple(values)
    if not values:
        raise ValueError(f"{what}: give at least one")
    for v in values:
        check(v)
    dup = sorted({v for v in values if values.count(v) > 1})
    if dup:
        raise ValueError(f"{what}: repeated {dup}")
    return values


def _format_table(rows: list[dict[str, Any]]) -> str:
    head = (
        f"{'method':<14} {'mean|K_err|':>11} {'max|K_err|':>10} {'mean|D_err|':>11} "
        f"{'max|D_err|':>10} {'flips':>5} {'time[s]':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['method']:<14} {r['mean_abs_K_err']:>11.5f} {r['max_abs_K_err']:>10.5f} "
            f"{r['mean_abs_D_err']:>11.5f} {r['max_abs_D_err']:>10.5f} "
            f"{r['flipped_faces']:>5d} {r['seconds']:>7.2f}"
        )
    return "\n".join(lines)


def _write_figures(
    out: pathlib.Path,
    V0: np.ndarray,
    V1: np.ndarray,
    F: np.ndarray,
    ts: np.ndarray,
    mid: int,
    frames_of: dict[str, np.ndarray],
    n_frames: int,
) -> list[str]:
    """The demo's figures of every method (Sec. 7): the `t = 0.5` frames coloured by `|K_err|`
    and by `|D_err|` (one grid each, one colour scale per error), the histograms of both errors
    at `t = 0.5`, and the curves `log K(t)`, `log D(t)` of selected faces; one row per method in
    the last two. Returns the files written, relative to `out`."""
    from ..blend._distortion import distortion_error
    from ..plot import comparison_grid, distortion_curves, error_histograms
    from ..plot._common import figure as _figure

    names = list(frames_of)
    at_half = {tuple(name.split("_", 1)): X[mid] for name, X in frames_of.items()}
    written = []
    for error in ("K", "D"):
        fig = comparison_grid(V0, V1, F, at_half, error=error, title=f"|{error}_err| at t = 0.5")
        written.append(_save_png(fig, out / f"errors_{error}.png"))
    hist = _figure(figsize=(8.0, 2.6 * len(names)), layout="constrained")
    curves = _figure(figsize=(9.0, 3.0 * len(names)), layout="constrained")
    hist_axes = hist.subplots(len(names), 2, squeeze=False)
    curve_axes = curves.subplots(len(names), 2, squeeze=False)
    for row, name in enumerate(names):
        X = frames_of[name]
        K_err, D_err = distortion_error(V0, V1, X[mid], F)
        error_histograms(K_err, D_err, axes=list(hist_axes[row]))
        curve_axes[row, 0].set_title(name, loc="left", fontsize=10)
        distortion_curves(V0, V1, X[:n_frames], ts, F, axes=list(curve_axes[row]))
        hist_axes[row, 0].set_ylabel(f"{name}\nfaces")
    hist.suptitle("errors at t = 0.5")
    written.append(_save_png(hist, out / "histograms.png"))
    written.append(_save_png(curves, out / "curves.png"))
    return written


def _save_png(fig: Any, path: pathlib.Path) -> str:
    from ..inputs._atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    return path.name


def run_demo(
    out_dir: str | pathlib.Path | None,
    *,
    n_faces: int = 1000,
    n_frames: int = 9,
    blends: Sequence[str] = ("linear", "sqrt", "log"),
    realizations: Sequence[str] = ("lscm", "arap"),
    deformation: str = "tutte",
    progress: Callable[[str], Any] | None = None,
) -> dict[str, Any]:
    r"""Interpolates the built-in figure with every blending and realization, and reports.

    For each method (`blend`, `realize`) one `jaxinterp.Interpolator` is built and called once
    on all the times `linspace(0, 1, n_frames)` (plus `t = 0.5` when it is not among them), in
    float64. The distortion errors `K_err`, `D_err` (`jaxinterp.distortion_error`, Eq. 5-6) of
    the frame at `t = 0.5` are summarized by the mean and the maximum of their absolute values.

    With an `out_dir`, it writes (folders are created, files overwritten):

    - `source.obj`, `target.obj`: the pair;
    - `frames/{blend}_{realize}/frame_{k:03d}.obj`: frame `k` at `t_k = k / (n_frames - 1)`
      (and `frame_mid.obj`, the `t = 0.5` frame, when `n_frames` is even);
    - `{blend}_{realize}.gif`: an animation of the frames coloured by the signed `D_err`, with
      the same axes for all frames and the same colour scale for all methods;
    - `errors_K.png`, `errors_D.png`: the `t = 0.5` frames of all methods side by side coloured
      by `|K_err|` and `|D_err|`; `histograms.png`: both errors' histograms per method at
      `t = 0.5`; `curves.png`: `log K(t)`, `log D(t)` of selected faces per method (Sec. 7);
    - `summary.json`: the setting, and per method the numbers of the table, its time and the
      file of its `t = 0.5` frame.

    **Arguments:**

    - `out_dir`: the output folder, or `None` to write nothing.
    - `n_faces`: the figure mesh's approximate face count; `n_frames`: frames per method, `>= 2`.
    - `blends`: among `"linear"`, `"sqrt"`, `"log"`; `realizations`: among the names
      `jaxinterp.Interpolator` accepts (`"lscm"`, `"arap"`, ...).
    - `deformation`: the target, `"tutte"` (default), `"arap"` or `"cauchy"`
      (`demo_deformation`).
    - `progress`: called with a line of text at each stage and with the final table (e.g.
      `print`); `None` for silence.

    **Returns:** a dict with `"table"` (the text table), `"methods"` (per method `name ->` its
    numbers), `"summary"` (what `summary.json` holds) and `"out_dir"`.

    **Raises:** `ValueError` for bad arguments (before any computation).
    """
    import jax.numpy as jnp

    from .._interpolate import Interpolator
    from ..blend._blend import check_blend
    from ..blend._distortion import distortion_error, flipped_faces
    from ..inputs._atomic import write_atomically
    from ..inputs._flatten import float64_cpu
    from ..inputs._io import save_mesh
    from ..inputs._outline import demo_mesh
    from ..realize import realization

    say = progress if progress is not None else (lambda _msg: None)
    if int(n_frames) != n_frames or n_frames < 2:
        raise ValueError(f"n_frames must be an integer >= 2, got {n_frames}")
    n_frames = int(n_frames)
    blends = _names(blends, "blends", check_blend)
    realizations = _names(realizations, "realizations", realization)
    if deformation not in DEFORMATIONS:
        raise ValueError(f"deformation must be one of {DEFORMATIONS}, got {deformation!r}")
    out = None if out_dir is None else pathlib.Path(out_dir)

    start = time.perf_counter()
    with float64_cpu(cpu=False):
        mesh = demo_mesh("figure", n_faces)
        V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        say(f"figure mesh: {len(V0)} vertices, {len(F)} faces")
        tic = time.perf_counter()
        V1 = demo_deformation(V0, F, deformation)
        say(f"{deformation} deformation: {time.perf_counter() - tic:.2f} s")

        ts = np.linspace(0.0, 1.0, n_frames)
        mid = int(np.argmin(np.abs(ts - 0.5)))
        if abs(ts[mid] - 0.5) > 1e-12:  # even n_frames: 0.5 is computed in the same batch
            batch, mid = np.append(ts, 0.5), n_frames
        else:
            batch = ts
        results: dict[str, dict[str, Any]] = {}
        frames_of: dict[str, np.ndarray] = {}
        for blend in blends:
            for realize in realizations:
                name = f"{blend}_{realize}"
                tic = time.perf_counter()
                interp = Interpolator(V0, V1, F, blend=check_blend(blend), realize=realize)
                X = np.asarray(interp(jnp.asarray(batch)))
                seconds = time.perf_counter() - tic
                K_err, D_err = (np.asarray(e) for e in distortion_error(V0, V1, X[mid], F))
                flips = int(np.sum(np.asarray(flipped_faces(X[mid], F))))
                flips_all = int(sum(np.sum(np.asarray(flipped_faces(x, F))) for x in X))
                frames_of[name] = X
                results[name] = {
                    "method": name,
                    "blend": blend,
                    "realize": realize,
                    "mean_abs_K_err": float(np.mean(np.abs(K_err))),
                    "max_abs_K_err": float(np.max(np.abs(K_err))),
                    "mean_abs_D_err": float(np.mean(np.abs(D_err))),
                    "max_abs_D_err": float(np.max(np.abs(D_err))),
                    "flipped_faces": flips,
                    "flipped_faces_all_frames": flips_all,
                    "seconds": seconds,
                }
                say(f"{name}: {len(batch)} frames in {seconds:.2f} s (compile included)")

        files: dict[str, Any] = {}
        if out is not None:
            tic = time.perf_counter()
            (out / "frames").mkdir(parents=True, exist_ok=True)
            save_mesh(out / "source.obj", V0, F)
            save_mesh(out / "target.obj", V1, F)
            errors = {
                name: np.stack([np.asarray(distortion_error(V0, V1, x, F)[1]) for x in X])
                for name, X in frames_of.items()
            }
            vmax = max(float(np.max(np.abs(e[:n_frames]))) for e in errors.values()) or 1.0
            from ..plot import save_animation

            for name, X in frames_of.items():
                folder = out / "frames" / name
                folder.mkdir(parents=True, exist_ok=True)
                for k in range(n_frames):
                    save_mesh(folder / f"frame_{k:03d}.obj", X[k], F)
                mid_file = folder / f"frame_{mid:03d}.obj"
                if mid == n_frames:
                    mid_file = folder / "frame_mid.obj"
                    save_mesh(mid_file, X[mid], F)
                results[name]["frame"] = mid_file.relative_to(out).as_posix()
                gif = out / f"{name}.gif"
                save_animation(
                    X[:n_frames],
                    F,
                    gif,
                    values=errors[name][:n_frames],
                    vmin=-vmax,
                    vmax=vmax,
                    cmap="coolwarm",
                    titles=[f"{name}  t = {t:.3f}" for t in ts],
                    fps=6,
                    dpi=100,
                    size=4.0,
                    label="D_err",
                )
                results[name]["gif"] = gif.relative_to(out).as_posix()
            files["figures"] = _write_figures(out, V0, V1, F, ts, mid, frames_of, n_frames)
            files["write_seconds"] = time.perf_counter() - tic
            say(f"wrote frames, GIFs and summary to {out} in {files['write_seconds']:.2f} s")

    rows = list(results.values())
    table = _format_table(rows)
    summary = {
        "mesh": {"name": "figure", "n_vertices": int(len(V0)), "n_faces": int(len(F))},
        "deformation": deformation,
        "n_frames": n_frames,
        "t": 0.5,
        "errors": "mean and max over faces of |K_err|, |D_err| (Eq. 5-6) at t = 0.5",
        "methods": results,
        "total_seconds": time.perf_counter() - start,
        **files,
    }
    if out is not None:
        text = json.dumps(_run_record.json_safe(summary), indent=2, allow_nan=False)
        write_atomically(out / "summary.json", text + "\n")
    say(table)
    say(f"total {summary['total_seconds']:.1f} s")
    return {"table": table, "methods": results, "summary": summary, "out_dir": out}
