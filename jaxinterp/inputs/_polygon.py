"""Simple polygons in the plane: centroid, perimeter, point-in-polygon, and the test that a set of
rings (an outline and its holes) is simple, with the first pair of edges that touch or cross.

NumPy, for the inputs (outlines, Cauchy cages); the signed area is
`jaxinterp.geometry._topology.polygon_area`, shared with the boundary loops of a mesh.
"""

from collections.abc import Sequence

import numpy as np
from jaxtyping import ArrayLike, Float

__all__ = [
    "as_polygon",
    "first_crossing",
    "interior_point",
    "perimeter",
    "points_in_polygon",
    "polygon_centroid",
    "ring_offsets",
]

_CHUNK_PAIRS = 2**18  # edge pairs tested at once by `first_crossing`


def polygon_centroid(P: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "2"]:
    """Area centroid of a simple polygon, `c = 1/(6A) sum (p_i + p_{i+1}) (p_i x p_{i+1})`."""
    Q = np.roll(P, -1, axis=0)
    cross = P[:, 0] * Q[:, 1] - Q[:, 0] * P[:, 1]
    area = 0.5 * np.sum(cross)
    return np.sum((P + Q) * cross[:, None], axis=0) / (6.0 * area)


def perimeter(P: Float[np.ndarray, "n 2"]) -> float:
    return float(np.sum(np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)))


def points_in_polygon(points: Float[np.ndarray, "m 2"], P: Float[np.ndarray, "n 2"]) -> np.ndarray:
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


def _orientation(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """`(b - a) x (c - a)`: positive when `a, b, c` turn counter-clockwise."""
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def first_crossing(rings: Sequence[np.ndarray]) -> tuple[int, int, int, int] | None:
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
            for r, off in zip(rings, ring_offsets(rings), strict=True)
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
        s1 = _sign(_orientation(p3, p4, p1), tol_j)
        s2 = _sign(_orientation(p3, p4, p2), tol_j)
        s3 = _sign(_orientation(p1, p2, p3), tol_i)
        s4 = _sign(_orientation(p1, p2, p4), tol_i)
        # With overlapping boxes, collinear edges overlap; otherwise the straddle tests decide.
        hit = (s1 * s2 <= 0) & (s3 * s4 <= 0)
        if np.any(hit):
            k = int(np.flatnonzero(hit)[0])
            e, f = int(i[k]), int(j[k])
            return int(ring_id[e]), int(local[e]), int(ring_id[f]), int(local[f])
    return None


def _sign(x: np.ndarray, tol: np.ndarray) -> np.ndarray:
    return np.where(x > tol, 1, np.where(x < -tol, -1, 0))


def ring_offsets(rings: Sequence[np.ndarray]) -> list[int]:
    return [0, *np.cumsum([len(r) for r in rings])[:-1].tolist()]


def as_polygon(polygon: ArrayLike, name: str) -> Float[np.ndarray, "n 2"]:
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


def interior_point(P: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "2"]:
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
