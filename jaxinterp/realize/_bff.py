r"""Boundary First Flattening (Sawhney & Crane 2017) of the blended edge lengths (Alg. 5).

The frame's intrinsic mesh (edge lengths `l` from Alg. 3) is flattened conformally with the
boundary scale factors fixed to `u_B = 0` (Alg. 5, line 4), so the boundary keeps its blended
lengths and only bends. With `L` the intrinsic cotan Laplacian (positive semi-definite,
`-igl.cotmatrix_intrinsic`), `Omega_i = 2 pi - (angle sum at i)` the angle defects of the interior
vertices and `k_b = pi - (angle sum at b)` the exterior (turning) angles of the boundary:

1. **Scale factors.** A conformal change `l~_ij = exp((u_i + u_j) / 2) l_ij` changes the angle
   defects, to first order, by `L u` (the discrete Yamabe equation: for interior vertices
   `Omega~_I = Omega_I + (L u)_I`, for boundary vertices `k~_B = k_B + (L u)_B`; by
   `1^T L = 0` both together keep the discrete Gauss-Bonnet sum `2 pi`). Flat interior,
   `Omega~_I = 0`, with `u_B = 0`: solve `L_II u_I = -Omega_I`.
2. **Dirichlet-to-Neumann.** The boundary's target turning angles `k~_B = k_B + (L u)_B
   = k_B + L_BI u_I`; they sum to `2 pi`.
3. **Boundary curve.** Tangent angles `phi_p = k~_1 + ... + k~_p` (edge `p` runs from boundary
   vertex `p` to `p + 1`), target lengths `l~_p = l_p` (`u_B = 0`). The polygon need not close;
   the closest lengths (in the norm `sum (l*_p - l~_p)^2 / l~_p`) that close it are
   `l* = l~ - N T^T (T N T^T)^{-1} T l~`, `T` the `2 x B` unit tangents, `N = diag(l~)`: one
   2x2 solve. The boundary positions are the running sums of `l*_p T_p`.
4. **Interior.** Harmonic extension of both coordinates with the same `L` (the Dirichlet
   problem `L_II X_I = -L_IB X_B`).

The result is scaled to the intrinsic mesh's total (Heron) area and then placed by the
interpolator's rigid alignment. For a planar intrinsic mesh (t = 0 or 1) every step is exact:
`Omega = 0`, `u = 0`, the boundary closes, and the coordinates are harmonic, so the frame is the
source or the target up to the CG tolerance.

Both solves go through `solver` (the host `jaxinterp.Cholesky` on the CPU, Jacobi-preconditioned
`jaxinterp.CG` elsewhere) with implicit gradients, so a frame is `jit`-, `vmap`- and `grad`-able.
BFF needs a disk: a mesh with holes is refused with a `ValueError` when the `Interpolator` is
built, before anything is compiled (the constructor calls the realization's `check(conn)`, here
`BFF.check`). Blended lengths that break the triangle inequality raise at run time (an `equinox`
error naming the first face; see `jaxinterp.geometry._intrinsic`).
"""

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..blend._lengths import safe_blended_lengths
from ..geometry._connectivity import Connectivity
from ..geometry._intrinsic import (
    angle_sums,
    check_triangle_inequality,
    corner_angles,
    corner_lengths,
    heron_areas,
    intrinsic_laplacian,
)
from ..geometry._laplacian import solve_pinned
from ..solve._linear_solve import CG, LinearSolver, tight_solver
from ..solve._memory import MODELS, MemoryModel
from ._align import normalize_area
from ._base import AbstractRealization

# Angle residuals below this (radians) are rounding noise: absolute floor of the solves whose
# right-hand sides are angle defects (they vanish, up to rounding, for a planar mesh).
ANGLE_ATOL = 1e-14


def angle_solver(solver: LinearSolver) -> LinearSolver:
    """For right-hand sides made of angles: a `CG`'s `atol` raised to `ANGLE_ATOL`."""
    return solver.with_atol_floor(ANGLE_ATOL)


def interior_mask(conn: Connectivity, dtype=float) -> Float[Array, " V"]:
    """1 at interior vertices, 0 at boundary vertices."""
    return jnp.ones(conn.n_vertices, dtype=dtype).at[conn.boundary].set(0.0)


def boundary_curve(
    k: Float[Array, " B"], lengths: Float[Array, " B"]
) -> tuple[Float[Array, "B 2"], Float[Array, ""]]:
    r"""The closed polygon with turning angles `k` and lengths closest to `lengths` (step 3).

    `k[p]` is the turning angle at boundary vertex `p`; segment `p` runs from vertex `p` to
    `p + 1` with length `lengths[p]`. Returns the vertex positions `(B, 2)` (vertex 0 at the
    origin, segment 0 along +x) and the relative closure gap `|sum_p lengths_p T_p| / sum lengths`
    that the length correction removed.
    """
    phi = jnp.cumsum(k) - k[0]
    T = jnp.stack([jnp.cos(phi), jnp.sin(phi)], axis=1)  # (B, 2) unit tangents
    gap = jnp.sum(lengths[:, None] * T, axis=0)  # T l~
    M = jnp.einsum("p,pi,pj->ij", lengths, T, T)  # T N T^T
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    lam = (
        jnp.stack([M[1, 1] * gap[0] - M[0, 1] * gap[1], M[0, 0] * gap[1] - M[1, 0] * gap[0]]) / det
    )
    closed = lengths - lengths * (T @ lam)
    steps = closed[:, None] * T
    X = jnp.concatenate([jnp.zeros((1, 2), dtype=steps.dtype), jnp.cumsum(steps, axis=0)[:-1]])
    return X, jnp.sqrt(jnp.sum(gap**2)) / jnp.sum(lengths)


def bff_flatten(
    ell: Float[Array, " E"],
    l_boundary: Float[Array, " B"],
    conn: Connectivity,
    solver: LinearSolver = CG(rtol=1e-12),
) -> tuple[Float[Array, "V 2"], dict[str, Array]]:
    r"""Flattens the intrinsic mesh with edge lengths `ell` by BFF, `u_B = 0` (module docstring).

    **Arguments:**

    - `ell`: the length of every edge `conn.edges` (valid: every face satisfies the triangle
      inequality; not checked here).
    - `l_boundary`: the lengths of the boundary segments `conn.boundary[p] ->
      conn.boundary_next[p]` (the same numbers as in `ell`, passed separately because the edge of
      a segment is not looked up inside the computation).
    - `conn`: the connectivity; a single boundary loop.
    - `solver`: the linear solver of both solves (`jaxinterp.CG` or `jaxinterp.Cholesky`). With
      CG, the scale-factor solve, whose right-hand side is made of angle defects (scale-free, and
      at rounding level for a planar mesh), also stops at an absolute residual of `ANGLE_ATOL`
      radians.

    **Returns:** `(X, stats)`: positions `(V, 2)` up to a rigid motion, and `cg_steps`,
    `converged`, `closure` (the relative closure gap of the uncorrected boundary polygon),
    `max_scale_factor` (max `|u|`, the interior log scale factors of step 1).
    """
    lengths = corner_lengths(ell, conn.face_edges)
    theta = angle_sums(corner_angles(lengths), conn.F, conn.n_vertices)
    free = interior_mask(conn, ell.dtype)
    omega = free * (2 * jnp.pi - theta)
    L = intrinsic_laplacian(lengths, conn)
    u, s1 = solve_pinned(L, conn.boundary, -omega, solver=angle_solver(solver))
    b = conn.boundary
    k = (jnp.pi - theta)[b] + L.mv(u)[b]
    Xb, closure = boundary_curve(k, l_boundary)
    fixed = jnp.zeros((conn.n_vertices, 2), dtype=ell.dtype).at[b].set(Xb)
    Xi, s2 = solve_pinned(L, conn.boundary, -L.mv(fixed), solver=solver)
    X = Xi + fixed
    stats = {
        "cg_steps": s1.steps + s2.steps,
        "converged": s1.converged & s2.converged,
        "closure": closure,
        "max_scale_factor": jnp.max(jnp.abs(u)),
    }
    return X, stats


class BFF(AbstractRealization):
    r"""Boundary First Flattening of the blended edge lengths with `u_B = 0` (Sec. 6.2, Alg. 5).

    Use with edge-length blending (Alg. 3; the interpolator's `blend` picks Eq. 15, 16 or 17).
    See the module docstring for the steps. Exact at t = 0 and t = 1 (up to CG tolerance).

    **Arguments:** `solver`: the linear solver of the two solves (`jaxinterp.Cholesky` on the
    CPU, else `CG(rtol=1e-12)`).

    **Raises:** `ValueError` when the `Interpolator` is built on a mesh with more than one
    boundary loop (`check`; BFF here flattens disks); a run-time error mentioning "triangle
    inequality" when the blended lengths of some face are not a triangle (log blending under
    strong angle distortion).

    Frame statistics: `cg_steps`, `converged`, `closure`, `max_scale_factor`,
    `triangle_inequality_violations` (the number of failing faces; always 0 in a frame that
    returns).
    """

    names: ClassVar[tuple[str, ...]] = ("bff",)

    blends_edge_lengths: ClassVar[bool] = True
    solver: LinearSolver = eqx.field(default_factory=tight_solver)

    def memory_model(self) -> MemoryModel:
        return MODELS["bff"]

    def supports_float32(self) -> bool:
        # Two direct solves, factored and solved in float64 on the host whatever the dtype.
        return self.solver.on_host

    def check(self, conn: Connectivity) -> None:
        """Raises `ValueError` unless the mesh has exactly one boundary loop."""
        nb, no = conn.boundary.shape[0], conn.outer_loop.shape[0]
        if nb != no:
            raise ValueError(
                "BFF needs a disk (one boundary loop), but the mesh has holes: "
                f"{nb - no} of its {nb} boundary vertices are on inner loops; use "
                "realize='cetm' or 'lscm' instead"
            )

    def __call__(self, interp, t):
        conn = interp.conn
        seg = jnp.stack([conn.boundary, conn.boundary_next], axis=1)
        (l_t, _), (ell, lb) = safe_blended_lengths(interp, t, [conn.edges, seg])
        X, stats = bff_flatten(ell, lb, conn, solver=self.solver)
        X = normalize_area(X, conn.F, jnp.sum(heron_areas(corner_lengths(ell, conn.face_edges))))
        X, bad = check_triangle_inequality(X, corner_lengths(l_t, conn.face_edges))
        stats["triangle_inequality_violations"] = jnp.sum(bad)
        return X, stats


__all__ = ["BFF", "bff_flatten", "boundary_curve", "interior_mask"]
