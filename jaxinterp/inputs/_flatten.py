r"""Flattening a disk-topology 3D surface into a planar mesh with the package's own LSCM.

The paper's inputs are planar meshes; 3D surfaces (a camel's body, a cow's head) become planar
inputs by a conformal flattening. `flatten` does it with the same machinery the interpolation
uses (Sec. 6.1.1-6.1.2), which is the paper's observation in reverse: a 3D triangle mesh *is* a
triangle soup once each face is laid flat on its own.

1. Each 3D triangle `(a, b, c)` is laid isometrically in its own 2D frame,
   `p_0 = (0, 0)`, `p_1 = (|b - a|, 0)`, `p_2 = (e_2 . e_1 / |e_1|, |e_1 x e_2| / |e_1|)` with
   `e_1 = b - a`, `e_2 = c - a`: counter-clockwise, with the face's edge lengths and angles.
2. The cotangents of these triangles give the corner Laplacian `Delta_cor` (for a 3D mesh it is
   the usual cotan Laplace-Beltrami operator of the surface).
3. LSCM (`jaxinterp._lscm.lscm`, conjugate gradients) with two far-apart boundary vertices
   pinned (the connectivity's `pins`, half the boundary loop apart) at their 3D distance.
4. The result is scaled so that its area equals the surface's area and centred at the origin.

Steps 1-4 are one `jit`-compiled JAX computation, run on the CPU in float64 whatever the global
settings. The topology is checked first (a single connected manifold disk: one boundary loop,
Euler characteristic 1), nothing is removed or repaired silently, and the result is checked for
flipped faces.

LSCM is not injective (it folds the feet of `camel_b`). Where it folds, `flatten` falls back (with
a warning) to an injective method: Tutte's embedding on a circle, then projected Newton on the
symmetric Dirichlet energy with a flip-preventing line search and a boundary barrier (NumPy/SciPy).
Its machinery (`_DistortionEnergy`, `_descend`, `_max_step`) also serves the flip-free fallback of
`jaxinterp.deform.arap`.
"""

import contextlib
import dataclasses
import os
import warnings
from collections.abc import Iterator

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import Array, ArrayLike, Float, Int

from ..geometry._connectivity import Connectivity, connectivity
from ..geometry._laplacian import cotangents, edge_laplacian
from ..geometry._mesh import (
    DEGENERATE_RTOL,
    Mesh,
    _check_faces,
    _show,
    mesh_topology,
    validate_faces,
)
from ..geometry._soup import triangle_areas
from ..realize._align import area_centroid, normalize_area
from ..realize._lscm import lscm
from ..solve._linear_solve import CG

__all__ = ["flatten", "flatten_file", "float64_cpu", "isometric_soup"]

#: The default options of the LSCM solve: a tight tolerance (the flattening of a planar mesh is
#: then that mesh up to a similarity to ~1e-10) and room for the O(sqrt(n)) CG iterations.
FLATTEN_CG = CG(rtol=1e-12, max_steps=50_000)


@contextlib.contextmanager
def float64_cpu(cpu: bool = True) -> Iterator[None]:
    """Float64 JAX (and the CPU device when `cpu`) for the enclosed computation, whatever the
    global settings: for the input generators, which are not part of the user's computation."""
    enable = getattr(jax, "enable_x64", None)
    if enable is None:  # older JAX
        from jax import experimental

        enable = experimental.enable_x64  # type: ignore[attr-defined]
    with contextlib.ExitStack() as stack:
        stack.enter_context(enable(True))
        if cpu:
            stack.enter_context(jax.default_device(jax.devices("cpu")[0]))
        yield


def isometric_soup(X: Float[Array, "F 3 3"]) -> Float[Array, "F 3 2"]:
    """Lays each 3D triangle `X[f] = (a, b, c)` flat in its own frame, counter-clockwise.

    `p_0 = 0`, `p_1 = (|e_1|, 0)`, `p_2 = (e_2 . e_1, |e_1 x e_2|) / |e_1|`, with `e_1 = b - a`,
    `e_2 = c - a`: the edge lengths (hence the angles and the area) of the face are kept.
    """
    e1 = X[:, 1] - X[:, 0]
    e2 = X[:, 2] - X[:, 0]
    l1 = jnp.linalg.norm(e1, axis=-1)
    x2 = jnp.sum(e1 * e2, axis=-1) / l1
    y2 = jnp.linalg.norm(jnp.cross(e1, e2), axis=-1) / l1
    zero = jnp.zeros_like(l1)
    p0 = jnp.stack([zero, zero], axis=-1)
    p1 = jnp.stack([l1, zero], axis=-1)
    p2 = jnp.stack([x2, y2], axis=-1)
    return jnp.stack([p0, p1, p2], axis=1)


@eqx.filter_jit
def _flatten(V3: Float[Array, "V 3"], conn: Connectivity, options: CG):
    P = isometric_soup(V3[conn.F])
    L = edge_laplacian(cotangents(P), conn.face_edges, conn.edges, conn.n_vertices)
    a, b = conn.pins[0], conn.pins[1]
    d = jnp.linalg.norm(V3[b] - V3[a])
    pin_positions = jnp.stack([jnp.zeros(2, V3.dtype), jnp.stack([d, jnp.zeros((), V3.dtype)])])
    X, stats = lscm(L, conn, conn.pins, pin_positions, solver=options)
    area = jnp.sum(triangle_areas(P))
    X = normalize_area(X, conn.F, area)
    X = X - area_centroid(X, conn.F)
    return X, area, stats


# --------------------------------------------------------------------------------------------------
# The injective machinery: a distortion energy of the singular values, projected Newton with the
# flip-preventing line search. NumPy/SciPy (input generation); shared with `deform.arap`.


def _reference_gradients(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The gradients `(F, 3, 2)` of the three barycentric (hat) functions of each rest triangle
    `P[f]` (counter-clockwise, `(F, 3, 2)`) and the areas `(F,)`: the Jacobian of a map sending
    corner `k` to `x_k` is `J = sum_k x_k g_k^T`."""
    opposite = np.roll(P, -2, axis=1) - np.roll(P, -1, axis=1)  # corner k: p_{k+2} - p_{k+1}
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    g = np.stack([-opposite[..., 1], opposite[..., 0]], axis=-1) / (2 * area[:, None, None])
    return g, area


def _rotations(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def _signed_svd(J: np.ndarray):
    """Closed-form signed SVD of 2x2 matrices `J = U diag(s1, s2) V^T`: `U`, `V` rotations,
    `s1 >= |s2|`, `s2 < 0` exactly where `det J < 0`. Returns `(s1, s2, U, V)`."""
    a, b, c, d = J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1]
    e, f, g, h = (a + d) / 2, (a - d) / 2, (c + b) / 2, (c - b) / 2
    q, r = np.hypot(e, h), np.hypot(f, g)
    a1, a2 = np.arctan2(g, f), np.arctan2(h, e)
    s1 = q + r
    with np.errstate(divide="ignore", invalid="ignore"):
        s2 = np.where(s1 > 0, (a * d - b * c) / s1, 0.0)  # det J / s1: no cancellation in q - r
    return s1, s2, _rotations((a2 + a1) / 2), _rotations((a1 - a2) / 2)


class _DistortionEnergy:
    r"""`E(X) = sum_f A_f sum_{i=1,2} D(s_{f,i})`, the singular values `s` of the Jacobian of the
    map from the rest triangles `P` to `X`, with

        D(s) = arap (s - 1)^2 + sd (s^2 + s^-2 - 2)   (+inf where a face is flipped or collapsed):

    `arap = 1, sd = 0` is ARAP (Liu et al. 2008), `arap = 0, sd = 1` the symmetric Dirichlet
    energy (Smith & Schaefer 2015), shifted so that an isometry has `E = 0`; any `sd > 0` makes it
    a barrier (infinite where a face collapses). Degrees of freedom are interleaved: vertex `v`'s
    `x, y` are `2 v, 2 v + 1`. The Hessian is projected per face onto the positive semi-definite
    matrices by the analytic eigensystem of the four modes (two scalings, twist and flip; Smith,
    De Goes & Kim 2019): only the twist eigenvalue can be negative, and it is clamped to 0."""

    def __init__(self, P: np.ndarray, F: np.ndarray, n: int, arap: float, sd: float):
        self.F, self.n, self.arap, self.sd = F, n, float(arap), float(sd)
        self.g, self.area = _reference_gradients(P)
        self.total_area = float(self.area.sum())
        dof = (2 * F[:, :, None] + np.arange(2)).reshape(len(F), 6)  # (k, i) -> 2 F[f, k] + i
        rows = np.repeat(dof[:, :, None], 6, axis=2).ravel()
        cols = np.repeat(dof[:, None, :], 6, axis=1).ravel()
        # the sorted unique keys row * 2n + col are the CSR pattern of the Hessian
        key, self._slot = np.unique(rows.astype(np.int64) * (2 * n) + cols, return_inverse=True)
        self._indices = (key % (2 * n)).astype(np.int32)
        self._indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(key // (2 * n), minlength=2 * n))]
        )
        # the rest cotan stiffness kron(L_f, I_2), for the regularization
        Lf = self.area[:, None, None] * (self.g @ np.swapaxes(self.g, 1, 2))
        self._stiffness = (Lf[:, :, None, :, None] * np.eye(2)[None, None, :, None, :]).reshape(
            len(F), 6, 6
        )

    def _D(self, s):
        return self.arap * (s - 1) ** 2 + self.sd * (s * s + 1 / (s * s) - 2)

    def jacobians(self, X: np.ndarray) -> np.ndarray:
        return np.swapaxes(X[self.F], 1, 2) @ self.g

    def value(self, X: np.ndarray):
        """`(E, svd)`: the energy (`inf` if a face is flipped or collapsed) and the SVD cache."""
        svd = _signed_svd(self.jacobians(X))
        s1, s2 = svd[0], svd[1]
        if not np.all(s2 > 0):
            return np.inf, svd
        return float(np.sum(self.area * (self._D(s1) + self._D(s2)))), svd

    def gradient(self, svd) -> np.ndarray:
        s1, s2, U, V = svd
        a, b = self.arap, self.sd
        d1 = lambda s: 2 * a * (s - 1) + b * (2 * s - 2 / s**3)
        dJ = (U * np.stack([d1(s1), d1(s2)], 1)[:, None, :]) @ np.swapaxes(V, 1, 2)
        G = self.area[:, None, None] * (self.g @ np.swapaxes(dJ, 1, 2))  # (F, 3, 2)
        return np.stack(
            [np.bincount(self.F.ravel(), G[..., c].ravel(), minlength=self.n) for c in range(2)],
            axis=1,
        )

    def hessian(self, svd, regularization: float = 0.0) -> scipy.sparse.csr_matrix:
        """The projected Hessian `(2n, 2n)` (CSR) plus `regularization` times `kron(L, I_2)`."""
        s1, s2, U, V = svd
        a, b = self.arap, self.sd
        d2 = lambda s: 2 * a + b * (2 + 6 / s**4)
        twist = (2 * a * (s1 + s2 - 2) + 2 * b * (s1 + s2) - 2 * b * (s1**-3 + s2**-3)) / (s1 + s2)
        flip = 2 * a + 2 * b + 2 * b * (s1 * s1 + s1 * s2 + s2 * s2) / (s1 * s2) ** 3
        lam = np.stack([d2(s1), d2(s2), np.maximum(twist, 0.0), flip], axis=1)
        # the modes q_m = U M_m V^T applied to each g_k: with u_i, v_i the columns of U, V and
        # a_ik = v_i . g_k, q_1 g_k = a_1k u_1, q_2 g_k = a_2k u_2, and the twist and flip
        # (a_1k u_2 -+ a_2k u_1) / sqrt(2)
        a1 = self.g @ V[:, :, :1]  # (F, 3, 1)
        a2 = self.g @ V[:, :, 1:]
        u1, u2 = U[:, None, :, 0], U[:, None, :, 1]  # (F, 1, 2)
        r = np.sqrt(0.5)
        v = np.stack(
            [a1 * u1, a2 * u2, r * (a1 * u2 - a2 * u1), r * (a1 * u2 + a2 * u1)], axis=1
        ).reshape(len(self.F), 4, 6)  # v[f, m, (k, i)] = (q_m g_k)_i
        H = np.swapaxes(v * (lam * self.area[:, None])[:, :, None], 1, 2) @ v
        if regularization:
            H = H + regularization * self._stiffness
        data = np.bincount(self._slot, H.ravel(), minlength=len(self._indices))
        shape = (2 * self.n, 2 * self.n)
        return scipy.sparse.csr_matrix((data, self._indices, self._indptr), shape=shape)


def _max_step(X: np.ndarray, D: np.ndarray, F: np.ndarray) -> tuple[float, int]:
    """The largest `t > 0` such that every face of `X + tau D` keeps a positive signed area for
    `tau` in `[0, t)` (`inf` when no face collapses along the ray), and the face that collapses
    first (`-1` for none): the smallest positive root of each face's area, a quadratic in `t`."""
    e1, e2 = X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]
    f1, f2 = D[F[:, 1]] - D[F[:, 0]], D[F[:, 2]] - D[F[:, 0]]
    cross = lambda u, v: u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    c = cross(e1, e2)  # twice the area, > 0
    b = cross(e1, f2) + cross(f1, e2)
    a = cross(f1, f2)
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.abs(a) <= 1e-14 * (np.abs(b) + np.abs(c))
        t_linear = np.where(b < 0, -c / b, np.inf)
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (b + np.where(b >= 0, sq, -sq))  # the stable pair of roots q / a, c / q
        r1, r2 = q / a, c / q
        r1 = np.where((disc >= 0) & (r1 > 0), r1, np.inf)
        r2 = np.where((disc >= 0) & (r2 > 0), r2, np.inf)
        t = np.where(linear, t_linear, np.minimum(r1, r2))
    t = np.where(np.isnan(t), np.inf, t)
    face = int(np.argmin(t))
    if not np.isfinite(t[face]):
        return np.inf, -1
    return float(t[face]), face


#: The flip-preventing line search's fraction of the largest feasible step (Smith & Schaefer 2015).
_STEP_FRACTION = 0.8
#: The Armijo constant of the backtracking line search.
_ARMIJO = 1e-4


def _factorize(H: scipy.sparse.csc_matrix):
    try:
        return scipy.sparse.linalg.splu(
            H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
    except RuntimeError:  # exactly singular without pivoting: let SuperLU pivot
        return scipy.sparse.linalg.splu(H)


@dataclasses.dataclass
class _Descent:
    """The state after `_descend`: the last iterate and the Newton system factored there."""

    X: np.ndarray
    energy: float
    svd: tuple
    lu: scipy.sparse.linalg.SuperLU  # the factor of H_ff at X
    H_fh: scipy.sparse.csc_matrix  # the free-fixed block of the Hessian at X
    iterations: int
    converged: bool


def _descend(
    energy: "_DistortionEnergy | _BoundaryBarrier",
    X: np.ndarray,
    free: np.ndarray,
    fixed: np.ndarray,
    *,
    max_iter: int,
    rtol: float,
    feasible=None,
    regularization: float = 1e-8,
) -> _Descent:
    """Projected Newton on `energy` over the degrees of freedom `free` (the `fixed` ones stay),
    from the flip-free `X`, with the flip-preventing line search: each step is at most
    `_STEP_FRACTION` of the largest step before a face collapses, then halved until the energy
    decreases enough (Armijo) and `feasible(X)` holds. Every iterate is flip-free. Stops when the
    Newton decrement `g^T H^{-1} g` is at most `rtol * E` (plus a round-off floor), when the line
    search stalls, or after `max_iter` steps; the returned factor is at the returned `X`."""
    E, svd = energy.value(X)
    floor = 1e-14 * energy.total_area
    it = 0
    while True:
        grad = energy.gradient(svd).ravel()
        H = energy.hessian(svd, regularization * (energy.arap + energy.sd))
        H_f = H[free]
        lu = _factorize(H_f[:, free].tocsc())
        H_fh = H_f[:, fixed].tocsc()
        d = np.zeros(grad.shape)
        d[free] = -lu.solve(grad[free])
        slope = float(grad @ d)
        if not np.isfinite(slope) or -slope <= rtol * E + floor:
            return _Descent(X, E, svd, lu, H_fh, it, True)
        if it >= max_iter:
            return _Descent(X, E, svd, lu, H_fh, it, False)
        D = d.reshape(X.shape)
        alpha = min(1.0, _STEP_FRACTION * _max_step(X, D, energy.F)[0])
        while alpha > 1e-12:
            Y = X + alpha * D
            E_Y, svd_Y = energy.value(Y)
            if E_Y <= E + _ARMIJO * alpha * slope and (feasible is None or feasible(Y)):
                break
            alpha *= 0.5
        else:  # the line search stalled: no decrease along the Newton direction
            return _Descent(X, E, svd, lu, H_fh, it, True)
        X, E, svd = Y, E_Y, svd_Y
        it += 1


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


class _BoundaryBarrier:
    r"""A distortion energy plus a barrier that keeps the boundary polygon away from itself
    (the idea of Smith & Schaefer 2015): for every boundary vertex `p` and boundary segment `s`
    not within two edges of it along the loop, at distance `d < eps`,

        weight * (eps / d - 1)^2

    (C^1, zero from `d = eps` on, infinite at contact). Its Hessian is the Gauss-Newton one
    (positive semi-definite: the curvature of `d` is dropped)."""

    def __init__(self, energy: _DistortionEnergy, loop: np.ndarray, eps: float, weight: float):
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


def _injective_flatten(V: np.ndarray, F: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """Tutte's embedding on a circle, then projected Newton on the symmetric Dirichlet energy of
    the map from the 3D triangles with a free boundary, every step flip-free and keeping the
    boundary polygon simple. Raises `ValueError` if the start is not flip-free (round-off)."""
    n = V.shape[0]
    X = _tutte_circle(V, F, loop)
    P = _isometric_soup_np(V[F])
    area = _signed(X, F)
    if np.sum(area) < 0:  # the loop ran clockwise: mirror
        X[:, 1] = -X[:, 1]
        area = -area
    bad = np.flatnonzero(area <= 0)
    if bad.size:
        raise ValueError(
            f"flatten: the Tutte embedding that starts the injective method has {bad.size} "
            f"collapsed faces (round-off on near-degenerate faces): faces {_show(bad)}"
        )
    distortion = _DistortionEnergy(P, F, n, arap=0.0, sd=1.0)
    # the boundary barrier: active within a quarter of the median 3D boundary edge, weighted
    # like one average face's distortion
    lengths = np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1)
    eps = BOUNDARY_EPS * float(np.median(lengths))
    energy = _BoundaryBarrier(distortion, loop, eps=eps, weight=distortion.total_area / len(F))
    pin = int(loop[0])  # the translation
    fixed = np.array([2 * pin, 2 * pin + 1])
    free = np.setdiff1d(np.arange(2 * n), fixed)
    result = _descend(
        energy,
        X,
        free,
        fixed,
        max_iter=INJECTIVE_MAX_ITER,
        rtol=INJECTIVE_RTOL,
        feasible=lambda Y: _boundary_crossings(Y, loop) == 0,
    )
    return result.X


def _signed(X: np.ndarray, F: np.ndarray) -> np.ndarray:
    e1, e2 = X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _check_vertices_3d(V: ArrayLike) -> np.ndarray:
    try:
        V = np.asarray(V)
    except Exception as e:
        raise ValueError(f"flatten: vertices could not be read as an array: {e}") from None
    if not (np.issubdtype(V.dtype, np.floating) or np.issubdtype(V.dtype, np.integer)):
        raise ValueError(f"flatten: vertices must be real numbers, got dtype {V.dtype}")
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise ValueError(
            f"flatten: vertices must have shape (n_vertices, 3) (or (n_vertices, 2)), got {V.shape}"
        )
    V = V.astype(np.float64)
    if V.shape[1] == 2:
        V = np.concatenate([V, np.zeros((len(V), 1))], axis=1)
    bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
    if bad.size:
        raise ValueError(f"flatten: {bad.size} vertices have NaN or Inf coordinates: {_show(bad)}")
    return V


def _check_disk(F: np.ndarray, n: int) -> None:
    """Refuses anything but a single connected, manifold, orientable disk."""
    # Closedness first, for a clearer message than "no boundary" of a planar mesh.
    a = F[:, [1, 2, 0]].reshape(-1)
    b = F[:, [2, 0, 1]].reshape(-1)
    key = np.minimum(a, b).astype(np.int64) * n + np.maximum(a, b)
    _, counts = np.unique(key, return_counts=True)
    if not np.any(counts == 1):
        raise ValueError(
            "flatten needs a disk-topology surface (one boundary loop), but this surface is "
            "closed (it has no boundary edge): cut it open first"
        )
    F = validate_faces(F, n, name="flatten")  # manifold, one component, consistent orientation
    topo = mesh_topology(F, n)
    loops = topo.boundary_loops
    if len(loops) != 1:
        sizes = [len(loop) for loop in loops]
        raise ValueError(
            f"flatten needs a disk-topology surface (one boundary loop), but this surface has "
            f"{len(loops)} boundary loops (with {sizes} vertices): it has holes"
        )
    chi = n - topo.n_edges + topo.n_faces
    if chi != 1:
        raise ValueError(
            f"flatten needs a disk-topology surface, but this surface has one boundary loop and "
            f"Euler characteristic V - E + F = {chi} (a disk has 1): it has handles "
            f"(genus {(1 - chi) // 2})"
        )


METHODS = ("auto", "lscm", "injective")


def flatten(
    surface_vertices: Float[ArrayLike, "V 3"],
    faces: Int[ArrayLike, "F 3"],
    *,
    method: str = "auto",
    options: CG = FLATTEN_CG,
) -> Mesh:
    r"""Flattens a disk-topology 3D triangle surface into a planar `Mesh`: LSCM, or an injective
    method where LSCM folds.

    **LSCM** (`method="lscm"`, and the first try of `"auto"`): every face is laid isometrically
    in its own 2D frame (`isometric_soup`), the cotangents of these triangles give the cotan
    Laplacian of the surface, and the least-squares conformal map (`jaxinterp._lscm.lscm`) with
    two boundary vertices half the boundary loop apart pinned at their 3D distance gives the
    planar positions (jitted, on the CPU in float64). LSCM is not injective: it can fold where
    the conformal factor of the surface becomes tiny (the ends of long protrusions, e.g. the feet
    of `camel_b`, where it flips 8 faces).

    **The injective method** (`method="injective"`, and the fallback of `"auto"`; NumPy/SciPy):

    1. Tutte's embedding: the boundary loop on a circle of the surface's perimeter, by 3D arc
       length, each interior vertex the mean-value-weighted average of its neighbours (weights
       from the 3D angles, all positive): an embedding (Tutte 1963, Floater 2003).
    2. Projected Newton on the symmetric Dirichlet energy `sum_f A_f (|J_f|^2 + |J_f^{-1}|^2)` of
       the map from the 3D triangles (their isometric frames), with a free boundary (one vertex
       held against translation). The line search never flips a face: for each face the
       smallest positive root of its signed area along the step, a quadratic in the step
       length, bounds the step to 0.8 times the smallest root (Smith & Schaefer 2015); the step
       is then halved until the energy decreases (Armijo) and the boundary polygon does not
       cross itself. Every iterate is therefore a flip-free map whose boundary is a simple
       polygon, i.e. an embedding. So that parts of the boundary pressed together (the legs of
       `camel_b`) slide along each other rather than stall the descent, a barrier
       `w (eps / d - 1)^2` on each boundary vertex at distance `d < eps` from a boundary segment
       (not within two edges of it; `eps` = `BOUNDARY_EPS` median 3D boundary edges, `w` the
       mean face area; also Smith & Schaefer's) is added to the energy. It stops when the
       Newton decrement is at most `INJECTIVE_RTOL` times the energy, when the line search
       stalls, or after `INJECTIVE_MAX_ITER` steps. On `camel_b` (about 1 s, ~50 Newton steps)
       the conformal distortion `K = s1 / s2` is at most ~3.2, ~1.14 on average.

    With `method="auto"` LSCM is tried first and its result is returned when no face is
    flipped; otherwise a `UserWarning` names LSCM's flip count and the fallback, and the
    injective method's result is returned. `method="lscm"` refuses a folded LSCM result.

    Either way the result is scaled so that its total area is the surface's area, and its area
    centroid is put at the origin. The faces keep their order and vertex order; they come out
    counter-clockwise when the surface is consistently oriented (which is checked), i.e. seen from
    the side its normals point to. A planar mesh (z constant, or `(V, 2)` vertices) flattens to
    itself up to a rigid motion (LSCM: to the CG tolerance; the injective method: to its
    stopping tolerance, unless its boundary comes within the barrier's reach of itself).

    **Arguments:**

    - `surface_vertices`: `(V, 3)` vertex positions (`(V, 2)` is read as z = 0).
    - `faces`: `(F, 3)` vertex indices, consistently oriented.
    - `method`: `"auto"` (default), `"lscm"` or `"injective"`.
    - `options`: the CG options of the LSCM solve (`jaxinterp.CG`).

    **Returns:** a `jaxinterp.Mesh` with the same vertices (in the same order) and faces.

    **Raises:** `ValueError` when the input is not a single connected, manifold, consistently
    oriented disk (closed surfaces, several boundary loops, handles, unreferenced vertices,
    repeated or non-manifold faces are all refused, never repaired), when a 3D face is
    degenerate, for an unknown `method`, when the CG solve does not converge, or, with
    `method="lscm"`, when the flattened mesh has flipped faces (with their count).
    """
    if method not in METHODS:
        raise ValueError(f"flatten: unknown method {method!r}; expected one of {METHODS}")
    V = _check_vertices_3d(surface_vertices)
    n = V.shape[0]
    F = _check_faces(faces, n, "flatten")
    _check_disk(F, n)
    F = F.astype(np.int32)

    X3 = V[F]
    cross = np.cross(X3[:, 1] - X3[:, 0], X3[:, 2] - X3[:, 0])
    area3 = 0.5 * np.linalg.norm(cross, axis=1)
    longest = np.max(np.sum((np.roll(X3, -1, axis=1) - X3) ** 2, axis=-1), axis=1)
    bad = np.flatnonzero(area3 <= DEGENERATE_RTOL * longest)
    if bad.size:
        raise ValueError(
            f"flatten: {bad.size} faces are degenerate in 3D (zero area): faces {_show(bad)}"
        )

    if method != "injective":
        with float64_cpu():
            conn = connectivity(F, n)
            quiet = dataclasses.replace(options, throw=False)  # non-convergence is raised below
            X, _, stats = _flatten(jnp.asarray(V), conn, quiet)
            X = np.asarray(X, dtype=np.float64)
            converged = bool(stats.converged)
            steps, residual = int(stats.steps), float(stats.residual)
        if not converged:
            raise ValueError(
                f"flatten: the LSCM solve did not converge ({steps} CG steps, relative residual "
                f"{residual:.3g}); raise options.max_steps or loosen options.rtol"
            )
        flipped = np.flatnonzero(_signed(X, F) <= 0)
        if not flipped.size:
            return Mesh(X, F)
        if method == "lscm":
            raise ValueError(
                f"flatten: the conformal flattening has {flipped.size} flipped or collapsed "
                f"faces (signed area <= 0): faces {_show(flipped)}. LSCM is not guaranteed to be "
                "injective: it can fold where the conformal factor of the surface becomes tiny "
                "(the ends of long protrusions); cut the surface, or flatten it with "
                "method='injective'"
            )
        warnings.warn(
            f"flatten: LSCM flips {flipped.size} face(s) of this surface (faces "
            f"{_show(flipped)}); falling back to the injective method (Tutte embedding, then "
            "symmetric Dirichlet descent with a flip-preventing line search)",
            UserWarning,
            stacklevel=2,
        )

    loop = mesh_topology(F, n).boundary_loops[0]
    X = _injective_flatten(V, F, np.asarray(loop))
    area = _signed(X, F)
    bad = np.flatnonzero(area <= 0)
    if bad.size:  # not expected: every iterate is flip-free
        raise ValueError(
            f"flatten: the injective method left {bad.size} collapsed faces: faces {_show(bad)}"
        )
    centroid = np.sum(area[:, None] * X[F].mean(axis=1), axis=0) / area.sum()
    X = (X - centroid) * np.sqrt(area3.sum() / area.sum())
    return Mesh(X, F)


def flatten_file(path: str | os.PathLike, *, method: str = "auto") -> Mesh:
    """`flatten` of the surface in an OBJ or OFF file (read by `jaxinterp.load_mesh_raw`)."""
    from ._io import load_mesh_raw

    V, F = load_mesh_raw(path)
    try:
        return flatten(V, F, method=method)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
