r"""Figures of Sec. 7 ("Visualization"): distortion errors over a frame, their histograms, the
distortion curves K(t), D(t) of selected faces, the curvature of blended edge lengths, comparison
grids and animations.

Every function draws with Matplotlib's object-oriented API on a `matplotlib.figure.Figure` that is
not registered with `pyplot` (so nothing opens a window, the Agg backend is enough, and figures are
freed when dropped) unless an `ax` is passed, and returns the Figure: save it with
`fig.savefig("errors.png")`, or display it in a notebook. Matplotlib is imported only when a
function is called. The inputs are NumPy or JAX arrays; the plotting itself is NumPy.
"""

from __future__ import annotations

import os
import pathlib
import secrets
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "checkerboard",
    "comparison_grid",
    "curvature_curves",
    "distortion_curves",
    "error_histograms",
    "frame_errors",
    "save_animation",
    "select_faces",
]

# The paper's colours for the selected faces of the distortion curves (Sec. 7).
K_LEAST = "purple"
K_MOST = "red"
D_LEAST = "green"
D_DOWN = "gold"
D_UP = "blue"


# ------------------------------------------------------------------------------------------------
# helpers


def _figure(**kwargs) -> Figure:
    """A Figure with an Agg canvas, not managed by pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _vertices(V: Any, name: str = "V") -> np.ndarray:
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape (n_vertices, 2), got {V.shape}")
    return V[:, :2]


def _faces(F: Any, n_vertices: int) -> np.ndarray:
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise ValueError(f"F must be an (n_faces, 3) integer array, got {F.dtype} {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= n_vertices):
        raise ValueError(f"F has vertex indices out of range [0, {n_vertices})")
    return F.astype(np.int64)


def _per_face(values: Any, n_faces: int, name: str = "values") -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (n_faces,):
        raise ValueError(
            f"{name} must have one value per face, shape ({n_faces},), got {values.shape}"
        )
    return values


def _limits(values: np.ndarray, vmin: float | None, vmax: float | None) -> tuple[float, float]:
    """Default colour limits: `[0, max]` for non-negative data, `[-m, m]` (m = max |v|) for
    signed data; NaN ignored; a constant or empty range widened to a unit one."""
    finite = values[np.isfinite(values)]
    if vmin is None or vmax is None:
        if finite.size == 0:
            lo, hi = 0.0, 1.0
        elif finite.min() >= 0:
            lo, hi = 0.0, float(finite.max())
        else:
            m = float(np.abs(finite).max())
            lo, hi = -m, m
        vmin = lo if vmin is None else vmin
        vmax = hi if vmax is None else vmax
    vmin, vmax = float(vmin), float(vmax)
    if not vmax > vmin:
        vmax = vmin + 1.0
    return vmin, vmax


def _constant(values: np.ndarray) -> float | None:
    """The value shared by every finite entry of `values`, or `None` when they differ (or none is
    finite)."""
    finite = values[np.isfinite(values)]
    if finite.size and finite.min() == finite.max():
        return float(finite[0])
    return None


def _colorbar(
    fig: Figure, mappable: Any, values: np.ndarray, label: str | None, free: bool, **kwargs
) -> None:
    """A colour bar labelled `label`. When every face has the same value the label says so
    ("all faces 0"), and when the limits were not both given (`free`: `_limits` widened a
    meaningless empty range) the bar carries that one value as its only tick."""
    cb = fig.colorbar(mappable, **kwargs)
    c = _constant(values)
    if c is not None:
        if free:
            cb.set_ticks([c])
        label = f"{label or ''} (all faces {c:.3g})".strip()
    if label:
        cb.set_label(label)


def _distortion(V0: np.ndarray, Vt: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of `jaxinterp.distortion` (no JAX compilation for plotting): per-face
    `K = s1 / s2`, `D = s1 s2` of the Jacobian of `V0 -> Vt`; `Vt` may be `(..., V, 2)`."""
    P0 = V0[F]
    Pt = Vt[..., F, :]
    E0 = np.stack([P0[:, 1] - P0[:, 0], P0[:, 2] - P0[:, 0]], axis=-1)
    Et = np.stack([Pt[..., 1, :] - Pt[..., 0, :], Pt[..., 2, :] - Pt[..., 0, :]], axis=-1)
    J = Et @ np.linalg.inv(E0)
    a = np.hypot(J[..., 0, 0] + J[..., 1, 1], J[..., 1, 0] - J[..., 0, 1]) / 2
    b = np.hypot(J[..., 0, 0] - J[..., 1, 1], J[..., 1, 0] + J[..., 0, 1]) / 2
    s1, s2 = a + b, np.abs(a - b)
    with np.errstate(divide="ignore", invalid="ignore"):
        return s1 / s2, s1 * s2


def _distortion_error(
    V0: np.ndarray, V1: np.ndarray, Vt: np.ndarray, F: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of `jaxinterp.distortion_error` (signed, Eq. 5-6)."""
    K1, D1 = _distortion(V0, V1, F)
    Kt, Dt = _distortion(V0, Vt, F)

    def dist(x, b):
        lo, hi = np.minimum(0.0, b), np.maximum(0.0, b)
        return np.where(x < lo, x - lo, np.where(x > hi, x - hi, 0.0))

    with np.errstate(divide="ignore"):
        return dist(np.log(Kt), np.log(K1)), dist(np.log(Dt), np.log(D1))


def _flipped(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    P = V[F]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] <= 0


def _default_cmap(vmin: float) -> str:
    return "coolwarm" if vmin < 0 else "viridis"


def _set_extent(ax: Axes, P: np.ndarray, pad: float = 0.03) -> None:
    lo, hi = P.min(axis=0), P.max(axis=0)
    span = float(np.max(hi - lo)) or 1.0
    ax.set_xlim(lo[0] - pad * span, hi[0] + pad * span)
    ax.set_ylim(lo[1] - pad * span, hi[1] + pad * span)
    ax.set_aspect("equal")
    ax.set_axis_off()


def checkerboard(
    texture_from: Any, F: Any, cell: float | None = None, n_cells: int = 8
) -> np.ndarray:
    r"""The parity (0 or 1) of each face's cell in a checkerboard laid over the source.

    With `c_f` the centroid of face `f` in `texture_from` (the source coordinates, the paper's
    texture), the parity is `(floor(c_f.x / cell) + floor(c_f.y / cell)) mod 2`, the grid anchored
    at the lower-left corner of the bounding box. Drawn on any frame it shows how the source's
    pattern is carried along.

    **Arguments:**

    - `texture_from`: source vertices `(V, 2)`.
    - `F`: faces `(F, 3)`.
    - `cell`: the side of a cell; default the longer side of the bounding box over `n_cells`.

    **Returns:** `(F,)` int array of 0 and 1.
    """
    X = _vertices(texture_from, "texture_from")
    F = _faces(F, X.shape[0])
    lo = X.min(axis=0)
    if cell is None:
        cell = float(np.max(X.max(axis=0) - lo)) / n_cells or 1.0
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    c = (X[F].mean(axis=1) - lo) / cell
    return (np.floor(c).astype(np.int64).sum(axis=1) % 2).astype(np.int64)


def _texture_parity(texture, checkerboard_, texture_from, V, F, cell) -> np.ndarray | None:
    if isinstance(texture, str):
        if texture != "checkerboard":
            raise ValueError(
                f"texture must be None, 'checkerboard' or (V, 2) coordinates, got {texture!r}"
            )
        checkerboard_ = True
    elif texture is not None:
        texture_from = texture
        checkerboard_ = True
    if texture_from is not None:
        checkerboard_ = True
    if not checkerboard_:
        return None
    return checkerboard(V if texture_from is None else texture_from, F, cell=cell)


def _face_colors(
    values: np.ndarray | None,
    parity: np.ndarray | None,
    cmap,
    norm,
    n_faces: int,
    texture_colors: tuple[str, str] = ("#f0b44c", "#3d5a80"),
    shade: float = 0.7,
) -> np.ndarray:
    """RGBA per face: the colour map of `values`, darkened on the odd cells of `parity`; or the
    two-tone checkerboard alone."""
    from matplotlib.colors import to_rgba

    if values is None:
        light, dark = np.array(to_rgba(texture_colors[0])), np.array(to_rgba(texture_colors[1]))
        if parity is None:
            return np.tile(light, (n_faces, 1))
        return np.where(parity[:, None] == 1, dark, light)
    rgba = np.array(cmap(norm(values)))
    if parity is not None:
        rgba[parity == 1, :3] *= shade
    return rgba


# ------------------------------------------------------------------------------------------------
# one frame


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

    V = _vertices(V)
    F = _faces(F, V.shape[0])
    n_faces = F.shape[0]
    vals = None if values is None else _per_face(values, n_faces)
    parity = _texture_parity(texture, checkerboard, texture_from, V, F, cell)

    if ax is None:
        fig = _figure(figsize=(5.0, 4.2) if vals is not None and colorbar else (4.2, 4.2))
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
        lo, hi = _limits(vals, vmin, vmax)
        cm = colormaps[cmap or _default_cmap(lo)] if not hasattr(cmap, "N") else cmap
        norm = Normalize(lo, hi)
        if parity is None:
            coll.set_array(vals)
            coll.set_cmap(cm)
            coll.set_norm(norm)
            mappable = coll
        else:
            coll.set_facecolor(cast(Any, _face_colors(vals, parity, cm, norm, n_faces)))
            mappable = ScalarMappable(norm=norm, cmap=cm)
            mappable.set_array(vals)
    else:
        coll.set_facecolor(cast(Any, _face_colors(None, parity, None, None, n_faces)))
    ax.add_collection(coll)
    _set_extent(ax, V)
    if title is not None:
        ax.set_title(title)
    if mappable is not None and colorbar and vals is not None:
        free = vmin is None or vmax is None
        _colorbar(fig, mappable, vals, label, free, ax=ax, shrink=0.85)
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
    if axes is None:
        fig = _figure(figsize=(8.0, 3.2), layout="constrained")
        axes = fig.subplots(1, 2)
    else:
        if len(axes) != 2:
            raise ValueError(f"axes must be two Axes, got {len(axes)}")
        fig = cast("Figure", axes[0].figure)
    from matplotlib.ticker import MaxNLocator, ScalarFormatter

    bar = "|{}|" if absolute else "{}"
    for ax, x, name, color in (
        (axes[0], K, "K_err", "tab:purple"),
        (axes[1], D, "D_err", "tab:green"),
    ):
        x = x[np.isfinite(x)]
        ax.set_xlabel(bar.format(name))
        ax.set_ylabel("faces")
        c = _constant(x)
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


# ------------------------------------------------------------------------------------------------
# over time


def _times(ts: Any, n: int) -> np.ndarray:
    ts = np.asarray(ts, dtype=np.float64).ravel()
    if ts.shape != (n,):
        raise ValueError(f"ts must have one time per frame ({n}), got shape {ts.shape}")
    return ts


def _frames(frames: Any, n_vertices: int) -> np.ndarray:
    X = np.asarray(frames, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != (n_vertices, 2):
        raise ValueError(f"frames must have shape (T, {n_vertices}, 2), got {X.shape}")
    return X


def select_faces(V0: Any, V1: Any, F: Any, n: int = 25) -> dict[str, np.ndarray]:
    r"""The faces whose distortion curves the paper plots (Sec. 7), by the distortion of `V0 -> V1`.

    - `"K_least"`, `"K_most"`: the `n` faces with the smallest and the largest conformal distortion
      `K`;
    - `"D_least"`, `"D_down"`, `"D_up"`: the `n` faces with the smallest `|log D|`, the smallest
      `D` (most scaled down) and the largest `D` (most scaled up).

    The groups of each kind are disjoint; on a mesh with fewer than `2n` (`3n`) faces each group
    gets `n_faces // 2` (`// 3`).
    """
    V0 = _vertices(V0, "V0")
    V1 = _vertices(V1, "V1")
    K, D = _distortion(V0, V1, _faces(F, V0.shape[0]))
    n_faces = K.shape[0]
    nk = max(0, min(n, n_faces // 2))
    nd = max(0, min(n, n_faces // 3))
    order_k = np.argsort(K, kind="stable")
    logd = np.log(D)
    order_d = np.argsort(logd, kind="stable")
    down, up = order_d[:nd], order_d[n_faces - nd :] if nd else order_d[:0]
    rest = order_d[nd : n_faces - nd]
    least_d = rest[np.argsort(np.abs(logd[rest]), kind="stable")[:nd]]
    return {
        "K_least": order_k[:nk],
        "K_most": order_k[n_faces - nk :] if nk else order_k[:0],
        "D_least": least_d,
        "D_down": down,
        "D_up": up,
    }


def distortion_curves(
    V0: Any,
    V1: Any,
    frames: Any,
    ts: Any,
    F: Any,
    *,
    n: int = 25,
    axes: Sequence[Axes] | None = None,
    title: str | None = None,
    linewidth: float = 0.8,
) -> Figure:
    r"""The log distortions `log K(t)` and `log D(t)` of selected faces over the frames (Sec. 7).

    `K(t)`, `D(t)` are the distortions of `V0 -> frames[i]` (`jaxinterp.distortion`). The faces
    (`select_faces`): for K the `n` least (purple) and `n` most (red) conformally distorted faces
    of `V0 -> V1`; for D the `n` least distorted (green), most scaled-down (yellow) and most
    scaled-up (blue). A monotonic curve means bounded distortion; a straight one, distortion
    growing at constant speed in log space (what log blending aims for).

    **Arguments:**

    - `V0`, `V1`: source and target `(V, 2)`; `F`: faces `(F, 3)`.
    - `frames`: `(T, V, 2)` frames; `ts`: their `T` times.
    - `n`: faces per group. `axes`: two Axes; default a new Figure. `title`: a title over both.

    **Returns:** the Figure: Axes 0 holds `2n` lines (`log K`), Axes 1 `3n` lines (`log D`).
    """
    V0 = _vertices(V0, "V0")
    V1 = _vertices(V1, "V1")
    F = _faces(F, V0.shape[0])
    X = _frames(frames, V0.shape[0])
    ts = _times(ts, X.shape[0])
    order = np.argsort(ts, kind="stable")
    ts, X = ts[order], X[order]
    groups = select_faces(V0, V1, F, n)
    with np.errstate(divide="ignore"):
        logK, logD = (np.log(x) for x in _distortion(V0, X, F))  # (T, F) each

    if axes is None:
        fig = _figure(figsize=(9.0, 3.6), layout="constrained")
        axes = fig.subplots(1, 2)
    else:
        if len(axes) != 2:
            raise ValueError(f"axes must be two Axes, got {len(axes)}")
        fig = cast("Figure", axes[0].figure)
    spec = (
        (axes[0], logK, "K_least", K_LEAST, "least distorted"),
        (axes[0], logK, "K_most", K_MOST, "most distorted"),
        (axes[1], logD, "D_least", D_LEAST, "least distorted"),
        (axes[1], logD, "D_down", D_DOWN, "most scaled down"),
        (axes[1], logD, "D_up", D_UP, "most scaled up"),
    )
    for ax, data, key, color, name in spec:
        for j, f in enumerate(groups[key]):
            ax.plot(
                ts, data[:, f], color=color, lw=linewidth, alpha=0.8, label=name if j == 0 else None
            )
    axes[0].set_ylabel("log K(t)")
    axes[1].set_ylabel("log D(t)")
    for ax in axes:
        ax.set_xlabel("t")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8, loc="best")
    axes[0].set_title("conformal distortion", fontsize=10)
    axes[1].set_title("area distortion", fontsize=10)
    if title is not None:
        fig.suptitle(title)
    return fig


def curvature_curves(
    ts: Any,
    curvatures: Mapping[str, Any],
    *,
    ax: Axes | None = None,
    ylabel: str = "mean |Gaussian curvature|",
    title: str | None = None,
) -> Figure:
    r"""The mean curvature of the blended edge lengths over `t`, one curve per blending (Fig. 3).

    **Arguments:**

    - `ts`: `(T,)` times.
    - `curvatures`: blending name -> `(T,)` mean curvatures, or `(T, n)` per-vertex curvatures
      (then the mean of `|curvature|` over the finite entries of each row is plotted). NaN, e.g.
      where the triangle inequality fails, leaves a gap.
    - `ax`: the Axes; default a new Figure. `ylabel`, `title`: labels.

    **Returns:** the Figure, one line per entry of `curvatures`, labelled by its key.
    """
    ts = np.asarray(ts, dtype=np.float64).ravel()
    if ax is None:
        fig = _figure(figsize=(5.0, 3.4), layout="constrained")
        ax = fig.add_subplot()
    else:
        fig = cast("Figure", ax.figure)
    colors = {"linear": "tab:orange", "sqrt": "tab:green", "log": "tab:blue"}
    for name, c in curvatures.items():
        c = np.asarray(c, dtype=np.float64)
        if c.ndim == 2:
            a = np.abs(c)
            finite = np.isfinite(a)
            with np.errstate(invalid="ignore"):
                c = np.where(
                    finite.any(axis=1), np.where(finite, a, 0).sum(1) / finite.sum(1), np.nan
                )
        if c.shape != ts.shape:
            raise ValueError(
                f"curvatures[{name!r}] must have shape ({ts.size},) or ({ts.size}, n),"
                f" got {c.shape}"
            )
        ax.plot(ts, c, marker="o", ms=3, label=str(name), color=colors.get(str(name)))
    ax.set_xlabel("t")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend()
    if title is not None:
        ax.set_title(title)
    return fig


def comparison_grid(
    V0: Any,
    V1: Any,
    F: Any,
    frames: Mapping[Any, Any],
    *,
    error: str = "D",
    vmax: float | None = None,
    cmap: Any = "viridis",
    texture_from: Any = None,
    title: str | None = None,
    panel_size: float = 3.0,
) -> Figure:
    r"""Frames of several methods side by side, coloured by one error with shared limits (Fig. 7).

    **Arguments:**

    - `V0`, `V1`: source and target `(V, 2)`; `F`: faces.
    - `frames`: `(blend, realize) -> (V, 2)` frame (all at the same `t`); rows are the
      realizations and columns the blendings, in order of first appearance. Keys that are not
      pairs are laid out in one row.
    - `error`: `"D"` (`|D_err|`) or `"K"` (`|K_err|`).
    - `vmax`: the shared upper colour limit; default the largest error of all frames (lower: 0).
    - `cmap`: the colour map. `texture_from`: overlay the checkerboard of these source coordinates.
    - `title`: a title over the grid.

    **Returns:** the Figure; one Axes per frame (titled by its key, the mean error and flipped
    face count), empty grid cells removed, and one shared colour bar.
    """
    if error not in ("K", "D"):
        raise ValueError(f"error must be 'K' or 'D', got {error!r}")
    if not frames:
        raise ValueError("frames is empty")
    V0 = _vertices(V0, "V0")
    V1 = _vertices(V1, "V1")
    F = _faces(F, V0.shape[0])
    keys = list(frames)
    pairs = all(isinstance(k, tuple) and len(k) == 2 for k in keys)
    if pairs:
        cols = list(dict.fromkeys(k[0] for k in keys))
        rows = list(dict.fromkeys(k[1] for k in keys))
        where = {k: (rows.index(k[1]), cols.index(k[0])) for k in keys}
    else:
        cols, rows = keys, [None]
        where = {k: (0, i) for i, k in enumerate(keys)}
    errs = {}
    flips = {}
    for k in keys:
        Vt = _vertices(frames[k], f"frames[{k!r}]")
        K_err, D_err = _distortion_error(V0, V1, Vt, F)
        errs[k] = np.abs(K_err if error == "K" else D_err)
        flips[k] = int(np.count_nonzero(_flipped(Vt, F) != _flipped(V0, F)))
    if vmax is None:
        vmax = max(float(np.nanmax(e)) if e.size else 0.0 for e in errs.values())
    lo, hi = _limits(np.array([0.0]), 0.0, vmax)
    fig = _figure(
        figsize=(panel_size * len(cols) + 1.0, panel_size * len(rows)), layout="constrained"
    )
    grid = fig.subplots(len(rows), len(cols), squeeze=False)
    used: set[tuple[int, int]] = set()
    for k in keys:
        r, c = where[k]
        used.add((r, c))
        name = " / ".join(map(str, k)) if isinstance(k, tuple) else str(k)
        e = errs[k]
        frame_errors(
            frames[k],
            F,
            e,
            ax=grid[r, c],
            cmap=cmap,
            vmin=lo,
            vmax=hi,
            colorbar=False,
            texture_from=texture_from,
            title=f"{name}\nmean |{error}_err| {np.nanmean(e):.3g}"
            + (f", {flips[k]} flipped" if flips[k] else ""),
        )
        grid[r, c].title.set_fontsize(9)
    for r in range(len(rows)):
        for c in range(len(cols)):
            if (r, c) not in used:
                grid[r, c].remove()
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    cm = colormaps[cmap] if isinstance(cmap, str) else cmap
    sm = ScalarMappable(norm=Normalize(lo, hi), cmap=cm)
    sm.set_array(np.concatenate([errs[k] for k in keys]))
    drawn = [grid[r, c] for r, c in sorted(used)]
    fig.colorbar(sm, ax=drawn, shrink=0.8, label=f"|{error}_err|")
    if title is not None:
        fig.suptitle(title)
    return fig


# ------------------------------------------------------------------------------------------------
# animation


def _temp_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp{path.suffix}")


def save_animation(
    frames: Any,
    F: Any,
    path: str | os.PathLike,
    *,
    values: Any = None,
    fps: float = 10,
    cmap: Any = None,
    vmin: float | None = None,
    vmax: float | None = None,
    texture_from: Any = None,
    cell: float | None = None,
    titles: Sequence[str] | None = None,
    dpi: int = 100,
    size: float = 4.0,
    colorbar: bool = True,
    label: str | None = None,
) -> pathlib.Path:
    r"""Render frames `(T, V, 2)` to an animated GIF (Pillow) or MP4 (ffmpeg).

    Every frame is drawn with Agg in fixed limits (the bounding box of all frames), faces
    coloured by `values` with colour limits shared by all frames, and/or the checkerboard of
    `texture_from` (see `frame_errors`); with neither, a flat mesh. The file is written
    atomically: to a temporary file in the same folder, then renamed over `path`.

    **Arguments:**

    - `frames`: `(T, V, 2)`; `F`: faces `(F, 3)`.
    - `path`: `*.gif` or `*.mp4` (the suffix picks the format). MP4 needs `ffmpeg` on the `PATH`.
    - `values`: `(T, F)` per-frame, per-face values, or `(F,)` for all frames, or `None`.
    - `fps`: frames per second. `cmap`, `vmin`, `vmax`, `label`, `colorbar`: as in
      `frame_errors` (limits over all frames). `titles`: one title per frame (default `t` index).
    - `dpi`, `size`: the resolution and the size in inches of the square frame.

    **Returns:** the path written.

    **Raises:** `ValueError` for bad shapes or an unsupported suffix; `RuntimeError` when MP4 is
    asked for and ffmpeg is not found (before anything is rendered).
    """
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: unsupported animation type {path.suffix!r}; use .gif or .mp4")
    ffmpeg: str = ""
    if suffix == ".mp4":
        found = shutil.which("ffmpeg")
        if found is None:
            raise RuntimeError(
                f"ffmpeg not found on the PATH, needed to write {path}; install ffmpeg or use .gif"
            )
        ffmpeg = found
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    X = np.asarray(frames, dtype=np.float64)
    if X.ndim != 3 or X.shape[2] < 2 or X.shape[0] < 1:
        raise ValueError(f"frames must have shape (T, V, 2) with T >= 1, got {X.shape}")
    X = X[..., :2]
    T = X.shape[0]
    Fi = _faces(F, X.shape[1])
    n_faces = Fi.shape[0]
    vals = None
    if values is not None:
        vals = np.asarray(values, dtype=np.float64)
        if vals.shape == (n_faces,):
            vals = np.broadcast_to(vals, (T, n_faces))
        if vals.shape != (T, n_faces):
            raise ValueError(
                f"values must have shape ({T}, {n_faces}) or ({n_faces},), got {vals.shape}"
            )
    if titles is not None and len(titles) != T:
        raise ValueError(f"titles must have one entry per frame ({T}), got {len(titles)}")
    parity = None if texture_from is None else checkerboard(texture_from, Fi, cell=cell)

    fig = _figure(figsize=(size + (0.9 if vals is not None and colorbar else 0.0), size), dpi=dpi)
    ax = fig.add_axes((0.02, 0.02, size / (fig.get_figwidth()) - 0.04, 0.9))
    _set_extent(ax, X.reshape(-1, 2))
    edge = (0.1, 0.1, 0.1, 0.35) if n_faces < 3000 else "face"
    coll = PolyCollection(X[0][Fi], edgecolors=edge, linewidths=0.3 if n_faces < 3000 else 0.0)
    ax.add_collection(coll)
    cm = norm = None
    if vals is not None:
        lo, hi = _limits(vals.ravel(), vmin, vmax)
        cm = colormaps[cmap or _default_cmap(lo)] if not hasattr(cmap, "N") else cmap
        norm = Normalize(lo, hi)
        if colorbar:
            from matplotlib.cm import ScalarMappable

            cax = fig.add_axes((size / fig.get_figwidth() - 0.02, 0.1, 0.035, 0.75))
            sm = ScalarMappable(norm=norm, cmap=cm)
            _colorbar(fig, sm, vals.ravel(), label, vmin is None or vmax is None, cax=cax)
    title = ax.set_title("")

    def render(i: int) -> np.ndarray:
        coll.set_verts(X[i][Fi])
        colors = _face_colors(None if vals is None else vals[i], parity, cm, norm, n_faces)
        coll.set_facecolor(cast(Any, colors))
        title.set_text(titles[i] if titles is not None else f"frame {i + 1}/{T}")
        fig.canvas.draw()
        return np.asarray(cast(Any, fig.canvas).buffer_rgba())[..., :3].copy()

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temp_path(path)
    try:
        if suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(render(i)) for i in range(T)]
            images = [im.quantize(colors=255, method=Image.Quantize.MEDIANCUT) for im in images]
            images[0].save(
                tmp,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=max(1, round(1000 / fps)),
                loop=0,
                disposal=1,
            )
        else:
            first = render(0)
            h, w = first.shape[:2]
            cmd = [
                ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                "-s", f"{w}x{h}", "-r", f"{fps}", "-i", "-",
                "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
                "-vcodec", "libx264", "-f", "mp4", str(tmp),
            ]  # fmt: skip
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            assert proc.stdin is not None
            try:
                proc.stdin.write(first.tobytes())
                for i in range(1, T):
                    proc.stdin.write(render(i).tobytes())
                proc.stdin.close()
            except BrokenPipeError:
                pass
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            if proc.wait() != 0:
                raise RuntimeError(f"ffmpeg failed writing {path}: {err.strip()}")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
