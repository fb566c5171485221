"""Built-in outlines generated in code: a star, a smooth blob and a gingerbread figure, each a
simple counter-clockwise polygon of area `pi` centred at the origin (the test and demo shapes).
"""

from collections.abc import Callable

import numpy as np
from jaxtyping import Float

from ..geometry._topology import polygon_area
from ._polygon import polygon_centroid

__all__ = ["OUTLINES", "blob_outline", "figure_outline", "star_outline"]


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
    if polygon_area(P) < 0:
        P = P[::-1]
    P = P - polygon_centroid(P)
    P = P * np.sqrt(np.pi / polygon_area(P))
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


OUTLINES: dict[str, Callable[..., np.ndarray]] = {
    "figure": figure_outline,
    "star": star_outline,
    "blob": blob_outline,
}
