r"""What a realization must do to give the same frame on a padded mesh (`jaxinterp._padding`).

A padded mesh is the real mesh with extra vertices, faces, edges and boundary entries appended so
that its array shapes are those of a size bucket, shared by every mesh of that bucket (one
compiled program for all of them). The padding is built so that it changes nothing:

- a padded face is `(a, a, a)`, `a = pins[0]` a real vertex: its source triangle, soup triangle
  and realized triangle are a point, of zero area, so every area-weighted sum (the soup's total
  area, the centroid, the lumped vertex areas of the alignment) adds exact zeros;
- a padded edge is `(a, a)` and a padded boundary entry `a` with next and previous `a`: the
  flux of a Laplacian term and the boundary term of LSCM on them are exact zeros;
- a padded vertex is referenced by no face, edge or boundary entry, placed at the source
  position of `a` (so bounding boxes and power-of-two scales are unchanged), and held: it is
  listed after the two LSCM pins, `conn.pins = (a, b, held...)` (padded with repeats of `a`),
  so every pinned solve gives it an identity row and keeps its position; the residuals and
  inner products of CG, and the host factorization of the real block, are those of the real
  mesh.

The one computation that would not survive is a cotangent of a padded face (`0 / 0`): a
realization reads the corner or cotangent weights through `cotangents_of_faces`, which gives 0
for the padded faces (a face that repeats a vertex, which no valid mesh has), with a safe
triangle in place of the point so that derivatives stay finite. On an unpadded mesh it is the
plain `cotangents`.

An iterative realization (Local/Global) also keeps its iterate's padded entries at a constant
(`real_vertices`), so that every residual, norm and inner product of its iteration and of its
derivative adds exact zeros, and reads its per-face Jacobians with safe edge matrices on the
padded faces (`jaxinterp.realize._local_global.soup_jacobians`).
"""

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..geometry._laplacian import cotangents

#: A triangle with finite cotangents, standing in for the padded (point) triangles; its edge
#: matrix `[p1 - p0, p2 - p0]` is the identity.
_SAFE_TRIANGLE = ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))


def real_faces(F: Int[Array, "F 3"]) -> Bool[Array, " F"]:
    """True for the mesh's faces, False for padding (a face `(a, a, a)`)."""
    return F[:, 0] != F[:, 1]


def cotangents_of_faces(P: Float[Array, "F 3 2"], F: Int[Array, "F 3"]) -> Float[Array, "F 3"]:
    """`cotangents(P)` of the triangles `P` of the faces `F`, 0 on padded faces."""
    real = real_faces(F)
    safe = jnp.where(real[:, None, None], P, jnp.asarray(_SAFE_TRIANGLE, dtype=P.dtype))
    return jnp.where(real[:, None], cotangents(safe), 0.0)


def pinned_with_held(pins: Int[Array, " P"], k: int) -> Int[Array, " Q"]:
    """The first `k` of the two LSCM pins and the held (padded) vertices after them: the
    vertices a pinned solve holds (`pins[:k]` on an unpadded mesh)."""
    return jnp.concatenate([pins[:k], pins[2:]])


def real_vertices(pins: Int[Array, " P"], n_vertices: int) -> Bool[Array, " V"]:
    """True for the mesh's vertices, False for the padded (held) ones: `pins[2:]`, which repeats
    the real `pins[0]` where the bucket has room for more held vertices than the mesh needs."""
    return jnp.ones(n_vertices, dtype=bool).at[pins[2:]].set(False).at[pins[0]].set(True)
