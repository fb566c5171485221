r"""The comparison grid (Sec. 7): several methods' frames side by side at several times, each face
coloured by its distortion error on one colour scale.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from . import _colors, _common
from ._frame import frame_errors

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure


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
    V0 = _common.as_vertices(V0, "V0")
    V1 = _common.as_vertices(V1, "V1")
    F = _common.as_faces(F, V0.shape[0])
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
        Vt = _common.as_vertices(frames[k], f"frames[{k!r}]")
        K_err, D_err = _common.distortion_error(V0, V1, Vt, F)
        errs[k] = np.abs(K_err if error == "K" else D_err)
        flips[k] = int(np.count_nonzero(_common.flipped(Vt, F) != _common.flipped(V0, F)))
    if vmax is None:
        vmax = max(float(np.nanmax(e)) if e.size else 0.0 for e in errs.values())
    lo, hi = _colors.limits(np.array([0.0]), 0.0, vmax)
    fig = _common.figure(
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
