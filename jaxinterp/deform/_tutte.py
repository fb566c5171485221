r"""Tutte's barycentric embedding of a disk mesh onto a circle (Tutte 1963, "How to Draw a Graph").

The paper (Sec. 7) uses Tutte embeddings onto the unit circle as its high-distortion targets.
NumPy/SciPy: this makes inputs, it is not on the differentiable path.
"""

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from jaxtyping import ArrayLike, Float, Int

from ..geometry._messages import show

__all__ = ["tutte"]


def tutte(
    V: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"], radius: float | None = None
) -> Float[np.ndarray, "V 2"]:
    r"""Tutte's embedding with uniform weights: boundary on a circle, interior vertices averaged.

    With `B` the outer (only) boundary loop, traversed counter-clockwise as the mesh's boundary
    is, `s_i` the arc length from its first vertex to vertex `i` and `L` its length, the boundary
    vertices go to

        u_i = c + r (cos(theta_0 + 2 pi s_i / L), sin(theta_0 + 2 pi s_i / L)),    i in B,

    counter-clockwise as well, so that no face is turned over. Every interior vertex is then the
    average of its neighbours `N(i)` (uniform weights), the sparse linear system

        |N(i)| u_i - sum_{j in N(i)} u_j = 0,    i not in B,

    solved by a sparse LU factorization (`scipy.sparse.linalg.splu`). For a triangulated disk with
    its boundary on a strictly convex curve this is an embedding, no face flipped (Tutte 1963;
    Floater 2003, "One-to-one piecewise linear mappings over triangulations"); it is checked, as
    faces far smaller than the circle can still collapse in floating point.

    - The centre `c` is the area-weighted centroid of the mesh, `sum_f A_f c_f / sum_f A_f`.
    - The radius is `r = sqrt(A / pi)` by default, `A` the mesh's total area, so that the circle
      has the mesh's area (the global scale does not change); `radius=1.0` gives the paper's unit
      circle.
    - The start angle `theta_0` is the arc-length-weighted circular mean of
      `phi_i - 2 pi s_i / L` over the boundary, with `phi_i` the angle of `V_i - c`: each boundary
      vertex lands near its own direction from the centre. The result is thus the same whichever
      boundary vertex the loop starts at, and the embedding rotates the shape as little as this
      rule allows. (Any choice of `theta_0` differs from this one by a rotation about `c`.)

    **Arguments:**

    - `V`: vertex positions, shape `(V, 2)`.
    - `F`: faces, shape `(F, 3)`, either orientation (they are oriented by `V`).
    - `radius`: the circle's radius, positive; `None` for `sqrt(area / pi)`.

    **Returns:** the embedded vertex positions, shape `(V, 2)`, float64.

    **Raises:** `ValueError` for an invalid mesh (see `jaxinterp.Mesh`), a mesh with more than one
    boundary loop (not a disk; Tutte's embedding needs a disk), a bad `radius`, or when the result
    has flipped or collapsed faces (signed area `<= 0`, which only rounding can cause), with their
    count and first indices.
    """
    from ..geometry._mesh import signed_areas, validate_mesh
    from ..geometry._topology import mesh_topology

    V, F = validate_mesh(np.asarray(V), np.asarray(F), name="tutte")
    if radius is not None:
        radius = float(radius)
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"`radius` must be a positive finite number, got {radius}")
    n = V.shape[0]
    topo = mesh_topology(F, n, V=V)
    if len(topo.boundary_loops) != 1:
        sizes = [len(loop) for loop in topo.boundary_loops]
        raise ValueError(
            f"tutte needs a disk (one boundary loop), but the mesh has "
            f"{len(topo.boundary_loops)} boundary loops (with {sizes} vertices): it has holes"
        )
    loop = np.asarray(topo.boundary_loops[0], dtype=np.int64)

    areas = signed_areas(V, F)  # positive: F is counter-clockwise
    total = float(np.sum(areas))
    center = np.sum(areas[:, None] * V[F].mean(axis=1), axis=0) / total
    r = np.sqrt(total / np.pi) if radius is None else radius

    # Boundary by arc length, counter-clockwise (the loop has the mesh on its left).
    P = V[loop]
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    length = float(np.sum(seg))
    alpha = 2 * np.pi * s / length
    phi = np.arctan2(P[:, 1] - center[1], P[:, 0] - center[0])
    weight = 0.5 * (seg + np.roll(seg, 1))
    mean = np.sum(weight * np.exp(1j * (phi - alpha)))
    theta0 = float(np.angle(mean)) if abs(mean) > 1e-8 * np.sum(weight) else float(phi[0])
    U = np.empty_like(V)
    U[loop] = center + r * np.stack([np.cos(theta0 + alpha), np.sin(theta0 + alpha)], axis=1)

    # Interior: the uniform graph Laplacian L = D - A, solved for the interior block.
    E = np.asarray(topo.edges, dtype=np.int64)
    A = scipy.sparse.coo_matrix(
        (np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n)
    ).tocsr()
    interior = np.flatnonzero(~topo.is_boundary_vertex)
    if interior.size:
        degree = np.asarray(A.sum(axis=1)).ravel()
        L = (scipy.sparse.diags(degree) - A).tocsr()
        L_II = L[interior][:, interior].tocsc()
        rhs = -(L[interior][:, loop] @ U[loop])
        U[interior] = scipy.sparse.linalg.splu(L_II).solve(rhs)

    new_areas = signed_areas(U, F)
    bad = np.flatnonzero(new_areas <= 0)
    if bad.size:
        raise ValueError(
            f"tutte: the embedding has {bad.size} flipped or collapsed face(s) (signed area <= 0): "
            f"faces {show(bad)}: faces too small relative to "
            "the circle collapse in floating point"
        )
    return U
