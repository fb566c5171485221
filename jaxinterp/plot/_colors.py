"""How faces are coloured: default colour limits and maps, colour bars that say when every face has
the same value, and the paper's checkerboard texture (a pattern laid over the source, carried along
by the frames).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from . import _common

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

# The paper's colours for the selected faces of the distortion curves (Sec. 7).
K_LEAST = "purple"
K_MOST = "red"
D_LEAST = "green"
D_DOWN = "gold"
D_UP = "blue"


def limits(values: np.ndarray, vmin: float | None, vmax: float | None) -> tuple[float, float]:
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


def constant_value(values: np.ndarray) -> float | None:
    """The value shared by every finite entry of `values`, or `None` when they differ (or none is
    finite)."""
    finite = values[np.isfinite(values)]
    if finite.size and finite.min() == finite.max():
        return float(finite[0])
    return None


def colorbar(
    fig: Figure, mappable: Any, values: np.ndarray, label: str | None, free: bool, **kwargs
) -> None:
    """A colour bar labelled `label`. When every face has the same value the label says so
    ("all faces 0"), and when the limits were not both given (`free`: `limits` widened a
    meaningless empty range) the bar carries that one value as its only tick."""
    cb = fig.colorbar(mappable, **kwargs)
    c = constant_value(values)
    if c is not None:
        if free:
            cb.set_ticks([c])
        label = f"{label or ''} (all faces {c:.3g})".strip()
    if label:
        cb.set_label(label)


def default_cmap(vmin: float) -> str:
    return "coolwarm" if vmin < 0 else "viridis"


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
    X = _common.as_vertices(texture_from, "texture_from")
    F = _common.as_faces(F, X.shape[0])
    lo = X.min(axis=0)
    if cell is None:
        cell = float(np.max(X.max(axis=0) - lo)) / n_cells or 1.0
    if not cell > 0:
        raise ValueError(f"cell must be positive, got {cell}")
    c = (X[F].mean(axis=1) - lo) / cell
    return (np.floor(c).astype(np.int64).sum(axis=1) % 2).astype(np.int64)


def texture_parity(texture, checkerboard_, texture_from, V, F, cell) -> np.ndarray | None:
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


def face_colors(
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
