r"""Figures of one frame (Sec. 7, Fig. 1, 5, 7): the faces coloured by a per-face value (a
distortion error), and the histograms of the errors over the faces.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from . import _colors, _common

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def frame_errors(
    V: Any,
    F: Any,
    values: Any = None,
    *,
    ax: Axes | None = None,
    cmap: Any = None,
    vmin: float | None = None,
    vmax: float | None = None,
    title: str | None = None,
    colorbar: bool = True,
    texture: Any = None,
    checkerboard: bool = False,
    texture_from: Any = None,
    cell: float | None = None,
    edgecolor: Any = None,
    linewidth: float | None = None,
    label: str | None = None,
) -> Figure:
    r"""Draw a frame with every face coloured by a per-face value, e.g. `|D_err|` (Fig. 1, 5, 7).

    **Arguments:**

    - `V`: the frame's vertices `(V, 2)`; `F`: faces `(F, 3)`.
    - `values`: `(F,)` per-face values (e.g. `abs(K_err)` or `abs(D_err)` from
      `jaxinterp.distortion_error`), or `None` to draw only the mesh (or its texture).
    - `ax`: the Axes to draw on; default a new Figure.
    - `cmap`: a colour map; default `"viridis"` for non-negative data, `"coolwarm"` for signed.
    - `vmin`, `vmax`: colour limits; default `[0, max]` for non-negative data, `[-m, m]` with
      `m = max |values|` for signed data (NaN ignored).
    - `title`: the Axes title. `colorbar`: add a colour bar (when `values` is given).
    - `checkerboard=True` (or `texture="checkerboard"`): overlay the paper's texture view, a
      checkerboard in the source coordinates `texture_from` (default `V` itself) with cells of
      side `cell`: odd cells are darkened. Passing `texture_from=V0` (or `texture=V0`) implies
      it. Without `values` the faces are drawn in two tones.
    - `edgecolor`, `linewidth`: the wireframe; by default thin dark edges for meshes under 3000
      faces, none above.
    - `label`: the colour bar's label.

    **Returns:** the Figure. Its Axes holds one `PolyCollection` with one polygon per face:
    without a texture its `get_array()` are the values and `get_clim()` the colour limits (so
    `fig.colorbar` and `set_clim` work on it); with a texture its face colours are explicit.
    """
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    V = _common.as_vertices(V)
    F = _common.as_faces(F, V.shape[0])
    n_faces = F.shape[0]
    vals = None if values is None else _common.as_per_face(values, n_faces)
    parity = _colors.texture_parity(texture, checkerboard, texture_from, V, F, cell)

    if ax is None:
        fig = _common.figure(figsize=(5.0, 4.2) if vals is not None and colorbar else (4.2, 4.2))
        ax = fig.add_subplot()
    else:
        fig = cast("Figure", ax.figure)
    if edgecolor is None:
        edgecolor = (0.1, 0.1, 0.1, 0.35) if n_faces < 3000 else "face"
    if linewidth is None:
        linewidth = 0.3 if n_faces < 3000 else 0.0

    coll = PolyCollection(V[F], edgecolors=edgecolor, linewidths=linewidth)
    mappable: Any = None
    if vals is not None:
        lo, hi = _colors.limits(vals, vmin, vmax)
        cm = colormaps[cmap or _colors.default_cmap(lo)] if not hasattr(cmap, "N") else cmap
        norm = Normalize(lo, hi)
        if parity is None:
            coll.set_array(vals)
            coll.set_cmap(cm)
            coll.set_norm(norm)
            mappable = coll
        else:
            coll.set_facecolor(cast(Any, _colors.face_colors(vals, parity, cm, norm, n_faces)))
            mappable = ScalarMappable(norm=norm, cmap=cm)
            mappable.set_array(vals)
    else:
        coll.set_facecolor(cast(Any, _colors.face_colors(None, parity, None, None, n_faces)))
    # the data limits from the faces' vertices: matplotlib's own (autolim) would measure every
    # polygon's path, and set_extent fixes the view anyway
    ax.add_collection(coll, autolim=False)
    ax.update_datalim(V[F].reshape(-1, 2))
    _common.set_extent(ax, V)
    if title is not None:
        # at the top of the Axes, as matplotlib would place it over Axes that are switched off,
        # without measuring their (hidden) ticks at every draw
        ax.set_title(title, y=1.0)
    if mappable is not None and colorbar and vals is not None:
        free = vmin is None or vmax is None
        _colors.colorbar(fig, mappable, vals, label, free, ax=ax, shrink=0.85)
    return fig


def error_histograms(
    K_err: Any,
    D_err: Any,
    *,
    bins: int = 50,
    absolute: bool = True,
    axes: Sequence[Axes] | None = None,
    title: str | None = None,
) -> Figure:
    r"""Histograms of the per-face distortion errors of a frame (Fig. 1).

    **Arguments:**

    - `K_err`, `D_err`: `(F,)` per-face errors (`jaxinterp.distortion_error`).
    - `bins`: the number of bins.
    - `absolute`: histogram `|K_err|`, `|D_err|` (default) or the signed errors.
    - `axes`: two Axes to draw on; default a new Figure with two side by side.
    - `title`: a title over both.

    **Returns:** the Figure; its first Axes shows `K_err`, the second `D_err`, one bar per bin
    on a logarithmic count axis (the mass of small errors sits in the first bins); an error that
    has the same value on every face is written out instead of drawn as one bar.
    """
    K = np.asarray(K_err, dtype=np.float64).ravel()
    D = np.asarray(D_err, dtype=np.float64).ravel()
    if absolute:
        K, D = np.abs(K), np.abs(D)
    fig, axes = _common.two_axes(axes, figsize=(8.0, 3.2))
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    bar = "|{}|" if absolute else "{}"
    for ax, x, name, color in (
        (axes[0], K, "K_err", "tab:purple"),
        (axes[1], D, "D_err", "tab:green"),
    ):
        x = x[np.isfinite(x)]
        ax.set_xlabel(bar.format(name))
        ax.set_ylabel("faces")
        c = _colors.constant_value(x)
        if c is not None:  # one value: a single bar of a made-up width says less than words
            ax.text(0.5, 0.5, f"all {x.size} faces: {c:.3g}", ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
            ax.set_xticks([])
            ax.set_yticks([])
        elif x.size:
            ax.hist(x, bins=bins, color=color, alpha=0.85)
            ax.set_yscale("log")  # the mass sits in the first bins: a log axis shows the tail
            ax.set_ylim(bottom=0.7)
            ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
            formatter = ScalarFormatter()
            formatter.set_powerlimits((-2, 3))  # small errors as "1e-4" once, not 0.00050...
            ax.xaxis.set_major_formatter(formatter)
        if x.size:
            ax.set_title(f"mean {x.mean():.3g}, max {np.abs(x).max():.3g}", fontsize=9)
    if title is not None:
        fig.suptitle(title)
    return fig
