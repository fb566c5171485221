"""The static topology of a valid mesh: edges, face-edge and edge-face incidences, boundary loops.

Plain NumPy, computed once per mesh outside of any `jax.jit` (`jaxinterp.Connectivity` carries
the part a frame needs as JAX arrays, built from a `MeshTopology`).

**The outer loop.** A planar mesh with holes has several boundary loops; the outer one is the
loop that encloses the largest area in the mesh's positions (for an embedded mesh with
counter-clockwise faces, the one loop whose signed area is positive; every hole's is negative).
This is the one rule of the package: `mesh_topology` puts the outer loop first in
`boundary_loops`, and `jaxinterp.Connectivity.outer_loop` is that loop. It needs positions: the
number of vertices of a loop does not tell (a thin star-shaped hole can have a longer boundary
than the outer one). Where no positions exist (faces alone, or a source traced under a JAX
transformation, whose values are not known when the connectivity is built) the loops are put in
the stand-in order, most vertices first. The frames do not depend on the choice beyond the
solvers' tolerances: the loop carries the two pins of LSCM and the Poisson solves, which fix a
similarity that the area normalization and the alignment remove.
"""

import dataclasses
from collections.abc import Sequence

import numpy as np
from jaxtyping import Bool, Float, Int

from ._scale import unit_scaled

__all__ = ["MeshTopology", "half_edges", "mesh_topology", "order_loops", "polygon_area"]


def polygon_area(P: Float[np.ndarray, "n 2"]) -> float:
    """Signed area of the polygon `P` `(n, 2)` (shoelace), positive when counter-clockwise."""
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def half_edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Directed half-edges `a -> b` of the faces `F` `(F, 3)`, the one opposite corner `c` of face
    `f` at `3 * f + c`."""
    a = F[:, [1, 2, 0]].reshape(-1)
    b = F[:, [2, 0, 1]].reshape(-1)
    return a, b


def order_loops(
    loops: Sequence[Int[np.ndarray, " L"]],
    V: Float[np.ndarray, "V 2"] | None,
    n_vertices: int,
) -> tuple[Int[np.ndarray, " L"], ...]:
    """The boundary loops in the order of this module's rule: the outer loop (the largest enclosed
    area in `V`) first, then by decreasing area; ties, and every comparison when `V` is `None`,
    by the stand-in (more vertices first), then by the first vertex index.

    **Arguments:**

    - `loops`: the boundary loops, arrays of vertex indices.
    - `V`: `(n_vertices, 2)` positions (a third column is ignored), or `None`.
    - `n_vertices`: the number of vertices, to check `V`'s shape.
    """
    if V is None:
        size = [0.0] * len(loops)
    else:
        V = np.asarray(V, dtype=np.float64)
        if V.ndim != 2 or V.shape[0] != n_vertices or V.shape[1] < 2:
            raise ValueError(f"V must have shape ({n_vertices}, 2), got {V.shape}")
        W = unit_scaled(V[:, :2])  # compared, not returned: exact, and free of overflow
        size = [abs(polygon_area(W[loop])) for loop in loops]
    key = lambda k: (-size[k], -len(loops[k]), int(loops[k][0]))
    return tuple(loops[k] for k in sorted(range(len(loops)), key=key))


@dataclasses.dataclass(frozen=True, eq=False)
class MeshTopology:
    """Static connectivity of a valid, counter-clockwise triangle mesh (see `mesh_topology`).

    **Attributes:**

    - `edges`: `(n_edges, 2)` int32 unique undirected edges, `edges[e, 0] < edges[e, 1]`, rows in
        lexicographic order.
    - `face_edges`: `(n_faces, 3)` int32; `face_edges[f, c]` is the edge opposite corner `c` of
        face `f`, i.e. the edge `(F[f, (c + 1) % 3], F[f, (c + 2) % 3])`.
    - `edge_faces`: `(n_edges, 2)` int32 faces of each edge. For an interior edge `(i, j)`, `i <
        j`, column 0 is the face in which it runs `i -> j` (counter-clockwise) and column 1 the face
        in which it runs `j -> i`. For a boundary edge column 0 is its only face and column 1 is
        `-1`.
    - `boundary_loops`: tuple of int32 arrays of vertex indices, one per boundary loop (the first
        vertex is not repeated at the end), each ordered so that the mesh lies on its left: the
        outer boundary counter-clockwise, holes clockwise. The outer loop comes first (the rule
        of this module's docstring); each loop starts at its smallest vertex index.
    - `is_boundary_vertex`: `(n_vertices,)` bool.
    - `boundary_edges`: `(n_boundary_edges,)` int32 indices into `edges`, increasing.
    - `n_vertices`, `n_faces`, `n_edges`: ints.
    """

    edges: Int[np.ndarray, "E 2"]
    face_edges: Int[np.ndarray, "F 3"]
    edge_faces: Int[np.ndarray, "E 2"]
    boundary_loops: tuple[Int[np.ndarray, " L"], ...]
    is_boundary_vertex: Bool[np.ndarray, " V"]
    boundary_edges: Int[np.ndarray, " B"]
    n_vertices: int
    n_faces: int
    n_edges: int


def mesh_topology(
    F: Int[np.ndarray, "F 3"], n_vertices: int, V: Float[np.ndarray, "V 2"] | None = None
) -> MeshTopology:
    """Edges, face-edge and edge-face incidences and boundary loops of a valid mesh.

    **Arguments:**

    - `F`: `(n_faces, 3)` vertex indices, oriented counter-clockwise, as returned by
        `validate_mesh` (or `Mesh.faces`).
    - `n_vertices`: the number of vertices.
    - `V`: optional `(n_vertices, 2)` vertex positions, used only to find the outer boundary loop
        (the one enclosing the largest area) and put it first. Without them the loops are in
        the stand-in order of `order_loops`.

    **Returns:**

    A `MeshTopology`.

    **Raises:**

    `ValueError` when `F` is not an `(n_faces, 3)` array of indices in `[0, n_vertices)`, or is
    not manifold and consistently oriented (an edge in more than two faces, or an interior edge
    used twice in the same direction): validate the mesh first.
    """
    F = np.asarray(F)
    n_vertices = int(n_vertices)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise ValueError(f"F must be an (n_faces, 3) integer array, got {F.dtype} {F.shape}")
    F = F.astype(np.int64)
    n_faces = F.shape[0]
    if n_faces and (F.min() < 0 or F.max() >= n_vertices):
        raise ValueError(f"F has vertex indices out of range [0, {n_vertices})")

    a, b = half_edges(F)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keys, he_edge, counts = np.unique(lo * n_vertices + hi, return_inverse=True, return_counts=True)
    he_edge = he_edge.reshape(-1)
    n_edges = keys.size
    edges = np.stack([keys // n_vertices, keys % n_vertices], axis=1).astype(np.int32)
    face_edges = he_edge.reshape(n_faces, 3).astype(np.int32)
    if np.any(counts > 2):
        raise ValueError(
            "F has edges in more than two faces (non-manifold): validate the mesh first"
            " (validate_mesh or Mesh)"
        )

    he_face = np.arange(3 * n_faces) // 3
    forward = a < b
    interior = counts[he_edge] == 2
    n_forward = np.bincount(he_edge[interior & forward], minlength=n_edges)
    if np.any(n_forward[counts == 2] != 1):
        raise ValueError(
            "F is not consistently oriented (an interior edge is used twice in the same"
            " direction): validate the mesh first (validate_mesh or Mesh)"
        )
    edge_faces = np.full((n_edges, 2), -1, dtype=np.int32)
    slot = np.where(interior & ~forward, 1, 0)
    edge_faces[he_edge, slot] = he_face

    boundary_edges = np.flatnonzero(counts == 1).astype(np.int32)
    is_boundary_vertex = np.zeros(n_vertices, dtype=bool)
    is_boundary_vertex[edges[boundary_edges].reshape(-1)] = True

    # Boundary half-edges a -> b of counter-clockwise faces have the mesh on their left.
    he_b = ~interior
    nxt = np.full(n_vertices, -1, dtype=np.int64)
    nxt[a[he_b]] = b[he_b]
    if np.count_nonzero(nxt >= 0) != np.count_nonzero(he_b):
        raise ValueError(
            "F has a vertex with several outgoing boundary edges (non-manifold vertex): validate"
            " the mesh first (validate_mesh or Mesh)"
        )
    visited = np.zeros(n_vertices, dtype=bool)
    loops = []
    for start in np.flatnonzero(nxt >= 0):
        if visited[start]:
            continue
        loop = [int(start)]
        visited[start] = True
        v = int(nxt[start])
        while v != start:
            if v < 0 or visited[v]:
                raise ValueError(
                    "F has a boundary that does not close into loops: validate the mesh first"
                )
            visited[v] = True
            loop.append(v)
            v = int(nxt[v])
        loops.append(np.asarray(loop, dtype=np.int32))
    boundary_loops = order_loops(loops, V, n_vertices)
    for arr in (edges, face_edges, edge_faces, is_boundary_vertex, boundary_edges, *boundary_loops):
        arr.setflags(write=False)
    return MeshTopology(
        edges=edges,
        face_edges=face_edges,
        edge_faces=edge_faces,
        boundary_loops=boundary_loops,
        is_boundary_vertex=is_boundary_vertex,
        boundary_edges=boundary_edges,
        n_vertices=n_vertices,
        n_faces=n_faces,
        n_edges=int(n_edges),
    )
