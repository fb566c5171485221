r"""Planar triangle meshes from closed outlines, and built-in outlines generated in code.

`mesh_from_outline` meshes a simple polygon (optionally with polygonal holes) with Shewchuk's
`Triangle` (a constrained Delaunay triangulation refined by Ruppert's algorithm; Shewchuk 1996,
"Triangle: Engineering a 2D Quality Mesh Generator and Delaunay Triangulator"), through the
`triangle` Python package.
`star_outline`, `blob_outline` and `figure_outline` generate test shapes, and `demo_mesh` meshes one
of them with about a requested number of faces.

Everything here is NumPy: it produces inputs, it is not on the differentiable path.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import ArrayLike, Float

if TYPE_CHECKING:
    from ..geometry._mesh import Mesh

__all__ = [
    "blob_outline",
    "demo_mesh",
    "figure_outline",
    "mesh_from_outline",
    "star_outline",
]

# A quality mesh (minimum angle 30 degrees) from `Triangle` with area bound `a` has faces of mean
# area about `_FILL * a` (measured on the built-in outlines, 0.59-0.65 from 100 to 10000 faces, with
# the boundary sampled at the faces' size); used to turn a face count into an area bound.
_FILL = 0.64
_DEFAULT_FACES = 1000
_CHUNK_PAIRS = 2**18  # edge pairs tested at once by `_first_crossing`


# --------------------------------------------------------------------------------------------------
# polygon geometry
# --------------------------------------------------------------------------------------------------


def _polygon_area(P: Float[np.ndarray, "n 2"]) -> float:
    """Signed area (shoelace formula), positive for a counter-clockwise polygon."""
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _polygon_centroid(P: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "2"]:
    """Area centroid of a simple polygon, `c = 1/(6A) sum (p_i + p_{i+1}) (p_i x p_{i+1})`."""
    Q = np.roll(P, -1, axis=0)
    cross = P[:, 0] * Q[:, 1] - Q[:, 0] * P[:, 1]
    area = 0.5 * np.sum(cross)
    return np.sum((P + Q) * cross[:, None], axis=0) / (6.0 * area)


def _perimeter(P: Float[np.ndarray, "n 2"]) -> float:
    return float(np.sum(np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)))


def _points_in_polygon(points: Float[np.ndarray, "m 2"], P: Float[np.ndarray, "n 2"]) -> np.ndarray:
    """Even-odd (crossing number) point-in-polygon test, boolean `(m,)`; undefined on the edges."""
    x, y = points[:, 0:1], points[:, 1:2]
    a = P[None, :, :]
    b = np.roll(P, -1, axis=0)[None, :, :]
    ax, ay, bx, by = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    straddles = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = ax + (y - ay) * (bx - ax) / (by - ay)
    crossings = straddles & (x < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """`(b - a) x (c - a)`: positive when `a, b, c` turn counter-clockwise."""
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def _first_crossing(rings: Sequence[np.ndarray]) -> tuple[int, int, int, int] | None:
    """The first pair of edges of `rings` that touch or cross, as `(ring, edge, ring, edge)`.

    Edge `k` of a ring joins its points `k` and `k + 1` (cyclically). Two edges that are not
    consecutive in the same ring must be disjoint as closed segments; two consecutive edges may
    only share their common point (a fold-back onto the previous edge counts as a crossing). Exact
    orientation tests on floats, `O(m^2)` in the total number of edges `m`, in chunks.
    """
    P = np.concatenate(rings)
    Q = np.concatenate([np.roll(r, -1, axis=0) for r in rings])
    ring_id = np.concatenate([np.full(len(r), k) for k, r in enumerate(rings)])
    local = np.concatenate([np.arange(len(r)) for r in rings])
    size = np.concatenate([np.full(len(r), len(r)) for r in rings])
    m = len(P)
    length = np.linalg.norm(Q - P, axis=1)
    diameter = float(np.linalg.norm(np.ptp(P, axis=0)))

    # Consecutive edges: the turn at their common point must not fold back (zero-angle spike).
    nxt = np.concatenate(
        [
            np.roll(np.arange(len(r)), -1) + off
            for r, off in zip(rings, _offsets(rings), strict=True)
        ]
    )
    d0 = Q - P
    d1 = Q[nxt] - P[nxt]
    cross = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
    dot = np.sum(d0 * d1, axis=1)
    scale = np.linalg.norm(d0, axis=1) * np.linalg.norm(d1, axis=1)
    spike = (np.abs(cross) <= 1e-12 * scale) & (dot < 0)
    if np.any(spike):
        e = int(np.flatnonzero(spike)[0])
        f = int(nxt[e])
        return int(ring_id[e]), int(local[e]), int(ring_id[f]), int(local[f])

    lo, hi = np.minimum(P, Q), np.maximum(P, Q)
    chunk = max(16, _CHUNK_PAIRS // m)
    for start in range(0, m, chunk):
        rows = np.arange(start, min(start + chunk, m))
        # Candidates: later edges, not consecutive in the same ring, with overlapping bounding
        # boxes (necessary for closed segments to meet, collinear or not).
        box = np.all(
            (hi[rows, None, :] >= lo[None, :, :]) & (hi[None, :, :] >= lo[rows, None, :]), axis=-1
        )
        di = (local[None, :] - local[rows, None]) % size[rows, None]
        adjacent = (ring_id[rows, None] == ring_id[None, :]) & (
            (di == 1) | (di == size[rows, None] - 1)
        )
        later = np.arange(m)[None, :] > rows[:, None]
        r, c = np.nonzero(box & later & ~adjacent)
        if r.size == 0:
            continue
        i, j = rows[r], c
        p1, p2, p3, p4 = P[i], Q[i], P[j], Q[j]
        # An orientation `(b - a) x (c - a)` within `1e-12 |b - a| diameter` of zero counts as
        # zero (its rounding error is about `1e-16 |b - a| diameter`): near-collinear edges of a
        # finely sampled straight side must not pass as crossing by the signs of rounding errors.
        tol_i, tol_j = 1e-12 * diameter * length[i], 1e-12 * diameter * length[j]
        s1 = _sign(_orient(p3, p4, p1), tol_j)
        s2 = _sign(_orient(p3, p4, p2), tol_j)
        s3 = _sign(_orient(p1, p2, p3), tol_i)
        s4 = _sign(_orient(p1, p2, p4), tol_i)
        # With overlapping boxes, collinear edges overlap; otherwise the straddle tests decide.
        hit = (s1 * s2 <= 0) & (s3 * s4 <= 0)
        if np.any(hit):
            k = int(np.flatnonzero(hit)[0])
            e, f = int(i[k]), int(j[k])
            return int(ring_id[e]), int(local[e]), int(ring_id[f]), int(local[f])
    return None


def _sign(x: np.ndarray, tol: np.ndarray) -> np.ndarray:
    return np.where(x > tol, 1, np.where(x < -tol, -1, 0))


def _offsets(rings: Sequence[np.ndarray]) -> list[int]:
    return [0, *np.cumsum([len(r) for r in rings])[:-1].tolist()]


def _as_polygon(polygon: ArrayLike, name: str) -> Float[np.ndarray, "n 2"]:
    """Check a closed polygon `(n, 2)`; an exact repeat of the first point at the end is dropped."""
    P = np.asarray(polygon, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"`{name}` must have shape (n, 2), got {P.shape}")
    if len(P) >= 2 and np.array_equal(P[0], P[-1]):
        P = P[:-1]
    if len(P) < 3:
        raise ValueError(f"`{name}` needs at least 3 distinct points, got {len(P)}")
    if not np.all(np.isfinite(P)):
        bad = np.flatnonzero(~np.all(np.isfinite(P), axis=1))
        raise ValueError(f"`{name}` has non-finite coordinates at points {bad[:10].tolist()}")
    lengths = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    if np.any(lengths == 0):
        k = int(np.flatnonzero(lengths == 0)[0])
        raise ValueError(f"`{name}` repeats a point: points {k} and {(k + 1) % len(P)} coincide")
    return P


def _interior_point(P: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "2"]:
    """A point strictly inside the simple polygon `P`: the centroid of the largest triangle of its
    constrained Delaunay triangulation (any polygon shape, convex or not)."""
    import triangle

    n = len(P)
    seg = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    out = triangle.triangulate({"vertices": P, "segments": seg}, "pQ")
    X, T = out["vertices"], out["triangles"]
    e1 = X[T[:, 1]] - X[T[:, 0]]
    e2 = X[T[:, 2]] - X[T[:, 0]]
    k = int(np.argmax(np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])))
    return X[T[k]].mean(axis=0)


# --------------------------------------------------------------------------------------------------
# meshing
# --------------------------------------------------------------------------------------------------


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

    outer = _as_polygon(polygon, "polygon")
    if isinstance(holes, np.ndarray) and holes.ndim == 2:
        raise ValueError("`holes` must be a sequence of (h, 2) polygons, got a single (h, 2) array")
    inner = [_as_polygon(h, f"holes[{k}]") for k, h in enumerate(holes)]
    rings = [outer, *inner]
    names = ["polygon", *[f"holes[{k}]" for k in range(len(inner))]]

    crossing = _first_crossing(rings)
    if crossing is not None:
        ra, ea, rb, eb = crossing
        na, nb = len(rings[ra]), len(rings[rb])
        raise ValueError(
            f"the outline is not simple: edge {ea} ({ea}->{(ea + 1) % na}) of `{names[ra]}` "
            f"touches or crosses edge {eb} ({eb}->{(eb + 1) % nb}) of `{names[rb]}`"
        )
    areas = [abs(_polygon_area(r)) for r in rings]
    for name, area, ring in zip(names, areas, rings, strict=True):
        if not area > 1e-14 * np.ptp(ring, axis=0).max() ** 2:
            raise ValueError(f"`{name}` has zero area")
    for k, h in enumerate(inner):
        if not _points_in_polygon(h[:1], outer)[0]:
            raise ValueError(f"`holes[{k}]` is not inside `polygon`")
        for k2, g in enumerate(inner):
            if k2 != k and _points_in_polygon(h[:1], g)[0]:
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

    offsets = _offsets(rings)
    segments = np.concatenate(
        [
            np.stack([np.arange(len(r)), (np.arange(len(r)) + 1) % len(r)], axis=1) + off
            for r, off in zip(rings, offsets, strict=True)
        ]
    )
    pslg: dict[str, np.ndarray] = {"vertices": np.concatenate(rings), "segments": segments}
    if inner:
        pslg["holes"] = np.stack([_interior_point(h) for h in inner])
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


# --------------------------------------------------------------------------------------------------
# built-in outlines
# --------------------------------------------------------------------------------------------------


def _resample_closed(
    curve: Callable[[np.ndarray], np.ndarray], n: int, density: int = 64
) -> Float[np.ndarray, "n 2"]:
    """`n` points evenly spaced by arc length on the closed curve `curve(s)`, `s` in `[0, 1)`.

    The curve is sampled at `density * n` parameters, and the points are placed on that dense
    polyline by linear interpolation of its cumulative arc length.
    """
    s = np.arange(density * n) / (density * n)
    dense = curve(s)
    closed = np.concatenate([dense, dense[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    target = np.arange(n) / n * arc[-1]
    return np.stack(
        [np.interp(target, arc, closed[:, 0]), np.interp(target, arc, closed[:, 1])], axis=1
    )


def _normalize(P: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "n 2"]:
    """Orient counter-clockwise, move the area centroid to the origin and scale to area `pi`."""
    if _polygon_area(P) < 0:
        P = P[::-1]
    P = P - _polygon_centroid(P)
    P = P * np.sqrt(np.pi / _polygon_area(P))
    return np.ascontiguousarray(P, dtype=np.float64)


def _check_n(n: int, least: int) -> int:
    if int(n) != n or n < least:
        raise ValueError(f"`n` must be an integer >= {least}, got {n}")
    return int(n)


def star_outline(n_arms: int = 5, inner: float = 0.5, n: int = 120) -> Float[np.ndarray, "n 2"]:
    r"""A star polygon with `n_arms` sharp tips, sampled by `n` points along its edges.

    The corners alternate between radius `1` at angles `pi/2 + 2 pi k / n_arms` (the tips; one tip
    points up) and radius `inner` half-way between (the notches); each of the `2 n_arms` straight
    edges is split evenly, so the corners are kept exactly. The result is then scaled.

    **Arguments:**

    - `n_arms`: number of tips, `>= 2`.
    - `inner`: notch radius relative to the tip radius, in `(0, 1]` (`1` gives a regular polygon).
    - `n`: number of points, `>= 2 n_arms`.

    **Returns:** `(n, 2)` float64, counter-clockwise, area centroid at the origin, area `pi`.
    """
    if int(n_arms) != n_arms or n_arms < 2:
        raise ValueError(f"`n_arms` must be an integer >= 2, got {n_arms}")
    n_arms = int(n_arms)
    if not (0 < inner <= 1):
        raise ValueError(f"`inner` must be in (0, 1], got {inner}")
    n = _check_n(n, 2 * n_arms)
    m = 2 * n_arms
    angle = np.pi / 2 + np.pi * np.arange(m) / n_arms
    radius = np.where(np.arange(m) % 2 == 0, 1.0, float(inner))
    corners = radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    counts = n // m + (np.arange(m) < n % m)
    pieces = []
    for k in range(m):
        t = np.arange(counts[k])[:, None] / counts[k]
        pieces.append((1 - t) * corners[k] + t * corners[(k + 1) % m])
    return _normalize(np.concatenate(pieces))


def blob_outline(n: int = 80) -> Float[np.ndarray, "n 2"]:
    r"""A smooth closed blob, the polar curve of a radius with a few Fourier modes.

        r(theta) = 1 + 0.25 cos(2 theta) + 0.15 sin(3 theta + 0.5) + 0.07 cos(5 theta - 1),

    which stays positive (`r >= 0.53`), so the curve is simple (star-shaped about the origin).
    Sampled by `n` points evenly spaced by arc length.

    **Returns:** `(n, 2)` float64, counter-clockwise, area centroid at the origin, area `pi`.
    """
    n = _check_n(n, 8)

    def curve(s: np.ndarray) -> np.ndarray:
        th = 2 * np.pi * s
        r = 1 + 0.25 * np.cos(2 * th) + 0.15 * np.sin(3 * th + 0.5) + 0.07 * np.cos(5 * th - 1)
        return r[:, None] * np.stack([np.cos(th), np.sin(th)], axis=1)

    return _normalize(_resample_closed(curve, n))


# Control polygon of the right half of a gingerbread figure, from the top of the head down to the
# crotch (x >= 0); mirrored for the left half. The figure is a uniform periodic cubic B-spline of
# the full control polygon, which rounds its corners; the spline lies within the convex hull of
# every four consecutive control points, so the limbs keep clear of each other.
_FIGURE_RIGHT = np.array(
    [
        [0.00, 2.05],  # top of the head
        [0.30, 2.02],
        [0.52, 1.88],
        [0.60, 1.62],
        [0.52, 1.36],
        [0.30, 1.20],  # chin
        [0.26, 1.08],  # neck
        [0.50, 1.00],  # shoulder
        [0.85, 0.98],
        [1.20, 0.92],
        [1.50, 0.84],  # hand, upper side
        [1.66, 0.68],
        [1.62, 0.46],  # hand, lower side
        [1.40, 0.38],
        [1.05, 0.40],
        [0.72, 0.36],  # armpit
        [0.64, 0.10],
        [0.66, -0.25],  # hip
        [0.74, -0.60],
        [0.84, -0.95],
        [0.94, -1.30],  # foot, outer side
        [0.90, -1.58],
        [0.66, -1.66],
        [0.40, -1.60],  # foot, inner side
        [0.30, -1.30],
        [0.22, -0.95],
        [0.14, -0.66],  # crotch
    ]
)


def _bspline_closed(C: Float[np.ndarray, "m 2"], s: np.ndarray) -> np.ndarray:
    """Uniform periodic cubic B-spline of the control polygon `C` at parameters `s` in `[0, 1)`."""
    m = len(C)
    u = s * m
    k = np.floor(u).astype(np.int64) % m
    t = (u - np.floor(u))[:, None]
    b0 = (1 - t) ** 3 / 6
    b1 = (3 * t**3 - 6 * t**2 + 4) / 6
    b2 = (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6
    b3 = t**3 / 6
    return b0 * C[(k - 1) % m] + b1 * C[k] + b2 * C[(k + 1) % m] + b3 * C[(k + 2) % m]


def figure_outline(n: int = 128) -> Float[np.ndarray, "n 2"]:
    r"""A gingerbread-man figure: a head, two arms and two legs, as a smooth simple polygon.

    The curve is a uniform periodic cubic B-spline of a hand-made, left-right symmetric control
    polygon (head, neck, arms held out, legs apart), sampled by `n` points evenly spaced by arc
    length. It is simple by construction (checked by the tests at several `n`).

    **Returns:** `(n, 2)` float64, counter-clockwise, area centroid at the origin, area `pi`.
    """
    n = _check_n(n, 16)
    right = _FIGURE_RIGHT[1:]
    left = right * np.array([-1.0, 1.0])
    # counter-clockwise: from the head top down the left side, across the crotch, up the right side
    ccw = np.concatenate([_FIGURE_RIGHT[:1], left, [[0.0, -0.60]], right[::-1]])
    return _normalize(_resample_closed(lambda s: _bspline_closed(ccw, s), n))


_OUTLINES: dict[str, Callable[..., np.ndarray]] = {
    "figure": figure_outline,
    "star": star_outline,
    "blob": blob_outline,
}


def demo_mesh(name: str = "figure", n_faces: int = 1000) -> Mesh:
    r"""A mesh of a built-in outline (`"figure"`, `"star"` or `"blob"`) with about `n_faces` faces.

    The outline has area `pi`. The boundary is sampled at the edge length `h` of an equilateral
    face of the expected mean area `A / n_faces` (`sqrt(3)/4 h^2 = A / n_faces`), and the area
    bound is then corrected twice by the ratio of the face count obtained to `n_faces`, so the
    count is typically within a few percent.

    **Returns:** a `jaxinterp.Mesh`, a disk (one boundary loop), faces counter-clockwise.
    """
    if name not in _OUTLINES:
        raise ValueError(f"`name` must be one of {sorted(_OUTLINES)}, got {name!r}")
    if int(n_faces) != n_faces or n_faces < 8:
        raise ValueError(f"`n_faces` must be an integer >= 8, got {n_faces}")
    make = _OUTLINES[name]
    area = np.pi
    h = np.sqrt(4 * area / (np.sqrt(3) * n_faces))
    perimeter = _perimeter(make(n=4096))
    least = 16 if name != "star" else 20
    outline = make(n=max(least, round(perimeter / h)))
    max_area = area / (_FILL * n_faces)
    mesh = mesh_from_outline(outline, max_area=max_area)
    for _ in range(2):
        ratio = len(mesh.faces) / n_faces
        if abs(ratio - 1) < 0.02:
            break
        max_area *= ratio
        mesh = mesh_from_outline(outline, max_area=max_area)
    return mesh
