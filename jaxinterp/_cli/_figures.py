"""The figures and the animation of a run, on one colour scale per error.

errors.png (texture, `|K_err|` and `|D_err|` of one frame), histograms.png, curves.png and the
animation share the run's colour scale (`_color_max`: `--color-max`, or the largest finite error
over all frames), so that frames and figures can be compared by eye. Each file is written into
the run's temporary folder atomically (`jaxinterp.inputs._atomic`), then recorded and moved into
place by the run's record.
"""

from __future__ import annotations

import pathlib
import threading


def _preload_plotting() -> threading.Thread:
    """Imports what the figures and the animation draw with (matplotlib's Figure, Agg canvas,
    collections, colour maps, tick formatters; Pillow) in a background thread, started before
    the frames are solved: JAX releases the GIL while it loads and runs the frame programs, so
    that matplotlib is ready when the figures start. The figures' own imports wait for a module
    this thread is importing (Python's import locks); a failed import here is ignored (the
    figures import again, and report it)."""

    def work() -> None:
        try:
            import matplotlib.backends.backend_agg  # noqa: F401
            import matplotlib.cm  # noqa: F401
            import matplotlib.collections  # noqa: F401
            import matplotlib.colors  # noqa: F401
            import matplotlib.figure  # noqa: F401
            import matplotlib.ticker  # noqa: F401
            import PIL.Image  # noqa: F401
        except Exception:  # noqa: BLE001 (the figures import again and report it)
            pass

    thread = threading.Thread(target=work, name="jaxinterp-preload-plotting", daemon=True)
    thread.start()
    return thread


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
    """`fig` as a PNG file at `path`, written atomically."""
    from ..inputs._atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def _fixed_axes(figsize: tuple[float, float], n: int, margins: tuple[float, float, float, float],
                wspace: float):  # fmt: skip
    """A Figure of `n` Axes side by side at fixed positions: `margins` (left, right, bottom,
    top) in inches from the figure's edges, `wspace` inches between the Axes. The command line's
    figures have a known content (labels, titles, colour bars), so that a fixed layout fits
    them; matplotlib's constrained layout would measure every text of the figure in an extra
    draw before each `savefig`."""
    from ..plot._common import figure

    w, h = figsize
    left, right, bottom, top = margins
    fig = figure(figsize=figsize)
    axes = fig.subplots(1, n)
    width = (w - left - right - (n - 1) * wspace) / n
    fig.subplots_adjust(
        left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
        wspace=wspace / width,
    )  # fmt: skip
    return fig, axes


def _error_figures(record, X, F, K, D, mid: int, texture_from, args, titles: tuple[str, str, str]):
    """errors.png (the texture of `texture_from`, `|K_err|`, `|D_err|` of frame `mid`, on the
    run's scale) and histograms.png, into the run's temporary folder. `titles`: the texture
    panel's, the figure's, and the frame's (`"frame 3 (t = 0.5)"`)."""
    from .. import plot as _plot

    fig, axes = _fixed_axes((13.0, 4.2), 3, (0.05, 0.1, 0.08, 0.58), 0.1)
    texture_title, title, frame_title = titles
    _plot.frame_errors(X[mid], F, None, ax=axes[0], texture_from=texture_from, title=texture_title)
    for ax, E, name in ((axes[1], K, "|K_err|"), (axes[2], D, "|D_err|")):
        hi = _color_max(E, args)  # the animation's scale, so that the two can be compared
        _plot.frame_errors(X[mid], F, E[mid], ax=ax, title=name, vmin=0.0, vmax=hi)
    fig.suptitle(f"{title}: {frame_title}")
    _save_figure(fig, record.tmp / "errors.png")
    _, axes = _fixed_axes((8.0, 3.2), 2, (0.7, 0.12, 0.5, 0.55), 0.75)
    fig = _plot.error_histograms(K[mid], D[mid], title=frame_title, axes=axes)
    _save_figure(fig, record.tmp / "histograms.png")


def _curves_figure(record, V0, V1, X, ts, F, title: str) -> None:
    """curves.png (`jaxinterp.plot.distortion_curves`), into the run's temporary folder."""
    from .. import plot as _plot

    _, axes = _fixed_axes((9.0, 3.6), 2, (0.75, 0.12, 0.5, 0.55), 0.75)
    fig = _plot.distortion_curves(V0, V1, X, ts, F, title=title, axes=axes)
    _save_figure(fig, record.tmp / "curves.png")


def _write_animation(record, name, X, F, K, D, V0, titles, args) -> None:
    """The run's animation `name`, coloured as `--color` says (|D_err|, |K_err| on the run's
    scale, `_color_max`; the checkerboard of `V0`; nothing), written and recorded."""
    from .. import plot as _plot

    values = {"D": D, "K": K}.get(args.color)
    _plot.save_animation(
        X, F, record.temp_path(name), values=values, fps=args.fps, titles=titles,
        texture_from=V0 if args.color == "texture" else None,
        label=f"|{args.color}_err|" if values is not None else None,
        vmin=0.0, vmax=None if values is None else _color_max(values, args),
        size=_animation_size(F.shape[0]),
    )  # fmt: skip
    record.commit([name])
