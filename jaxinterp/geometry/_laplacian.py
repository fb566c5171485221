r"""The corner Laplace-Beltrami operator of a triangle soup (Sec. 6.1.1) as a sparse edge list.

Each face `f` contributes, for each corner `c` with opposite edge `(i, j)`, the weight
`cot(alpha_fc) / 2` of its *own* triangle to the edge `(i, j)`. Summed per edge, these give

    (Delta_cor x)_i = sum_j w_ij (x_i - x_j),    w_ij = sum_{f, c opposite (i,j)} cot(alpha_fc) / 2,

symmetric and positive semi-definite, since `Delta_cor = E^T A_F^{-1} E / 4` with one row of `E`
per half edge. When the soup is compatible (t = 0 or t = 1) it is the cotan Laplacian of that mesh
(the negative of `igl.cotmatrix`). Only the per-edge weights are stored: never a dense matrix.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..solve._linear_solve import LinearSolver, PinnedMatrix, SolveStats, SPDSystem, default_solver
from ._connectivity import Connectivity


def cotangents(P: Float[Array, "F 3 2"]) -> Float[Array, "F 3"]:
    """Cotangent of the angle at each corner of each triangle `P[f] = (p0, p1, p2)`.

    `cot(alpha_c) = <u, v> / (u x v)` with `u, v` the edges leaving corner `c`; the triangles
    must be counter-clockwise (positive area).
    """
    # On coordinate arrays `(F, 3)`, not on `(F, 3, 2)`: XLA's CPU code is slow on arrays whose
    # minor axis is the size-2 coordinate axis, most of all under `vmap` (docs/performance.md).
    x, y = P[..., 0], P[..., 1]
    ux, uy = jnp.roll(x, -1, axis=-1) - x, jnp.roll(y, -1, axis=-1) - y  # p_{c+1} - p_c
    vx, vy = jnp.roll(x, 1, axis=-1) - x, jnp.roll(y, 1, axis=-1) - y  # p_{c-1} - p_c
    return (ux * vx + uy * vy) / (ux * vy - uy * vx)


def cotangents_from_lengths(lengths: Float[Array, "F 3"]) -> Float[Array, "F 3"]:
    r"""Cotangents of the corner angles of triangles given by their edge lengths.

    `lengths[f, c]` is the length of the edge opposite corner `c`. With Heron's area `A`,
    `cot(alpha_c) = (l_{c+1}^2 + l_{c+2}^2 - l_c^2) / (4 A)`. NaN where the triangle inequality
    fails; check it first (`jaxinterp.triangle_inequality`).
    """
    l2 = lengths**2
    a, b, c = lengths[:, 0], lengths[:, 1], lengths[:, 2]
    s = (a + b + c) / 2
    area = jnp.sqrt(s * (s - a) * (s - b) * (s - c))
    return (jnp.roll(l2, -1, axis=1) + jnp.roll(l2, 1, axis=1) - l2) / (4 * area[:, None])


class EdgeLaplacian(eqx.Module):
    """A symmetric Laplacian `(L x)_i = sum_j w_ij (x_i - x_j)` stored as an edge list.

    **Fields:** `edges` `(E, 2)` vertex indices, `weights` `(E,)`, `n_vertices` (static).
    """

    edges: Int[Array, "E 2"]
    weights: Float[Array, " E"]
    n_vertices: int = eqx.field(static=True)

    def mv(self, x: Float[Array, "V ..."]) -> Float[Array, "V ..."]:
        """The product `L x` for `x` of shape `(V,)` or `(V, C)` (each column separately)."""
        i, j = self.edges[:, 0], self.edges[:, 1]
        w = self.weights.reshape(self.weights.shape + (1,) * (x.ndim - 1))
        flux = w * (x[i] - x[j])
        n = self.n_vertices
        return jax.ops.segment_sum(flux, i, n) - jax.ops.segment_sum(flux, j, n)

    def diagonal(self) -> Float[Array, " V"]:
        """The diagonal `L_ii = sum_j w_ij`."""
        n = self.n_vertices
        i, j = self.edges[:, 0], self.edges[:, 1]
        return jax.ops.segment_sum(self.weights, i, n) + jax.ops.segment_sum(self.weights, j, n)

    def energy(self, x: Float[Array, "V ..."]) -> Float[Array, ""]:
        """The Dirichlet energy `x^T L x / 2 = sum_ij w_ij |x_i - x_j|^2 / 2`."""
        d = x[self.edges[:, 0]] - x[self.edges[:, 1]]
        d2 = d**2 if d.ndim == 1 else jnp.sum(d**2, axis=-1)
        return 0.5 * jnp.sum(self.weights * d2)

    def to_bcoo(self):
        """The matrix as a `jax.experimental.sparse.BCOO` (for inspection and tests)."""
        from jax.experimental import sparse

        i, j = self.edges[:, 0], self.edges[:, 1]
        n = self.n_vertices
        diag = self.diagonal()
        ar = jnp.arange(n, dtype=i.dtype)
        rows = jnp.concatenate([i, j, ar])
        cols = jnp.concatenate([j, i, ar])
        data = jnp.concatenate([-self.weights, -self.weights, diag])
        return sparse.BCOO((data, jnp.stack([rows, cols], axis=1)), shape=(n, n))


def edge_laplacian(
    cot: Float[Array, "F 3"],
    face_edges: Int[Array, "F 3"],
    edges: Int[Array, "E 2"],
    n_vertices: int,
) -> EdgeLaplacian:
    """Sums the half-edge weights `cot / 2` of every face onto the undirected edges.

    `face_edges[f, c]` is the edge opposite corner `c` of face `f`.
    """
    weights = jax.ops.segment_sum(0.5 * cot.ravel(), face_edges.ravel(), edges.shape[0])
    return EdgeLaplacian(edges=edges, weights=weights, n_vertices=n_vertices)


def solve_pinned(
    L: EdgeLaplacian,
    pinned: Int[Array, " P"],
    rhs: Float[Array, "V ..."],
    *,
    x0: Float[Array, "V ..."] | None = None,
    solver: LinearSolver | None = None,
) -> tuple[Float[Array, "V ..."], SolveStats]:
    """Solves `L_II x_I = rhs_I` with `x = 0` at the `pinned` vertices (a Dirichlet problem).

    The pinned rows and columns are replaced by the identity, so the system stays symmetric
    positive definite on a connected mesh; `rhs` is `(V,)` or `(V, C)` (each column separately).
    `solver` is a `jaxinterp.CG` or `jaxinterp.Cholesky` (default: `default_solver()`).
    Differentiable with respect to `L.weights` and `rhs`. Returns `(x, SolveStats)`.
    """
    solver = default_solver() if solver is None else solver
    column = rhs.ndim == 1
    b = rhs[:, None] if column else rhs
    free = jnp.ones((L.n_vertices, 1), dtype=b.dtype).at[pinned].set(0.0)

    def matvec(v):
        return free * L.mv(free * v) + (1 - free) * v

    diag = jnp.broadcast_to(free * L.diagonal()[:, None] + (1 - free), b.shape)
    start = None if x0 is None else free * (x0[:, None] if column else x0)
    matrix = PinnedMatrix(L.edges, L.weights, pinned, n=L.n_vertices)
    system = SPDSystem(matvec, diagonal=diag, matrix=matrix)
    x, stats = solver.solve(system, free * b, start)
    x = free * x
    return (x[:, 0] if column else x), stats


def corner_laplacian(P: Float[Array, "F 3 2"], conn: Connectivity) -> EdgeLaplacian:
    """The corner Laplace-Beltrami operator `Delta_cor` of the soup triangles `P` (Sec. 6.1.1)."""
    return edge_laplacian(cotangents(P), conn.face_edges, conn.edges, conn.n_vertices)


def poisson_rhs(
    T: Float[Array, "F 2 2"], P: Float[Array, "F 3 2"], cot: Float[Array, "F 3"], F, n: int
) -> Float[Array, "V 2"]:
    """The divergence `b` of the per-face target Jacobians `T` with the cotan weights `cot / 2`."""
    i = jnp.roll(F, -1, axis=1)  # corner c's opposite edge runs i -> j
    j = jnp.roll(F, 1, axis=1)
    d = jnp.roll(P, -1, axis=1) - jnp.roll(P, 1, axis=1)  # p_i - p_j, (F, 3, 2)
    Td = T[:, None, :, 0] * d[:, :, None, 0] + T[:, None, :, 1] * d[:, :, None, 1]  # T_f d_fc
    flux = 0.5 * cot[..., None] * Td
    b = jnp.zeros((n, 2), dtype=P.dtype)
    return b.at[i.ravel()].add(flux.reshape(-1, 2)).at[j.ravel()].add(-flux.reshape(-1, 2))


def poisson_solve(
    L: EdgeLaplacian, b: Float[Array, "V 2"], pin: Array, x0: Array, solver: LinearSolver
) -> tuple[Float[Array, "V 2"], SolveStats]:
    """Solves `L x = b` with vertex `pin` held at 0 (the translation gauge): `(x, stats)`."""
    return solve_pinned(L, jnp.reshape(pin, (1,)), b, x0=x0 - x0[pin], solver=solver)
