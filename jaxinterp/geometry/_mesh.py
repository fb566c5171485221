"""Planar triangle meshes: validation, orientation and static connectivity.

Everything here is plain NumPy: connectivity is static, so it is computed once per mesh, outside of
any `jax.jit`. The vocabulary follows libigl: `V` is the `(n_vertices, 2)` array of vertex
positions and `F` the `(n_faces, 3)` array of vertex indices of the triangles.
"""

import dataclasses
import functools

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from jaxtyping import Bool, Float, Int

from ._scale import unit_scaled

__all__ = [
    "DEGENERATE_RTOL",
    "MAX_COORDINATE",
    "MIN_COORDINATE",
    "PLANAR_RTOL",
    "Mesh",
    "MeshTopology",
    "check_pair",
    "check_same_faces",
    "mesh_topology",
    "signed_areas",
    "validate_faces",
    "validate_mesh",
]

#: A triangle is degenerate when `|signed area| <= DEGENERATE_RTOL * (longest edge)**2`. For a
#: triangle whose longest edge is `l`, the area is `l * h / 2` with `h` its smallest height, so this
#: refuses triangles flatter than `h / l = 2e-12` (and any triangle whose corners coincide).
DEGENERATE_RTOL = 1e-12

#: A `(n, 3)` vertex array is planar when `max(z) - min(z) <= PLANAR_RTOL * d`, with `d` the
#: diagonal of the bounding box of the `(x, y)` coordinates; `z` is then dropped.
PLANAR_RTOL = 1e-12

_SHOW = 5  # how many offending indices an error message lists

#: The supported coordinates: the largest magnitude of a vertex array must lie in
#: `[MIN_COORDINATE, MAX_COORDINATE]`. Larger coordinates leave too little room before the float64
#: limit (1.8e308) for the frames, which rotate and extrapolate; smaller ones are subnormal
#: numbers (below 2.2e-308), which lose precision. Inside the range every check here, and the
#: interpolation, is scale-equivariant (see `jaxinterp._scale.unit_scaled`).
MAX_COORDINATE = 1e300
MIN_COORDINATE = 1e-300


# ------------------------------------------------------------------------------------------------
# Error messages


def _plural(count: int, noun: str, plural: str | None = None) -> str:
    """`1 face`, `3 faces`; `plural` for irregular nouns (`vertex`, `vertices`)."""
    return f"{count} {noun}" if count == 1 else f"{count} {plural or noun + 's'}"


def _verb(count: int, singular: str, plural: str) -> str:
    return singular if count == 1 else plural


def _show(indices, limit: int = _SHOW) -> str:
    """`[3, 7, 9]`, or `[3, 7, 9, 11, 12, ...] (40 in total)` when there are many."""
    indices = np.asarray(indices).reshape(-1)
    shown = ", ".join(str(int(i)) for i in indices[:limit])
    if indices.size > limit:
        return f"[{shown}, ...] ({indices.size} in total)"
    return f"[{shown}]"


def _show_rows(rows, limit: int = _SHOW) -> str:
    """`[(0, 1), (4, 5)]`, with the same truncation as `_show`."""
    rows = np.asarray(rows)
    shown = ", ".join("(" + ", ".join(str(int(i)) for i in row) + ")" for row in rows[:limit])
    if len(rows) > limit:
        return f"[{shown}, ...] ({len(rows)} in total)"
    return f"[{shown}]"


# ------------------------------------------------------------------------------------------------
# Geometry helpers


def signed_areas(V: Float[np.ndarray, "V 2"], F: Int[np.ndarray, "F 3"]) -> Float[np.ndarray, " F"]:
    """Signed area of each triangle, positive for counter-clockwise triangles.

    **Arguments:**

    - `V`: `(n_vertices, 2)` vertex positions.
    - `F`: `(n_faces, 3)` vertex indices of the triangles.

    **Returns:**

    `(n_faces,)` float64 array, `0.5 * cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])`.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 2:
        raise ValueError(f"V must have shape (n_vertices, 2), got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"F must have shape (n_faces, 3), got shape {F.shape}")
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _longest_edges_sq(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    P = V[F]  # (F, 3, 2)
    sq = np.sum((np.roll(P, -1, axis=1) - P) ** 2, axis=-1)
    return np.max(sq, axis=1)


def _degenerate(V: np.ndarray, F: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Boolean mask of the faces with `|area| <= DEGENERATE_RTOL * longest_edge**2`."""
    return np.abs(areas) <= DEGENERATE_RTOL * _longest_edges_sq(V, F)


def _polygon_area(P: np.ndarray) -> float:
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# ------------------------------------------------------------------------------------------------
# Validation


def _check_vertices(V, name: str, what: str = "vertices") -> np.ndarray:
    """Shape, finiteness and planarity of a vertex array; returns `(n, 2)` float64."""
    try:
        V = np.asarray(V)
    except Exception as e:  # ragged lists and the like
        raise ValueError(f"{name}: {what} could not be read as an array: {e}") from None
    if not (np.issubdtype(V.dtype, np.floating) or np.issubdtype(V.dtype, np.integer)):
        raise ValueError(f"{name}: {what} must be real numbers, got an array of dtype {V.dtype}")
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise ValueError(
            f"{name}: {what} must have shape (n_vertices, 2) (or (n_vertices, 3) with a"
            f" constant z), got shape {V.shape}"
        )
    V = V.astype(np.float64)
    bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
    if bad.size:
        raise ValueError(
            f"{name}: {_plural(bad.size, 'vertex', 'vertices')} {_verb(bad.size, 'has', 'have')}"
            f" NaN or Inf coordinates: vertices {_show(bad)}"
        )
    if V.size:
        big = np.max(np.abs(V), axis=1)
        largest = float(np.max(big))
        if largest > MAX_COORDINATE:
            far = np.flatnonzero(big > MAX_COORDINATE)
            raise ValueError(
                f"{name}: coordinates as large as {largest:.3g} in magnitude are beyond the"
                f" supported range (|x| <= {MAX_COORDINATE:g}: the frames, areas and lengths of"
                f" larger coordinates overflow float64); scale the mesh down: vertices {_show(far)}"
            )
        if largest < MIN_COORDINATE:
            raise ValueError(
                f"{name}: every coordinate is smaller than {MIN_COORDINATE:g} in magnitude (the"
                f" largest is {largest:.3g}): below the supported range (subnormal numbers lose"
                " precision); scale the mesh up"
            )
    if V.shape[1] == 3:
        z = V[:, 2]
        if V.shape[0]:
            xy = V[:, :2]
            diag = float(np.hypot(*(np.max(xy, axis=0) - np.min(xy, axis=0))))
            spread = float(np.max(z) - np.min(z))
            if spread > PLANAR_RTOL * diag:
                far = np.flatnonzero(np.abs(z - np.median(z)) > 0.5 * PLANAR_RTOL * diag)
                raise ValueError(
                    f"{name}: the mesh is not planar: its z coordinates vary by {spread:.3g}"
                    f" (the (x, y) bounding box diagonal is {diag:.3g}); vertices off the plane"
                    f" z = {float(np.median(z)):.6g} include {_show(far)}. Only planar meshes are"
                    " supported: flatten a 3D surface first, or drop z yourself if it is noise"
                )
        V = V[:, :2]
    return np.ascontiguousarray(V)


def _check_faces(F, n_vertices: int, name: str) -> np.ndarray:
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
                f"{name}: faces must hold integer vertex indices; {_plural(bad.size, 'face')}"
                f" {_verb(bad.size, 'holds', 'hold')} non-integer values: faces {_show(bad)}"
            )
        F = F.astype(np.int64)
    elif np.issubdtype(F.dtype, np.integer):
        F = F.astype(np.int64)
    else:
        raise ValueError(f"{name}: faces must hold integer vertex indices, got dtype {F.dtype}")
    bad = np.flatnonzero(np.any((F < 0) | (F >= n_vertices), axis=1))
    if bad.size:
        raise ValueError(
            f"{name}: {_plural(bad.size, 'face')} {_verb(bad.size, 'has', 'have')} vertex"
            f" indices out of range [0, {n_vertices}): faces {_show(bad)}"
            f" (e.g. face {int(bad[0])} = {F[bad[0]].tolist()})"
        )
    return F


def _half_edges(F: np.ndarray):
    """Directed half-edges `a -> b`, the one opposite corner `c` of face `f` at `3 * f + c`."""
    a = F[:, [1, 2, 0]].reshape(-1)
    b = F[:, [2, 0, 1]].reshape(-1)
    return a, b


def _combinatorics(F: np.ndarray, n_vertices: int, name: str) -> None:
    """Everything that does not depend on positions or orientation."""
    n_faces = F.shape[0]

    # A face repeating a vertex.
    bad = np.flatnonzero((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0]))
    if bad.size:
        raise ValueError(
            f"{name}: {_plural(bad.size, 'face')} repeat a vertex (a face needs three distinct"
            f" vertices): faces {_show(bad)} (e.g. face {int(bad[0])} = {F[bad[0]].tolist()})"
        )

    # Repeated faces: the same three vertices, in any order.
    key = np.sort(F, axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    dup = np.flatnonzero(first[inverse] != np.arange(n_faces))
    if dup.size:
        raise ValueError(
            f"{name}: {_plural(dup.size, 'repeated face')} (the same three vertices as an earlier"
            f" face): faces {_show(dup)} repeat faces {_show(first[inverse[dup]])}"
        )

    # Unreferenced vertices.
    used = np.zeros(n_vertices, dtype=bool)
    used[F.reshape(-1)] = True
    bad = np.flatnonzero(~used)
    if bad.size:
        raise ValueError(
            f"{name}: {_plural(bad.size, 'unreferenced vertex', 'unreferenced vertices')}"
            f" (in no face; remove them, they would make the linear solves singular):"
            f" vertices {_show(bad)}"
        )

    # Non-manifold edges: an undirected edge in more than two faces.
    a, b = _half_edges(F)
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
            f"{name}: {_plural(bad_edges.size, 'non-manifold edge')} (in more than two faces):"
            f" edges {_show_rows(pairs)}; e.g. edge {tuple(int(i) for i in pairs[0])} is in"
            f" faces {_show(faces_of_e0)}"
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
            f"{name}: {_plural(bad.size, 'non-manifold vertex', 'non-manifold vertices')}"
            f" (the faces around each form more than one fan, e.g. triangles touching at a"
            f" single vertex; vertex {int(bad[0])} has {int(fans[bad[0]])} fans):"
            f" vertices {_show(bad)}"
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
            f" the second component has vertices {_show(members)}"
        )

    # At least one boundary edge.
    if not np.any(counts == 1):
        raise ValueError(
            f"{name}: the mesh has no boundary (it is closed); a planar mesh must have at least"
            " one boundary edge"
        )


def _same_direction(directed: np.ndarray, n_vertices: int, name: str, *, geometric: bool):
    """Refuse interior edges used twice in the same direction (`directed = a * n + b`)."""
    uniq, counts = np.unique(directed, return_counts=True)
    bad_he = np.flatnonzero(counts > 1)
    if not bad_he.size:
        return
    faces = np.unique(
        np.concatenate([np.flatnonzero(directed == uniq[k]) // 3 for k in bad_he[:_SHOW]])
    )
    n_bad = int(np.sum(counts[bad_he]))
    edges = np.stack([uniq[bad_he] // n_vertices, uniq[bad_he] % n_vertices], axis=1)
    used = (
        f"{_plural(bad_he.size, 'interior edge')} {_verb(bad_he.size, 'is', 'are')} used twice"
        f" in the same direction, by {n_bad} faces in all"
    )
    if geometric:
        raise ValueError(
            f"{name}: overlapping or folded faces (inconsistent orientation: after orienting every"
            f" face counter-clockwise, {used}); faces on either side of a fold include"
            f" {_show(faces)}; edges {_show_rows(edges)}"
        )
    raise ValueError(
        f"{name}: inconsistent orientation ({used}; neighbouring faces must list their shared"
        f" edge in opposite directions): faces {_show(faces)}; edges {_show_rows(edges)}"
    )


def _orient(V: np.ndarray, F: np.ndarray, name: str) -> np.ndarray:
    """Degenerate-face check, CCW orientation and the fold checks; returns oriented int32 faces."""
    n_vertices = V.shape[0]
    V = unit_scaled(V)  # signs, ratios and angles only: exact, and free of overflow
    areas = signed_areas(V, F)
    bad = np.flatnonzero(_degenerate(V, F, areas))
    if bad.size:
        raise ValueError(
            f"{name}: {_plural(bad.size, 'face')} {_verb(bad.size, 'is', 'are')} degenerate"
            f" (zero-area: |signed area| <= {DEGENERATE_RTOL:g} * longest edge**2): faces"
            f" {_show(bad)}"
        )
    F = F.copy()
    cw = areas < 0
    F[cw] = F[cw][:, [0, 2, 1]]

    # Each interior edge must be used once in each direction.
    a, b = _half_edges(F)
    directed = a * n_vertices + b
    _same_direction(directed, n_vertices, name, geometric=True)

    # The faces around an interior vertex must turn exactly once around it (a fan that turns
    # twice is a branch point). Boundary fans that turn more than once (the boundary overlapping
    # itself, common in deformed targets) are allowed, like other overlaps between faces that do
    # not share an edge.
    P = V[F]
    u = np.roll(P, -1, axis=1) - P  # u[:, c] = P[c+1] - P[c]
    w = np.roll(P, 1, axis=1) - P  # w[:, c] = P[c-1] - P[c]
    cross = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    dot = np.sum(u * w, axis=-1)
    angle = np.arctan2(np.abs(cross), dot)
    angle_sum = np.bincount(F.reshape(-1), weights=angle.reshape(-1), minlength=n_vertices)
    boundary = np.zeros(n_vertices, dtype=bool)
    he_boundary = ~np.isin(b * n_vertices + a, directed)  # no twin half-edge
    boundary[a[he_boundary]] = True
    turns = angle_sum / (2 * np.pi)
    bad = np.flatnonzero(~boundary & (np.abs(turns - 1) > 1e-6))
    if bad.size:
        raise ValueError(
            f"{name}: overlapping or folded faces: the faces around interior"
            f" {_plural(bad.size, 'vertex', 'vertices')} wind around"
            f" {_verb(bad.size, 'it', 'them')} more than once (e.g. vertex"
            f" {int(bad[0])}: angles sum to {turns[bad[0]]:.4g} * 2 pi): vertices {_show(bad)}"
        )
    return F.astype(np.int32)


def validate_mesh(
    V: Float[np.ndarray, "V 2"], F: Int[np.ndarray, "F 3"], *, name: str = "mesh"
) -> tuple[Float[np.ndarray, "V 2"], Int[np.ndarray, "F 3"]]:
    """Check that `(V, F)` is a valid planar triangle mesh and orient its faces counter-clockwise.

    A valid mesh is a single connected, manifold triangle mesh with at least one boundary, whose
    faces (each oriented counter-clockwise by its signed area) are combinatorially consistent: it
    is a flat disk, annulus or disk with holes that does not fold over itself.

    **Arguments:**

    - `V`: `(n_vertices, 2)` vertex positions. A `(n_vertices, 3)` array whose z column is
        constant (up to `PLANAR_RTOL` times the `(x, y)` bounding box diagonal) is accepted and z
        is dropped.
    - `F`: `(n_faces, 3)` vertex indices (an integer array, or a float array of whole numbers).
    - `name`: how error messages refer to the mesh.

    **Returns:**

    `(V, F)`: `(n_vertices, 2)` float64 and `(n_faces, 3)` int32, every face counter-clockwise
    (faces with negative signed area have two corners swapped; otherwise `F` is unchanged).

    **Raises:**

    `ValueError`, naming the problem and the first offending indices, when `V` is not
    `(n_vertices, 2)` or has NaN or Inf entries, when z is not constant (the mesh is not planar),
    when `F` is not `(n_faces, 3)` integer, has indices out of range, a face repeating a vertex,
    repeated faces, unreferenced vertices, degenerate (zero-area: `|signed area| <=
    DEGENERATE_RTOL * longest edge**2`) faces, non-manifold edges (in three or more faces),
    non-manifold vertices (whose faces form more than one fan), several connected components, no
    boundary, or overlapping or folded faces (an interior edge used twice in the same direction
    once every face is counter-clockwise, or the faces around an interior vertex winding around
    it more than once). Overlaps between faces that share no edge (a strip that spirals over
    itself, a boundary that overlaps itself) are not detected: such a mesh is immersed rather
    than embedded in the plane, which the interpolation handles.
    """
    V = _check_vertices(V, name)
    F = _check_faces(F, V.shape[0], name)
    _combinatorics(F, V.shape[0], name)
    F = _orient(V, F, name)
    return V, F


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
    F = _check_faces(F, n_vertices, name)
    _combinatorics(F, n_vertices, name)
    a, b = _half_edges(F)
    _same_direction(a * n_vertices + b, n_vertices, name, geometric=False)
    return F.astype(np.int32)


# ------------------------------------------------------------------------------------------------
# Mesh


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Mesh:
    """A valid planar triangle mesh, faces counter-clockwise.

    Constructing one runs `validate_mesh` (raising `ValueError` on an invalid mesh), converts the
    arrays to float64 and int32, and orients the faces counter-clockwise. The arrays are read-only.
    Two meshes are equal when their vertices and faces are equal element for element (so a mesh
    can be hashed, e.g. as a static argument).

    **Attributes:**

    - `vertices`: `(n_vertices, 2)` float64 vertex positions (libigl's `V`).
    - `faces`: `(n_faces, 3)` int32 vertex indices, counter-clockwise (libigl's `F`).
    """

    vertices: Float[np.ndarray, "V 2"]
    faces: Int[np.ndarray, "F 3"]

    def __post_init__(self):
        V, F = validate_mesh(self.vertices, self.faces)
        V.setflags(write=False)
        F.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)

    @classmethod
    def _from_validated(cls, V: np.ndarray, F: np.ndarray) -> "Mesh":
        """A `Mesh` from the output of `validate_mesh`, without validating it again."""
        self = object.__new__(cls)
        V = np.array(V, dtype=np.float64)
        F = np.array(F, dtype=np.int32)
        V.setflags(write=False)
        F.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)
        return self

    @property
    def V(self) -> Float[np.ndarray, "V 2"]:
        """Alias of `vertices`."""
        return self.vertices

    @property
    def F(self) -> Int[np.ndarray, "F 3"]:
        """Alias of `faces`."""
        return self.faces

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @functools.cached_property
    def topology(self) -> "MeshTopology":
        """The mesh's `MeshTopology` (computed once, then cached)."""
        return mesh_topology(self.faces, self.n_vertices, V=self.vertices)

    def __eq__(self, other):
        if not isinstance(other, Mesh):
            return NotImplemented
        return np.array_equal(self.vertices, other.vertices) and np.array_equal(
            self.faces, other.faces
        )

    def __hash__(self):
        return hash((self.vertices.shape, self.vertices.tobytes(), self.faces.tobytes()))

    def __repr__(self):
        return f"Mesh(n_vertices={self.n_vertices}, n_faces={self.n_faces})"


# ------------------------------------------------------------------------------------------------
# Topology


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
        outer boundary counter-clockwise, holes clockwise. The outer loop (largest enclosed area,
        or the longest loop when no vertices were given) comes first; each loop starts at its
        smallest vertex index.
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
    - `V`: optional `(n_vertices, 2)` vertex positions, used only to put the outer boundary loop
        (largest enclosed area) first. Without it, loops are ordered longest first.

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

    a, b = _half_edges(F)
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
    if V is not None:
        V = np.asarray(V, dtype=np.float64)
        if V.ndim != 2 or V.shape[0] != n_vertices or V.shape[1] < 2:
            raise ValueError(f"V must have shape ({n_vertices}, 2), got {V.shape}")
        W = unit_scaled(V[:, :2])  # compared, not returned: exact, and free of overflow
        size = [abs(_polygon_area(W[loop])) for loop in loops]
    else:
        size = [float(len(loop)) for loop in loops]
    order = sorted(range(len(loops)), key=lambda k: (-size[k], int(loops[k][0])))
    boundary_loops = tuple(loops[k] for k in order)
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


# ------------------------------------------------------------------------------------------------
# Source/target pairs


def check_pair(
    V0: Float[np.ndarray, "V 2"],
    V1: Float[np.ndarray, "V 2"],
    F: Int[np.ndarray, "F 3"],
    *,
    names: tuple[str, str] = ("V0", "V1"),
) -> tuple[Float[np.ndarray, "V 2"], Float[np.ndarray, "V 2"], Int[np.ndarray, "F 3"]]:
    """Check a source/target pair of planar meshes with the same faces.

    The source `(V0, F)` is validated fully (`validate_mesh`), which orients `F`
    counter-clockwise in the source. Every face must then keep a positive signed area, and not be
    degenerate, in the target `V1`: the interpolation blends the logarithms of the per-face
    Jacobians, and the logarithm of a flipped or degenerate face's Jacobian does not exist.

    **Arguments:**

    - `V0`: `(n_vertices, 2)` source vertex positions (or `(n_vertices, 3)` with a constant z).
    - `V1`: `(n_vertices, 2)` target vertex positions (or `(n_vertices, 3)` with a constant z).
    - `F`: `(n_faces, 3)` vertex indices shared by both.
    - `names`: how error messages refer to `V0` and `V1`.

    **Returns:**

    `(V0, V1, F)`: float64 `(n_vertices, 2)`, float64 `(n_vertices, 2)` and int32 `(n_faces, 3)`,
    `F` counter-clockwise with respect to `V0`.

    **Raises:**

    `ValueError` when the source is not a valid mesh (see `validate_mesh`), when `V1` does not have
    the source's shape, is not finite or not planar, or when faces are flipped or degenerate in the
    target (`signed area <= DEGENERATE_RTOL * longest edge**2`), with their count and the first
    indices.
    """
    name0, name1 = names
    V0, F = validate_mesh(V0, F, name=name0)
    V1 = _check_vertices(V1, name1)
    if V1.shape != V0.shape:
        raise ValueError(
            f"{name1}: the target has {V1.shape[0]} vertices but the source {name0} has"
            f" {V0.shape[0]}; they must share vertices and faces"
        )
    W1 = unit_scaled(V1)  # signs and ratios only: exact, and free of overflow
    areas = signed_areas(W1, F)
    degenerate = _degenerate(W1, F, areas)
    flipped = (areas < 0) & ~degenerate
    bad = np.flatnonzero(degenerate | flipped)
    if bad.size:
        n_flip, n_deg = int(np.count_nonzero(flipped)), int(np.count_nonzero(degenerate))
        raise ValueError(
            f"{name1}: {_plural(bad.size, 'face')} {_verb(bad.size, 'is', 'are')} flipped or"
            f" degenerate in the target ({n_flip} flipped, {n_deg} degenerate: signed area <= 0,"
            f" or <= {DEGENERATE_RTOL:g} * longest edge**2, with the source's orientation); the"
            f" logarithm of such a face's Jacobian does not exist: faces {_show(bad)}"
        )
    return V0, V1, F


def check_same_faces(
    F0: Int[np.ndarray, "F 3"],
    F1: Int[np.ndarray, "F 3"],
    *,
    names: tuple[str, str] = ("source", "target"),
) -> None:
    """Check that a source and a target (e.g. loaded from two files) have identical face arrays.

    **Arguments:**

    - `F0`, `F1`: `(n_faces, 3)` vertex indices. They must be equal row for row (not only up to a
        rotation of each row or a permutation of the rows).
    - `names`: how error messages refer to the two meshes.

    **Raises:**

    `ValueError` ("source and target do not share connectivity") with the number of differing
    faces and the first indices.
    """
    F0, F1 = np.asarray(F0), np.asarray(F1)
    name0, name1 = names
    prefix = f"{name0} and {name1} do not share connectivity"
    if F0.ndim != 2 or F1.ndim != 2 or F0.shape[1] != 3 or F1.shape[1] != 3:
        raise ValueError(
            f"{prefix}: faces must have shape (n_faces, 3), got {F0.shape} and {F1.shape}"
        )
    if F0.shape[0] != F1.shape[0]:
        raise ValueError(f"{prefix}: {name0} has {F0.shape[0]} faces, {name1} has {F1.shape[0]}")
    bad = np.flatnonzero(np.any(F0 != F1, axis=1))
    if bad.size:
        raise ValueError(
            f"{prefix}: {_plural(bad.size, 'face')} of {F0.shape[0]} differ: faces {_show(bad)}"
            f" (e.g. face {int(bad[0])} is {F0[bad[0]].tolist()} in {name0},"
            f" {F1[bad[0]].tolist()} in {name1})"
        )
