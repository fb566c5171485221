"""The static, integer part of a mesh as JAX arrays: faces, edges, boundary and pins.

Computed once per mesh in NumPy (`jaxinterp.mesh_topology`) and kept apart from the
differentiable geometry. The arrays are pytree leaves, not constants closed over by `jit` (large
index arrays closed over are constant-folded, which can take seconds to compile, and would make
every mesh compile anew): the same compiled frame function serves every mesh of the same size.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jaxtyping import Array, Int

from ._mesh import mesh_topology


class Connectivity(eqx.Module):
    """Faces, edges and boundary of a mesh, as integer arrays.

    **Fields:**

    - `F` `(F, 3)`: faces, counter-clockwise in the source.
    - `edges` `(E, 2)`, `face_edges` `(F, 3)`: edges, and the edge opposite each corner.
    - `boundary` `(B,)`: the boundary vertices of all loops; `boundary_next`, `boundary_prev`
      `(B,)`: their successors and predecessors along their loop (mesh on the left).
    - `outer_loop` `(B0,)`: the outer boundary loop, counter-clockwise.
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


def connectivity(F: np.ndarray, n_vertices: int) -> Connectivity:
    """Builds the `Connectivity` of validated, counter-clockwise faces `F`.

    It depends on `F` alone, so that a traced and a concrete source give the same computation.
    The outer loop is the longest boundary loop (by vertex count); the pins are its first vertex
    and the one halfway along it.
    """
    topo = mesh_topology(F, n_vertices)
    loops = [np.asarray(loop) for loop in topo.boundary_loops]
    nxt = [np.roll(loop, -1) for loop in loops]
    prv = [np.roll(loop, 1) for loop in loops]
    outer = max(loops, key=len)
    a, b = outer[0], outer[len(outer) // 2]
    parent = _face_tree(topo.edge_faces, F.shape[0])
    as_int = lambda x: jnp.asarray(np.asarray(x, dtype=np.int32))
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
        n_vertices=int(n_vertices),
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
