"""What every figure of the package shares: a Figure outside of `pyplot`, the checks of the input
arrays, the extent of a mesh's Axes, and NumPy twins of the distortion measures (so that plotting
compiles no JAX program).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def figure(**kwargs) -> Figure:
    """A Figure with an Agg canvas, not managed by pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def two_axes(axes: Sequence[Axes] | None, figsize: tuple[float, float]) -> tuple[Figure, Any]:
    """The Figure and the two Axes to draw on: `axes` (two Axes, of a Figure of the caller's) or,
    when `None`, a new Figure of size `figsize` with two Axes side by side."""
    if axes is None:
        fig = figure(figsize=figsize, layout="constrained")
        return fig, fig.subplots(1, 2)
    if len(axes) != 2:
        raise ValueError(f"axes must be two Axes, got {len(axes)}")
    return cast("Figure", axes[0].figure), axes


def as_vertices(V: Any, name: str = "V") -> np.ndarray:
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape (n_vertices, 2), got {V.shape}")
    return V[:, :2]


def as_faces(F: Any, n_vertices: int) -> np.ndarray:
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise ValueError(f"F must be an (n_faces, 3) integer array, got {F.dtype} {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= n_vertices):
        raise ValueError(f"F has vertex indices out of range [0, {n_vertices})")
    return F.astype(np.int64)


def as_per_face(values: Any, n_faces: int, name: str = "values") -> np.ndarray:
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (n_faces,):
        raise ValueError(
            f"{name} must have one value per face, shape ({n_faces},), got {values.shape}"
        )
    return values


def set_extent(ax: Axes, P: np.ndarray, pad: float = 0.03) -> None:
    lo, hi = P.min(axis=0), P.max(axis=0)
    span = float(np.max(hi - lo)) or 1.0
    ax.set_xlim(lo[0] - pad * span, hi[0] + pad * span)
    ax.set_ylim(lo[1] - pad * span, hi[1] + pad * span)
    ax.set_aspect("equal")
    ax.set_axis_off()


def flipped(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    P = V[F]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] <= 0


def distortion(V0: np.ndarray, Vt: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def distortion_error(
    V0: np.ndarray, V1: np.ndarray, Vt: np.ndarray, F: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of `jaxinterp.distortion_error` (signed, Eq. 5-6)."""
    K1, D1 = distortion(V0, V1, F)
    Kt, Dt = distortion(V0, Vt, F)

    def dist(x, b):
        lo, hi = np.minimum(0.0, b), np.maximum(0.0, b)
        return np.where(x < lo, x - lo, np.where(x > hi, x - hi, 0.0))

    with np.errstate(divide="ignore"):
        return dist(np.log(Kt), np.log(K1)), dist(np.log(Dt), np.log(D1))
