r"""Cauchy coordinates and the conformal cage deformation they give (Weber, Ben-Chen and Gotsman
2009, "Complex Barycentric Coordinates with Applications to Planar Shape Deformation", Sec. 3).

The paper (Sec. 7) makes its conformal targets with Cauchy coordinates. NumPy: this makes inputs,
it is not on the differentiable path.
"""

import numpy as np
from jaxtyping import ArrayLike, Complex, Float, Int

from ..geometry._messages import show

__all__ = ["cage_around", "cauchy", "cauchy_coordinates"]

#: A point closer than this times the cage's diameter to one of its edges counts as on the cage.
_ON_CAGE_RTOL = 1e-12


def _check_cage(cage: ArrayLike, name: str) -> Float[np.ndarray, "n 2"]:
    """A simple polygon `(n, 2)`, `n >= 3`, finite, no repeated points, not self-intersecting."""
    from ..geometry._topology import polygon_area
    from ..inputs._polygon import first_crossing

    C = np.asarray(cage, dtype=np.float64)
    if C.ndim != 2 or C.shape[1] != 2:
        raise ValueError(f"`{name}` must have shape (n, 2), got {C.shape}")
    if len(C) < 3:
        raise ValueError(f"`{name}` needs at least 3 vertices, got {len(C)}")
    if not np.all(np.isfinite(C)):
        raise ValueError(f"`{name}` has non-finite coordinates")
    lengths = np.linalg.norm(np.roll(C, -1, axis=0) - C, axis=1)
    if np.any(lengths == 0):
        k = int(np.flatnonzero(lengths == 0)[0])
        raise ValueError(f"`{name}` repeats a vertex: vertices {k} and {(k + 1) % len(C)} coincide")
    crossing = first_crossing([C])
    if crossing is not None:
        _, a, _, b = crossing
        raise ValueError(f"`{name}` is not a simple polygon: its edges {a} and {b} touch or cross")
    if polygon_area(C) == 0:
        raise ValueError(f"`{name}` has zero area")
    return C


def _log_ratios(w: np.ndarray, z: np.ndarray) -> np.ndarray:
    """`L[k, j] = Log((w_{j+1} - z_k) / (w_j - z_k))`, principal branch, shape `(m, n)`.

    Its imaginary part is the angle that edge `j` subtends at `z_k`, in `(-pi, pi)` for `z_k` off
    the edge, which is exactly `Im int_{edge j} dw / (w - z)`: the principal logarithm of the
    ratio, not `Log(w_{j+1} - z) - Log(w_j - z)`, is the right branch on every edge.
    """
    B = w[None, :] - z[:, None]
    return np.log(np.roll(B, -1, axis=1) / B)


def _distance_to_polygon(C: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Distance from each point of `X (m, 2)` to the closed polygon `C (n, 2)`, shape `(m,)`."""
    a = C[None, :, :]
    d = (np.roll(C, -1, axis=0) - C)[None, :, :]
    t = np.sum((X[:, None, :] - a) * d, axis=-1) / np.sum(d * d, axis=-1)
    t = np.clip(t, 0.0, 1.0)
    return np.min(np.linalg.norm(X[:, None, :] - (a + t[..., None] * d), axis=-1), axis=1)


def cauchy_coordinates(
    cage: Float[ArrayLike, "n 2"], points: Float[ArrayLike, "m 2"]
) -> Complex[np.ndarray, "m n"]:
    r"""The Cauchy coordinates of points inside a polygonal cage (Weber et al. 2009, Eq. 12-14).

    For a counter-clockwise simple polygon with vertices `w_j` (complex numbers, indices cyclic)
    and `z` strictly inside it, with `B_j = w_j - z` and `A_j = w_j - w_{j-1}`,

        C_j(z) = 1/(2 pi i) [ B_{j+1}/A_{j+1} Log(B_{j+1}/B_j) - B_{j-1}/A_j Log(B_j/B_{j-1}) ].

    This is Cauchy's integral formula `f(z) = 1/(2 pi i) oint f(w)/(w - z) dw` applied to the
    function that is linear on each edge between its values `f_j` at the vertices: the edge
    `[w_j, w_{j+1}]` contributes `int (w_{j+1} - w)/A_{j+1} dw/(w - z) = B_{j+1}/A_{j+1}
    Log(B_{j+1}/B_j) - 1` to `f_j`, and the edge `[w_{j-1}, w_j]` contributes `int (w -
    w_{j-1})/A_j dw/(w - z) = 1 - B_{j-1}/A_j Log(B_j/B_{j-1})`. Each `Log` of a ratio is the
    principal one: its imaginary part is the angle the edge subtends at `z`, in `(-pi, pi)`. So
    `f(z) = sum_j C_j(z) f_j` is holomorphic in `z` inside the cage, and it reproduces every
    holomorphic function whose boundary values are linear on the edges, i.e. every `a z + b`:

        sum_j C_j(z) = 1,    sum_j C_j(z) w_j = z.

    **Arguments:**

    - `cage`: the polygon's vertices, shape `(n, 2)`, `n >= 3`, simple. Counter-clockwise; a
      clockwise cage is accepted (the coordinates are computed on the reversed polygon and given
      back in the order of `cage`).
    - `points`: shape `(m, 2)`, strictly inside the cage.

    **Returns:** `C[k, j] = C_j(z_k)`, shape `(m, n)`, complex128.

    **Raises:** `ValueError` for a bad cage (fewer than 3 vertices, non-finite, repeated vertices,
    self-intersecting, zero area), or when points are outside the cage or on it (within
    `1e-12` times its diameter), with their count and first indices.
    """
    from ..geometry._topology import polygon_area

    C = _check_cage(cage, "cage")
    X = np.asarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 2:
        raise ValueError(f"`points` must have shape (m, 2), got {X.shape}")
    if not np.all(np.isfinite(X)):
        bad = np.flatnonzero(~np.all(np.isfinite(X), axis=1))
        raise ValueError(f"`points` has non-finite coordinates at points {show(bad)}")
    reverse = polygon_area(C) < 0
    if reverse:
        C = C[::-1]

    diameter = float(np.linalg.norm(np.ptp(C, axis=0)))
    on = _distance_to_polygon(C, X) <= _ON_CAGE_RTOL * diameter
    if np.any(on):
        bad = np.flatnonzero(on)
        raise ValueError(
            f"{bad.size} point(s) lie on the cage (Cauchy coordinates are singular there): "
            f"points {show(bad)}"
        )

    w = C[:, 0] + 1j * C[:, 1]
    z = X[:, 0] + 1j * X[:, 1]
    L = _log_ratios(w, z)  # (m, n): edge j = [w_j, w_{j+1}]
    winding = np.sum(L.imag, axis=1) / (2 * np.pi)  # 1 inside, 0 outside
    outside = winding < 0.5
    if np.any(outside):
        bad = np.flatnonzero(outside)
        raise ValueError(
            f"{bad.size} point(s) lie outside the cage (Cauchy coordinates are for points "
            f"strictly inside): points {show(bad)}"
        )

    B = w[None, :] - z[:, None]
    D = np.roll(w, -1) - w  # D_j = w_{j+1} - w_j = A_{j+1}
    coords = (
        np.roll(B, -1, axis=1) / D[None, :] * L
        - np.roll(B, 1, axis=1) / np.roll(D, 1)[None, :] * np.roll(L, 1, axis=1)
    ) / (2j * np.pi)
    if reverse:
        coords = coords[:, ::-1]
    return coords


def cauchy(
    V: Float[ArrayLike, "V 2"],
    cage: Float[ArrayLike, "n 2"],
    new_cage: Float[ArrayLike, "n 2"],
    F: Int[ArrayLike, "F 3"] | None = None,
) -> Float[np.ndarray, "V 2"]:
    r"""The conformal cage deformation `f(z) = sum_j C_j(z) w'_j` (Weber et al. 2009, Sec. 3).

    `C_j` are the Cauchy coordinates of `cage` (`cauchy_coordinates`) and `w'_j` the vertices of
    `new_cage`. `f` is holomorphic inside the cage, hence conformal wherever `f' != 0`: its
    Jacobian is a similarity at every point, so a fine mesh is mapped with per-face conformal
    distortion `K` close to 1. It reproduces `a z + b` exactly when the cage moves by `z -> a z + b`
    (the identity when it does not move), but not a general affine map, which is not holomorphic.

    **Arguments:**

    - `V`: points to deform, shape `(V, 2)`, strictly inside `cage`.
    - `cage`: shape `(n, 2)`, a simple polygon, counter-clockwise or clockwise.
    - `new_cage`: the moved cage, shape `(n, 2)`, vertex `j` the image of `cage[j]`.
    - `F`: optional faces `(F, 3)`; when given, every face must keep the sign of its signed area
      (a face counter-clockwise in `V` must be counter-clockwise in the result, and non-degenerate).

    **Returns:** the deformed points, shape `(V, 2)`, float64.

    **Raises:** `ValueError` for a bad cage, mismatched shapes, points outside or on the cage, or
    (when `F` is given) faces flipped or collapsed by the deformation, with count and first indices.
    """
    W = np.asarray(new_cage, dtype=np.float64)
    C = np.asarray(cage, dtype=np.float64)
    if W.shape != C.shape:
        raise ValueError(f"`new_cage` must have the shape of `cage` {C.shape}, got {W.shape}")
    if not np.all(np.isfinite(W)):
        raise ValueError("`new_cage` has non-finite coordinates")
    X = np.asarray(V, dtype=np.float64)
    coords = cauchy_coordinates(C, X)
    fz = coords @ (W[:, 0] + 1j * W[:, 1])
    U = np.stack([fz.real, fz.imag], axis=1)
    if F is not None:
        from ..geometry._mesh import signed_areas

        F = np.asarray(F)
        if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
            raise ValueError(f"`F` must be an (F, 3) integer array, got {F.dtype} {F.shape}")
        if F.size and (F.min() < 0 or F.max() >= len(X)):
            raise ValueError(f"`F` has vertex indices out of range [0, {len(X)})")
        before = signed_areas(X, F)
        after = signed_areas(U, F)
        bad = np.flatnonzero(np.sign(before) * after <= 0)
        if bad.size:
            raise ValueError(
                f"cauchy: the deformation flips or collapses {bad.size} face(s) (signed area "
                f"changes sign or becomes 0): faces {show(bad)}; move the cage less"
            )
    return U


def cage_around(
    V: Float[ArrayLike, "V 2"], n: int = 16, margin: float = 0.1
) -> Float[np.ndarray, "n 2"]:
    r"""A regular `n`-gon, counter-clockwise, enclosing the points `V` with a margin.

    Centred at the centre `c` of the bounding box of `V`; with `R = max_i |V_i - c|`, its
    circumradius is `R (1 + margin) / cos(pi / n)`, so its inscribed circle has radius
    `R (1 + margin)`: every point is at least `margin R` inside. Vertex 0 is at angle 0.

    **Arguments:**

    - `V`: points, shape `(V, 2)`.
    - `n`: number of cage vertices, `>= 3`.
    - `margin`: relative clearance, `> 0`.

    **Returns:** the cage, shape `(n, 2)`, float64.
    """
    X = np.asarray(V, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 2 or len(X) == 0:
        raise ValueError(f"`V` must have shape (V, 2) with V >= 1, got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("`V` has non-finite coordinates")
    if int(n) != n or n < 3:
        raise ValueError(f"`n` must be an integer >= 3, got {n}")
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"`margin` must be positive, got {margin}")
    n = int(n)
    c = 0.5 * (X.min(axis=0) + X.max(axis=0))
    R = float(np.max(np.linalg.norm(X - c, axis=1)))
    if R == 0:
        R = 1.0
    rho = R * (1 + margin) / np.cos(np.pi / n)
    theta = 2 * np.pi * np.arange(n) / n
    return c + rho * np.stack([np.cos(theta), np.sin(theta)], axis=1)
