r"""Least-squares conformal maps with a given Laplacian (Sec. 6.1.2).

The conformal energy of a map `u = x + i y` of the mesh is the Dirichlet energy minus the signed
area of the image,

    E_C(u) = (x^T L x + y^T L y) / 2 - A(u),
    A(u) = 1/2 sum_{(i, j) on the boundary} (x_i y_j - x_j y_i),

where the boundary edges run with the mesh on their left (holes included). With `L = Delta_cor`
the per-face inequality "Dirichlet energy >= area" holds for every soup triangle, so `E_C >= 0`
and its Hessian

    H u = (L x - C y, L y + C x),   (C x)_i = (x_{next(i)} - x_{prev(i)}) / 2 on the boundary,

is symmetric positive semi-definite, with the translations (and, for a compatible soup, the
similarities) in its kernel. Pinning two vertices removes the similarities; the pinned solve is
symmetric positive definite and is done by conjugate gradients (`jaxinterp.CG`).
"""

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..geometry._connectivity import Connectivity
from ..geometry._laplacian import EdgeLaplacian, edge_laplacian
from ..geometry._soup import triangle_areas
from ..solve._linear_solve import (
    CG,
    LinearSolver,
    PinnedMatrix,
    SolveStats,
    SPDSystem,
    default_solver,
)
from ..solve._memory import MODELS, MemoryModel
from ._align import normalize_area
from ._base import AbstractRealization
from ._padded import cotangents_of_faces


def boundary_area(u: Float[Array, "V 2"], conn: Connectivity) -> Float[Array, ""]:
    """The signed area `A(u)` enclosed by the image of the boundary loops."""
    p, q = u[conn.boundary], u[conn.boundary_next]
    return 0.5 * jnp.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1])


def conformal_energy(
    u: Float[Array, "V 2"], L: EdgeLaplacian, conn: Connectivity
) -> Float[Array, ""]:
    """The LSCM energy `E_C(u) = u^T L u / 2 - A(u)` (zero exactly for a conformal map)."""
    return L.energy(u) - boundary_area(u, conn)


def _hessian_mv(u: Float[Array, "V 2"], L: EdgeLaplacian, conn: Connectivity) -> Array:
    Lu = L.mv(u)
    b, n, p = conn.boundary, conn.boundary_next, conn.boundary_prev
    Cu = jnp.zeros_like(u).at[b].add(0.5 * (u[n] - u[p]))
    return jnp.stack([Lu[:, 0] - Cu[:, 1], Lu[:, 1] + Cu[:, 0]], axis=1)


def lscm(
    L: EdgeLaplacian,
    conn: Connectivity,
    pins: Int[Array, " P"],
    pin_positions: Float[Array, "P 2"],
    *,
    x0: Float[Array, "V 2"] | None = None,
    solver: LinearSolver = CG(),
) -> tuple[Float[Array, "V 2"], SolveStats]:
    r"""Minimizes the conformal energy `E_C` with two vertices pinned.

    The pinned rows and columns are replaced by the identity, so the system stays symmetric:
    `(P H P + I - P) u = -P H u_pins`, with `P` the projection onto the free vertices.

    **Arguments:**

    - `L`: the Laplacian (the corner Laplacian `Delta_cor` of a soup, or a cotan Laplacian).
    - `conn`: the mesh connectivity (for the boundary loops).
    - `pins`: two distinct vertex indices, then any vertices held in place (the padded vertices
      of a padded mesh, `jaxinterp.realize._padded`); `pin_positions` `(P, 2)` their positions.
    - `x0`: warm start (CG only); `solver`: `jaxinterp.CG` or `jaxinterp.Cholesky`.

    **Returns:** `(u, stats)`, `u` of shape `(V, 2)`. The result is exact up to a similarity
    of the pins: moving them by a similarity moves the solution by the same similarity.
    """
    free = jnp.ones((conn.n_vertices, 1)).at[pins].set(0.0)
    fixed = jnp.zeros((conn.n_vertices, 2)).at[pins].set(pin_positions)

    def matvec(v):
        return free * _hessian_mv(free * v, L, conn) + (1 - free) * v

    rhs = -free * _hessian_mv(fixed, L, conn)
    diag = free * L.diagonal()[:, None] + (1 - free)
    start = None if x0 is None else free * x0
    matrix = PinnedMatrix(
        L.edges,
        L.weights,
        pins,
        n=conn.n_vertices,
        lscm=True,
        boundary=conn.boundary,
        boundary_next=conn.boundary_next,
        boundary_prev=conn.boundary_prev,
    )
    v, stats = solver.solve(SPDSystem(matvec, diagonal=diag, matrix=matrix), rhs, start)
    return free * v + fixed, stats


class LSCM(AbstractRealization):
    """Conformal realization (Sec. 6.1.2): LSCM with the corner Laplacian of the soup.

    The two pins are the interpolator's (two far-apart outer-boundary vertices) at their source
    positions; the result is then scaled to the soup's total area and placed by the alignment
    rule. At t = 0 and t = 1 the soup is compatible and conformal to the source or target, so the
    frame is the source or the target exactly (up to the CG tolerance).

    **Arguments:** `solver`, the linear solver: `jaxinterp.Cholesky()` (the default on the CPU)
    or `jaxinterp.CG(...)` (the default elsewhere).
    """

    names: ClassVar[tuple[str, ...]] = ("lscm",)
    realizes_soup: ClassVar[bool] = True
    pads: ClassVar[bool] = True

    solver: LinearSolver = eqx.field(default_factory=default_solver)

    def memory_model(self) -> MemoryModel:
        return MODELS["lscm"]

    def supports_float32(self) -> bool:
        # One direct solve, factored and solved in float64 on the host whatever the dtype.
        return self.solver.on_host

    def __call__(self, interp, t):
        P = interp.soup(t)
        conn = interp.conn
        # The corner Laplacian (Sec. 6.1.1), with zero weights on padded faces.
        L = edge_laplacian(
            cotangents_of_faces(P, conn.F), conn.face_edges, conn.edges, conn.n_vertices
        )
        X, stats = lscm(L, conn, conn.pins, interp.V0[conn.pins], x0=interp.V0, solver=self.solver)
        X = normalize_area(X, conn.F, jnp.sum(triangle_areas(P)))
        return X, {
            "cg_steps": stats.steps,
            "cg_residual": stats.residual,
            "converged": stats.converged,
        }
