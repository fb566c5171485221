r"""Figures over time (Sec. 7): the distortion curves `log K(t)`, `log D(t)` of the faces the paper
selects, and the curvature of blended edge lengths.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from . import _common
from ._colors import D_DOWN, D_LEAST, D_UP, K_LEAST, K_MOST

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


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
    V0 = _common.as_vertices(V0, "V0")
    V1 = _common.as_vertices(V1, "V1")
    K, D = _common.distortion(V0, V1, _common.as_faces(F, V0.shape[0]))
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
    V0 = _common.as_vertices(V0, "V0")
    V1 = _common.as_vertices(V1, "V1")
    F = _common.as_faces(F, V0.shape[0])
    X = _frames(frames, V0.shape[0])
    ts = _times(ts, X.shape[0])
    order = np.argsort(ts, kind="stable")
    ts, X = ts[order], X[order]
    groups = select_faces(V0, V1, F, n)
    with np.errstate(divide="ignore"):
        logK, logD = (np.log(x) for x in _common.distortion(V0, X, F))  # (T, F) each

    fig, axes = _common.two_axes(axes, figsize=(9.0, 3.6))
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
        fig = _common.figure(figsize=(5.0, 3.4), layout="constrained")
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
