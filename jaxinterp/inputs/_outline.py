r"""Planar triangle meshes from closed outlines.

`mesh_from_outline` meshes a simple polygon (optionally with polygonal holes) with Shewchuk's
`Triangle` (a constrained Delaunay triangulation refined by Ruppert's algorithm; Shewchuk 1996,
"Triangle: Engineering a 2D Quality Mesh Generator and Delaunay Triangulator"), through the
`triangle` Python package.
`demo_mesh` meshes one of the built-in outlines (`jaxinterp.inputs._shapes`) with about a
requested number of faces.

Everything here is NumPy: it produces inputs, it is not on the differentiable path.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import ArrayLike, Float

from ..geometry._topology import polygon_area
from ._polygon import (
    as_polygon,
    first_crossing,
    interior_point,
    perimeter,
    points_in_polygon,
    ring_offsets,
)
from ._shapes import OUTLINES

if TYPE_CHECKING:
    from ..geometry._mesh import Mesh

__all__ = ["demo_mesh", "mesh_from_outline"]

# A quality mesh (minimum angle 30 degrees) from `Triangle` with area bound `a` has faces of mean
# area about `_FILL * a` (measured on the built-in outlines, 0.59-0.65 from 100 to 10000 faces, with
# the boundary sampled at the faces' size); used to turn a face count into an area bound.
_FILL = 0.64
_DEFAULT_FACES = 1000


def mesh_from_outline(
    polygon: Float[ArrayLike, "n 2"],
    holes: Sequence[Float[ArrayLike, "h 2"]] = (),
    *,
    max_area: float | None = None,
    quality: bool = True,
    min_angle: float = 30.0,
) -> Mesh:
    r"""A triangle mesh of the region bounded by a simple polygon, minus polygonal holes.

    The polygon and the holes are the segments of a planar straight-line graph meshed by
    `Triangle` (Shewchuk 1996): a constrained Delaunay triangulation (switch `p`), refined by
    Ruppert's algorithm until no angle is below `min_angle` degrees (`q`, when `quality`) and no
    face has area above `max_area` (`a`). Boundary segments may be split by inserted points. Each
    hole is passed to `Triangle` as a point strictly inside it (the centroid of the largest triangle
    of the hole's own triangulation, which works for non-convex holes).

    **Arguments:**

    - `polygon`: the outer boundary, shape `(n, 2)`, `n >= 3`, counter-clockwise or clockwise, not
      repeating the first point (an exact repeat at the end is dropped). It must be simple: no two
      edges may touch or cross except consecutive ones at their common point.
    - `holes`: polygons `(h, 2)` inside `polygon`, each simple, pairwise disjoint, not nested.
    - `max_area`: largest face area. Default: `A / (0.64 * 1000)` with `A` the area of the region
      (the faces' mean area is about 0.64 times the bound), which gives about 1000 faces when the
      boundary is not sampled much finer than the faces (boundary edges of about `0.05 sqrt(A)`).
    - `quality`: refine to a minimum angle (Ruppert); with `False` only `max_area` refines.
    - `min_angle`: the minimum angle in degrees, in `(0, 34]` (above about 34 degrees Triangle may
      not terminate).

    **Returns:** a `jaxinterp.Mesh` (faces counter-clockwise), with a single boundary loop when
    there are no holes and one more per hole.

    **Raises:** `ValueError` for a polygon with fewer than 3 points, non-finite or repeated points,
    self-intersections (naming the two edges), zero area, a hole outside the polygon or inside
    another hole, or bad `max_area` / `min_angle`.
    """
    import triangle

    from ..geometry._mesh import Mesh

    outer = as_polygon(polygon, "polygon")
    if isinstance(holes, np.ndarray) and holes.ndim == 2:
        raise ValueError("`holes` must be a sequence of (h, 2) polygons, got a single (h, 2) array")
    inner = [as_polygon(h, f"holes[{k}]") for k, h in enumerate(holes)]
    rings = [outer, *inner]
    names = ["polygon", *[f"holes[{k}]" for k in range(len(inner))]]

    crossing = first_crossing(rings)
    if crossing is not None:
        ra, ea, rb, eb = crossing
        na, nb = len(rings[ra]), len(rings[rb])
        raise ValueError(
            f"the outline is not simple: edge {ea} ({ea}->{(ea + 1) % na}) of `{names[ra]}` "
            f"touches or crosses edge {eb} ({eb}->{(eb + 1) % nb}) of `{names[rb]}`"
        )
    areas = [abs(polygon_area(r)) for r in rings]
    for name, area, ring in zip(names, areas, rings, strict=True):
        if not area > 1e-14 * np.ptp(ring, axis=0).max() ** 2:
            raise ValueError(f"`{name}` has zero area")
    for k, h in enumerate(inner):
        if not points_in_polygon(h[:1], outer)[0]:
            raise ValueError(f"`holes[{k}]` is not inside `polygon`")
        for k2, g in enumerate(inner):
            if k2 != k and points_in_polygon(h[:1], g)[0]:
                raise ValueError(
                    f"`holes[{k}]` lies inside `holes[{k2}]`; nested holes are refused"
                )

    region_area = areas[0] - sum(areas[1:])
    if max_area is None:
        max_area = region_area / (_FILL * _DEFAULT_FACES)
    max_area = float(max_area)
    if not (np.isfinite(max_area) and max_area > 0):
        raise ValueError(f"`max_area` must be a positive finite number, got {max_area}")
    if max_area < region_area * 1e-7:
        raise ValueError(
            f"`max_area`={max_area:g} would give more than ten million faces for area "
            f"{region_area:g}"
        )
    min_angle = float(min_angle)
    if quality and not (0 < min_angle <= 34):
        raise ValueError(f"`min_angle` must be in (0, 34] degrees, got {min_angle}")

    offsets = ring_offsets(rings)
    segments = np.concatenate(
        [
            np.stack([np.arange(len(r)), (np.arange(len(r)) + 1) % len(r)], axis=1) + off
            for r, off in zip(rings, offsets, strict=True)
        ]
    )
    pslg: dict[str, np.ndarray] = {"vertices": np.concatenate(rings), "segments": segments}
    if inner:
        pslg["holes"] = np.stack([interior_point(h) for h in inner])
    # Triangle's switches take plain decimals: "a4.9e-05" would read as a4.9 followed by switches.
    opts = "pQ" + (f"q{min_angle:.10f}" if quality else "") + f"a{max_area:.20f}"
    out = triangle.triangulate(pslg, opts)
    X = np.asarray(out["vertices"], dtype=np.float64)
    T = np.asarray(out["triangles"], dtype=np.int64)
    # Triangle may keep input vertices that no triangle uses (never for a valid outline); drop them.
    used = np.zeros(len(X), dtype=bool)
    used[T.ravel()] = True
    if not np.all(used):
        remap = np.cumsum(used) - 1
        X, T = X[used], remap[T]
    return Mesh(X, T.astype(np.int32))


def demo_mesh(name: str = "figure", n_faces: int = 1000) -> Mesh:
    r"""A mesh of a built-in outline (`"figure"`, `"star"` or `"blob"`) with about `n_faces` faces.

    The outline has area `pi`. The boundary is sampled at the edge length `h` of an equilateral
    face of the expected mean area `A / n_faces` (`sqrt(3)/4 h^2 = A / n_faces`), and the area
    bound is then corrected twice by the ratio of the face count obtained to `n_faces`, so the
    count is typically within a few percent.

    **Returns:** a `jaxinterp.Mesh`, a disk (one boundary loop), faces counter-clockwise.
    """
    if name not in OUTLINES:
        raise ValueError(f"`name` must be one of {sorted(OUTLINES)}, got {name!r}")
    if int(n_faces) != n_faces or n_faces < 8:
        raise ValueError(f"`n_faces` must be an integer >= 8, got {n_faces}")
    make = OUTLINES[name]
    area = np.pi
    h = np.sqrt(4 * area / (np.sqrt(3) * n_faces))
    length = perimeter(make(n=4096))
    least = 16 if name != "star" else 20
    outline = make(n=max(least, round(length / h)))
    max_area = area / (_FILL * n_faces)
    mesh = mesh_from_outline(outline, max_area=max_area)
    for _ in range(2):
        ratio = len(mesh.faces) / n_faces
        if abs(ratio - 1) < 0.02:
            break
        max_area *= ratio
        mesh = mesh_from_outline(outline, max_area=max_area)
    return mesh
