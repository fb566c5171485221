r"""The injective flattening of a disk-topology surface, `jaxinterp.flatten`'s fallback where LSCM
folds: Tutte's embedding on a circle, then projected Newton (`_descent`) on the symmetric
Dirichlet energy of the map from the 3D triangles, with a barrier that keeps the boundary polygon
from crossing itself (NumPy/SciPy).

Every iterate is flip-free (the line search of `descend`) and its boundary is a simple polygon
(the barrier, and the line search's `feasible` test), so the result is an embedding.
"""

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from ..geometry._mesh import signed_areas
from ..geometry._messages import show
from ._descent import DistortionEnergy, descend

__all__ = [
    "BOUNDARY_EPS",
    "INJECTIVE_MAX_ITER",
    "INJECTIVE_RTOL",
    "BoundaryBarrier",
    "injective_flatten",
]


def _box_pairs(lo: np.ndarray, hi: np.ndarray, chunk: int = 1 << 22):
    """Yields `(i, j)` index arrays, in chunks, of every unordered pair of the axis-aligned boxes
    `[lo, hi]` `(B, 2)` that overlap (a sweep over the x extents, then the y test)."""
    m = len(lo)
    order = np.argsort(lo[:, 0], kind="stable")
    end = np.searchsorted(lo[order, 0], hi[order, 0], side="right")
    count = np.maximum(end - np.arange(m) - 1, 0)
    cum = np.cumsum(count)
    start = 0
    while start < m:
        base = int(cum[start - 1]) if start else 0
        stop = max(int(np.searchsorted(cum, base + chunk, side="right")), start + 1)
        c = count[start:stop]
        p = np.repeat(np.arange(start, stop), c)
        offset = np.arange(p.size) - np.repeat(np.cumsum(c) - c, c)
        i, j = order[p], order[p + 1 + offset]
        keep = (lo[i, 1] <= hi[j, 1]) & (lo[j, 1] <= hi[i, 1])
        yield i[keep], j[keep]
        start = stop


def _cross2(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _boundary_crossings(X: np.ndarray, loop: np.ndarray) -> int:
    """The number of pairs of non-adjacent segments of the closed polygon `X[loop]` that cross."""
    m = len(loop)
    a, b = X[loop], X[np.roll(loop, -1)]
    total = 0
    for i, j in _box_pairs(np.minimum(a, b), np.maximum(a, b)):
        gap = np.abs(i - j)
        keep = (gap != 1) & (gap != m - 1)
        i, j = i[keep], j[keep]
        o1 = _cross2(b[i] - a[i], a[j] - a[i]) * _cross2(b[i] - a[i], b[j] - a[i])
        o2 = _cross2(b[j] - a[j], a[i] - a[j]) * _cross2(b[j] - a[j], b[i] - a[j])
        total += int(np.sum((o1 < 0) & (o2 < 0)))
    return total


class BoundaryBarrier:
    r"""A distortion energy plus a barrier that keeps the boundary polygon away from itself
    (the idea of Smith & Schaefer 2015): for every boundary vertex `p` and boundary segment `s`
    not within two edges of it along the loop, at distance `d < eps`,

        weight * (eps / d - 1)^2

    (C^1, zero from `d = eps` on, infinite at contact). Its Hessian is the Gauss-Newton one
    (positive semi-definite: the curvature of `d` is dropped)."""

    def __init__(self, energy: DistortionEnergy, loop: np.ndarray, eps: float, weight: float):
        self.inner, self.loop, self.eps, self.weight = energy, np.asarray(loop), eps, weight
        self.F, self.n, self.total_area = energy.F, energy.n, energy.total_area
        self.arap, self.sd = energy.arap, energy.sd

    def _pairs(self, X: np.ndarray):
        loop, m, eps = self.loop, len(self.loop), self.eps
        a, b = X[loop], X[np.roll(loop, -1)]
        # boxes: the m vertices (points), then the m segments grown by eps
        lo = np.concatenate([a, np.minimum(a, b) - eps])
        hi = np.concatenate([a, np.maximum(a, b) + eps])
        found = []
        for i, j in _box_pairs(lo, hi):
            point = np.where(i < m, i, j)
            seg = np.where(i < m, j, i) - m
            keep = (i < m) != (j < m)
            gap = (seg - point) % m  # segment seg runs loop[seg] -> loop[seg + 1]
            keep &= (gap != 0) & (gap != m - 1) & (gap != 1) & (gap != m - 2)
            found.append(np.stack([point[keep], seg[keep]], axis=1))
        pairs = np.concatenate(found) if found else np.zeros((0, 2), dtype=np.int64)
        p, s = pairs[:, 0], pairs[:, 1]
        P, A, B = X[loop[p]], a[s], b[s]
        AB = B - A
        t = np.clip(
            np.sum((P - A) * AB, axis=1) / np.maximum(np.sum(AB * AB, axis=1), 1e-300), 0, 1
        )
        r = P - (A + t[:, None] * AB)
        d = np.linalg.norm(r, axis=1)
        near = d < eps
        return p[near], s[near], t[near], r[near], d[near]

    def value(self, X: np.ndarray):
        E, svd = self.inner.value(X)
        pairs = self._pairs(X)
        d = pairs[4]
        if np.any(d <= 0):
            return np.inf, (svd, pairs)
        return E + float(self.weight * np.sum((self.eps / d - 1) ** 2)), (svd, pairs)

    def _dofs(self, pairs):
        p, s = pairs[0], pairs[1]
        m = len(self.loop)
        verts = np.stack([self.loop[p], self.loop[s], self.loop[(s + 1) % m]], axis=1)
        t, r, d = pairs[2], pairs[3], pairs[4]
        u = r / d[:, None]
        # grad d with respect to (p, a, b): (u, -(1 - t) u, -t u), t clamped (envelope theorem)
        coef = np.stack([np.ones_like(t), -(1 - t), -t], axis=1)
        grad_d = coef[:, :, None] * u[:, None, :]  # (k, 3, 2)
        return verts, grad_d, d

    def gradient(self, cache) -> np.ndarray:
        svd, pairs = cache
        G = self.inner.gradient(svd)
        if len(pairs[0]):
            verts, grad_d, d = self._dofs(pairs)
            eps, w = self.eps, self.weight
            dB = 2 * w * (eps / d - 1) * (-eps / d**2)
            contrib = dB[:, None, None] * grad_d
            for c in range(2):
                G[:, c] += np.bincount(verts.ravel(), contrib[..., c].ravel(), minlength=self.n)
        return G

    def hessian(self, cache, regularization: float = 0.0) -> scipy.sparse.csr_matrix:
        svd, pairs = cache
        H = self.inner.hessian(svd, regularization)
        if not len(pairs[0]):
            return H
        verts, grad_d, d = self._dofs(pairs)
        eps, w = self.eps, self.weight
        d2B = 2 * w * ((eps / d**2) ** 2 + (eps / d - 1) * 2 * eps / d**3)
        v = grad_d.reshape(len(d), 6)
        block = d2B[:, None, None] * v[:, :, None] * v[:, None, :]
        dof = (2 * verts[:, :, None] + np.arange(2)).reshape(len(d), 6)
        rows = np.repeat(dof[:, :, None], 6, axis=2).ravel()
        cols = np.repeat(dof[:, None, :], 6, axis=1).ravel()
        extra = scipy.sparse.coo_matrix((block.ravel(), (rows, cols)), shape=H.shape)
        return (H + extra).tocsr()


def _isometric_soup_np(X: np.ndarray) -> np.ndarray:
    """NumPy `isometric_soup`."""
    e1, e2 = X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]
    l1 = np.linalg.norm(e1, axis=-1)
    P = np.zeros(X.shape[:1] + (3, 2))
    P[:, 1, 0] = l1
    P[:, 2, 0] = np.sum(e1 * e2, axis=-1) / l1
    P[:, 2, 1] = np.linalg.norm(np.cross(e1, e2), axis=-1) / l1
    return P


def _tutte_circle(V: np.ndarray, F: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Tutte's embedding with mean-value weights (Floater 2003, from the 3D angles): the boundary
    loop on a circle of the same perimeter, by 3D arc length, each interior vertex the weighted
    average of its neighbours. The weights are positive, so the map is an embedding."""
    n = V.shape[0]
    seg = np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1)
    theta = 2 * np.pi * np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
    radius = seg.sum() / (2 * np.pi)
    X = np.zeros((n, 2))
    X[loop] = radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    interior = np.ones(n, dtype=bool)
    interior[loop] = False
    free = np.flatnonzero(interior)
    if free.size == 0:
        return X
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, m = F[:, k], F[:, (k + 1) % 3], F[:, (k + 2) % 3]
        u, v = V[j] - V[i], V[m] - V[i]
        lu, lv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
        angle = np.arccos(np.clip(np.sum(u * v, axis=1) / (lu * lv), -1.0, 1.0))
        t = np.tan(angle / 2)
        rows += [i, i]
        cols += [j, m]
        vals += [t / lu, t / lv]
    W = scipy.sparse.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()
    L = (scipy.sparse.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    L_f = L[free]
    lu = scipy.sparse.linalg.splu(L_f[:, free].tocsc())
    X[free] = lu.solve(np.ascontiguousarray(-(L_f[:, loop] @ X[loop])))
    return X


#: Iteration cap and stopping tolerance (Newton decrement / energy) of the injective flattening.
INJECTIVE_MAX_ITER = 500
INJECTIVE_RTOL = 1e-9
#: The reach of the boundary barrier, in median 3D boundary edge lengths.
BOUNDARY_EPS = 0.25


def injective_flatten(V: np.ndarray, F: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Tutte's embedding on a circle, then projected Newton on the symmetric Dirichlet energy of
    the map from the 3D triangles with a free boundary, every step flip-free and keeping the
    boundary polygon simple. Raises `ValueError` if the start is not flip-free (round-off)."""
    n = V.shape[0]
    X = _tutte_circle(V, F, loop)
    P = _isometric_soup_np(V[F])
    area = signed_areas(X, F)
    if np.sum(area) < 0:  # the loop ran clockwise: mirror
        X[:, 1] = -X[:, 1]
        area = -area
    bad = np.flatnonzero(area <= 0)
    if bad.size:
        raise ValueError(
            f"flatten: the Tutte embedding that starts the injective method has {bad.size} "
            f"collapsed faces (round-off on near-degenerate faces): faces {show(bad)}"
        )
    distortion = DistortionEnergy(P, F, n, arap=0.0, sd=1.0)
    # the boundary barrier: active within a quarter of the median 3D boundary edge, weighted
    # like one average face's distortion
    lengths = np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1)
    eps = BOUNDARY_EPS * float(np.median(lengths))
    energy = BoundaryBarrier(distortion, loop, eps=eps, weight=distortion.total_area / len(F))
    pin = int(loop[0])  # the translation
    fixed = np.array([2 * pin, 2 * pin + 1])
    free = np.setdiff1d(np.arange(2 * n), fixed)
    result = descend(
        energy,
        X,
        free,
        fixed,
        max_iter=INJECTIVE_MAX_ITER,
        rtol=INJECTIVE_RTOL,
        feasible=lambda Y: _boundary_crossings(Y, loop) == 0,
    )
    return result.X
