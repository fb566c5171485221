"""The static, integer part of a mesh as JAX arrays: faces, edges, boundary and pins.

Computed once per mesh in NumPy from its `jaxinterp.MeshTopology` and kept apart from the
differentiable geometry. The arrays are pytree leaves, not constants closed over by `jit` (large
index arrays closed over are constant-folded, which can take seconds to compile, and would make
every mesh compile anew): the same compiled frame function serves every mesh of the same size.
"""

import equinox as eqx
import jax
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jaxtyping import Array, ArrayLike, Float, Int

from ._topology import MeshTopology, mesh_topology


class Connectivity(eqx.Module):
    """Faces, edges and boundary of a mesh, as integer arrays.

    **Fields:**

    - `F` `(F, 3)`: faces, counter-clockwise in the source.
    - `edges` `(E, 2)`, `face_edges` `(F, 3)`: edges, and the edge opposite each corner.
    - `boundary` `(B,)`: the boundary vertices of all loops; `boundary_next`, `boundary_prev`
      `(B,)`: their successors and predecessors along their loop (mesh on the left).
    - `outer_loop` `(B0,)`: the outer boundary loop, counter-clockwise (the rule of
      `jaxinterp.geometry._topology`: the largest enclosed area).
    - `pins` `(2,)`: two vertices half a loop apart on the outer loop (LSCM's pinned pair).
    - `face_parent` `(F,)`: a spanning tree of the face adjacency (breadth first from face 0);
      the root's parent is `F`, a sentinel.
    - `n_vertices`: static.
    """

    F: Int[Array, "F 3"]
    edges: Int[Array, "E 2"]
    face_edges: Int[Array, "F 3"]
    boundary: Int[Array, " B"]
    boundary_next: Int[Array, " B"]
    boundary_prev: Int[Array, " B"]
    outer_loop: Int[Array, " B0"]
    pins: Int[Array, " 2"]
    face_parent: Int[Array, " F"]
    n_vertices: int = eqx.field(static=True)

    @property
    def n_faces(self) -> int:
        return self.F.shape[0]

    @property
    def n_edges(self) -> int:
        return self.edges.shape[0]


def connectivity(
    F: np.ndarray, n_vertices: int, V: Float[ArrayLike, "V 2"] | None = None
) -> Connectivity:
    """Builds the `Connectivity` of validated, counter-clockwise faces `F` `(F, 3)`.

    The outer loop is the one `mesh_topology(F, n_vertices, V)` puts first: the largest enclosed
    area in the source positions `V` `(V, 2)`, when they are given and known (not traced under a
    JAX transformation), else the stand-in order (most vertices). The pins are its first vertex
    and the one halfway along it.
    """
    known = V is not None and not isinstance(V, jax.core.Tracer)
    topo = mesh_topology(F, n_vertices, V=np.asarray(V) if known else None)
    return from_topology(F, topo)


def from_topology(F: np.ndarray, topo: MeshTopology) -> Connectivity:
    """The `Connectivity` of faces `F` `(F, 3)` and their `MeshTopology` (`mesh_topology(F, ...)`):
    its leaves are the topology's arrays as JAX int32 arrays, the boundary loops concatenated in
    the topology's order (outer loop first)."""
    loops = [np.asarray(loop) for loop in topo.boundary_loops]
    nxt = [np.roll(loop, -1) for loop in loops]
    prv = [np.roll(loop, 1) for loop in loops]
    outer = loops[0]
    a, b = outer[0], outer[len(outer) // 2]
    parent = _face_tree(topo.edge_faces, topo.n_faces)
    # `device_put`, not `jnp.asarray`: no XLA program per array shape.
    as_int = lambda x: jax.device_put(np.asarray(x, dtype=np.int32))
    return Connectivity(
        F=as_int(F),
        edges=as_int(topo.edges),
        face_edges=as_int(topo.face_edges),
        boundary=as_int(np.concatenate(loops)),
        boundary_next=as_int(np.concatenate(nxt)),
        boundary_prev=as_int(np.concatenate(prv)),
        outer_loop=as_int(outer),
        pins=as_int([a, b]),
        face_parent=as_int(parent),
        n_vertices=topo.n_vertices,
    )


def _face_tree(edge_faces: np.ndarray, n_faces: int) -> np.ndarray:
    """Breadth-first spanning tree of the faces across interior edges; the root's parent is
    `n_faces`."""
    inner = edge_faces[(edge_faces >= 0).all(axis=1)]
    adj = scipy.sparse.coo_matrix(
        (
            np.ones(2 * len(inner)),
            (np.r_[inner[:, 0], inner[:, 1]], np.r_[inner[:, 1], inner[:, 0]]),
        ),
        shape=(n_faces, n_faces),
    ).tocsr()
    _, pred = scipy.sparse.csgraph.breadth_first_order(adj, 0, directed=False)
    return np.where(pred < 0, n_faces, pred)
