"""The checks of a face array that need no positions: shape and index range, repeated vertices
and faces, unreferenced vertices, manifold edges and vertices, one connected component, a
boundary, and consistent orientation.

`validate_faces` runs them alone (a traced source, whose positions are not known yet);
`jaxinterp.validate_mesh` runs them before its checks of the positions. Each refusal is a
`ValueError` naming the problem and the first offending indices.
"""

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jaxtyping import Int

from ._messages import SHOW, plural, show, show_rows, verb
from ._topology import half_edges

__all__ = ["check_combinatorics", "check_directions", "check_faces", "validate_faces"]


def check_faces(F, n_vertices: int, name: str) -> np.ndarray:
    """Shape, dtype and index range of a face array; returns `(n, 3)` int64."""
    try:
        F = np.asarray(F)
    except Exception as e:
        raise ValueError(f"{name}: faces could not be read as an array: {e}") from None
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(
            f"{name}: faces must have shape (n_faces, 3) (triangles only), got shape {F.shape}"
        )
    if F.shape[0] == 0:
        raise ValueError(f"{name}: the mesh has no faces")
    if np.issubdtype(F.dtype, np.floating):
        integral = np.isfinite(F) & (F == np.round(F))
        bad = np.flatnonzero(~np.all(integral, axis=1))
        if bad.size:
            raise ValueError(
                f"{name}: faces must hold integer vertex indices; {plural(bad.size, 'face')}"
                f" {verb(bad.size, 'holds', 'hold')} non-integer values: faces {show(bad)}"
            )
        F = F.astype(np.int64)
    elif np.issubdtype(F.dtype, np.integer):
        F = F.astype(np.int64)
    else:
        raise ValueError(f"{name}: faces must hold integer vertex indices, got dtype {F.dtype}")
    bad = np.flatnonzero(np.any((F < 0) | (F >= n_vertices), axis=1))
    if bad.size:
        raise ValueError(
            f"{name}: {plural(bad.size, 'face')} {verb(bad.size, 'has', 'have')} vertex"
            f" indices out of range [0, {n_vertices}): faces {show(bad)}"
            f" (e.g. face {int(bad[0])} = {F[bad[0]].tolist()})"
        )
    return F


def check_combinatorics(F: np.ndarray, n_vertices: int, name: str) -> None:
    """Everything that does not depend on positions or orientation."""
    n_faces = F.shape[0]

    # A face repeating a vertex.
    bad = np.flatnonzero((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0]))
    if bad.size:
        raise ValueError(
            f"{name}: {plural(bad.size, 'face')} repeat a vertex (a face needs three distinct"
            f" vertices): faces {show(bad)} (e.g. face {int(bad[0])} = {F[bad[0]].tolist()})"
        )

    # Repeated faces: the same three vertices, in any order.
    key = np.sort(F, axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    dup = np.flatnonzero(first[inverse] != np.arange(n_faces))
    if dup.size:
        raise ValueError(
            f"{name}: {plural(dup.size, 'repeated face')} (the same three vertices as an earlier"
            f" face): faces {show(dup)} repeat faces {show(first[inverse[dup]])}"
        )

    # Unreferenced vertices.
    used = np.zeros(n_vertices, dtype=bool)
    used[F.reshape(-1)] = True
    bad = np.flatnonzero(~used)
    if bad.size:
        raise ValueError(
            f"{name}: {plural(bad.size, 'unreferenced vertex', 'unreferenced vertices')}"
            f" (in no face; remove them, they would make the linear solves singular):"
            f" vertices {show(bad)}"
        )

    # Non-manifold edges: an undirected edge in more than two faces.
    a, b = half_edges(F)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    edge_key = lo * n_vertices + hi
    keys, he_edge, counts = np.unique(edge_key, return_inverse=True, return_counts=True)
    he_edge = he_edge.reshape(-1)
    bad_edges = np.flatnonzero(counts > 2)
    if bad_edges.size:
        e0 = bad_edges[0]
        faces_of_e0 = np.flatnonzero(he_edge == e0) // 3
        pairs = np.stack([keys[bad_edges] // n_vertices, keys[bad_edges] % n_vertices], axis=1)
        raise ValueError(
            f"{name}: {plural(bad_edges.size, 'non-manifold edge')} (in more than two faces):"
            f" edges {show_rows(pairs)}; e.g. edge {tuple(int(i) for i in pairs[0])} is in"
            f" faces {show(faces_of_e0)}"
        )

    # Non-manifold vertices: the faces around a vertex must form one fan (a disk or a half-disk).
    # Nodes are the corners `3 * f + c`; two corners at the same vertex are joined when their
    # faces share an edge incident to that vertex.
    corner_at_a = 3 * np.arange(n_faces).repeat(3) + np.tile([1, 2, 0], n_faces)
    corner_at_b = 3 * np.arange(n_faces).repeat(3) + np.tile([2, 0, 1], n_faces)
    rec_edge = np.concatenate([he_edge, he_edge])
    rec_vertex = np.concatenate([a, b])
    rec_corner = np.concatenate([corner_at_a, corner_at_b])
    order = np.lexsort((rec_vertex, rec_edge))
    rec_edge, rec_vertex, rec_corner = rec_edge[order], rec_vertex[order], rec_corner[order]
    same = (rec_edge[1:] == rec_edge[:-1]) & (rec_vertex[1:] == rec_vertex[:-1])
    i = np.flatnonzero(same)
    graph = scipy.sparse.coo_matrix(
        (np.ones(i.size, dtype=np.int8), (rec_corner[i], rec_corner[i + 1])),
        shape=(3 * n_faces, 3 * n_faces),
    )
    _, label = scipy.sparse.csgraph.connected_components(graph, directed=False)
    vertex_of_corner = F.reshape(-1)
    pairs = np.unique(np.stack([vertex_of_corner, label], axis=1), axis=0)
    fans = np.bincount(pairs[:, 0], minlength=n_vertices)
    bad = np.flatnonzero(fans > 1)
    if bad.size:
        raise ValueError(
            f"{name}: {plural(bad.size, 'non-manifold vertex', 'non-manifold vertices')}"
            f" (the faces around each form more than one fan, e.g. triangles touching at a"
            f" single vertex; vertex {int(bad[0])} has {int(fans[bad[0]])} fans):"
            f" vertices {show(bad)}"
        )

    # Exactly one connected component.
    ev = np.stack([keys // n_vertices, keys % n_vertices], axis=1)
    graph = scipy.sparse.coo_matrix(
        (np.ones(len(ev), dtype=np.int8), (ev[:, 0], ev[:, 1])), shape=(n_vertices, n_vertices)
    )
    n_comp, label = scipy.sparse.csgraph.connected_components(graph, directed=False)
    if n_comp > 1:
        # Number the components by their smallest vertex.
        _, first_vertex = np.unique(label, return_index=True)
        second = label[np.sort(first_vertex)[1]]
        members = np.flatnonzero(label == second)
        raise ValueError(
            f"{name}: the mesh has {n_comp} connected components (it must have exactly one);"
            f" the second component has vertices {show(members)}"
        )

    # At least one boundary edge.
    if not np.any(counts == 1):
        raise ValueError(
            f"{name}: the mesh has no boundary (it is closed); a planar mesh must have at least"
            " one boundary edge"
        )


def check_directions(directed: np.ndarray, n_vertices: int, name: str, *, geometric: bool):
    """Refuse interior edges used twice in the same direction (`directed = a * n + b`)."""
    uniq, counts = np.unique(directed, return_counts=True)
    bad_he = np.flatnonzero(counts > 1)
    if not bad_he.size:
        return
    faces = np.unique(
        np.concatenate([np.flatnonzero(directed == uniq[k]) // 3 for k in bad_he[:SHOW]])
    )
    n_bad = int(np.sum(counts[bad_he]))
    edges = np.stack([uniq[bad_he] // n_vertices, uniq[bad_he] % n_vertices], axis=1)
    used = (
        f"{plural(bad_he.size, 'interior edge')} {verb(bad_he.size, 'is', 'are')} used twice"
        f" in the same direction, by {n_bad} faces in all"
    )
    if geometric:
        raise ValueError(
            f"{name}: overlapping or folded faces (inconsistent orientation: after orienting every"
            f" face counter-clockwise, {used}); faces on either side of a fold include"
            f" {show(faces)}; edges {show_rows(edges)}"
        )
    raise ValueError(
        f"{name}: inconsistent orientation ({used}; neighbouring faces must list their shared"
        f" edge in opposite directions): faces {show(faces)}; edges {show_rows(edges)}"
    )


def validate_faces(
    F: Int[np.ndarray, "F 3"], n_vertices: int, *, name: str = "faces"
) -> Int[np.ndarray, "F 3"]:
    """Check the connectivity of a mesh alone, for when the vertex positions are not known yet.

    Runs every check of `validate_mesh` that does not need the positions (shape, index range,
    repeated vertices and faces, unreferenced vertices, manifold edges and vertices, one connected
    component, a boundary), and checks that the faces are consistently oriented: each interior
    edge is used once in each direction. Faces cannot be re-oriented without positions, so whether
    they are counter-clockwise is left to the caller.

    **Arguments:**

    - `F`: `(n_faces, 3)` vertex indices.
    - `n_vertices`: the number of vertices.
    - `name`: how error messages refer to the faces.

    **Returns:**

    `F` as an `(n_faces, 3)` int32 array, unchanged.

    **Raises:**

    `ValueError` naming the problem and the first offending indices.
    """
    n_vertices = int(n_vertices)
    F = check_faces(F, n_vertices, name)
    check_combinatorics(F, n_vertices, name)
    a, b = half_edges(F)
    check_directions(a * n_vertices + b, n_vertices, name, geometric=False)
    return F.astype(np.int32)
