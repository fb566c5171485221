"""Planar triangle meshes: the `Mesh` type, the validation of positions and faces, and the checks
of a source/target pair.

Everything here is plain NumPy: connectivity is static, so it is checked once per mesh, outside of
any `jax.jit`. The vocabulary follows libigl: `V` is the `(n_vertices, 2)` array of vertex
positions and `F` the `(n_faces, 3)` array of vertex indices of the triangles. The checks that
need no positions are in `_combinatorics`, the topology (edges, boundary loops) in `_topology`.
"""

import dataclasses
import functools

import numpy as np
from jaxtyping import Float, Int

from ._combinatorics import check_combinatorics, check_directions, check_faces
from ._messages import plural, show, verb
from ._scale import unit_scaled
from ._topology import MeshTopology, half_edges, mesh_topology

__all__ = [
    "DEGENERATE_RTOL",
    "MAX_COORDINATE",
    "MIN_COORDINATE",
    "PLANAR_RTOL",
    "Mesh",
    "check_pair",
    "check_same_faces",
    "signed_areas",
    "validate_mesh",
]

#: A triangle is degenerate when `|signed area| <= DEGENERATE_RTOL * (longest edge)**2`. For a
#: triangle whose longest edge is `l`, the area is `l * h / 2` with `h` its smallest height, so this
#: refuses triangles flatter than `h / l = 2e-12` (and any triangle whose corners coincide).
DEGENERATE_RTOL = 1e-12

#: A `(n, 3)` vertex array is planar when `max(z) - min(z) <= PLANAR_RTOL * d`, with `d` the
#: diagonal of the bounding box of the `(x, y)` coordinates; `z` is then dropped.
PLANAR_RTOL = 1e-12


#: The supported coordinates: the largest magnitude of a vertex array must lie in
#: `[MIN_COORDINATE, MAX_COORDINATE]`. Larger coordinates leave too little room before the float64
#: limit (1.8e308) for the frames, which rotate and extrapolate; smaller ones are subnormal
#: numbers (below 2.2e-308), which lose precision. Inside the range every check here, and the
#: interpolation, is scale-equivariant (see `jaxinterp.geometry._scale.unit_scaled`).
MAX_COORDINATE = 1e300
MIN_COORDINATE = 1e-300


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
            f"{name}: {plural(bad.size, 'vertex', 'vertices')} {verb(bad.size, 'has', 'have')}"
            f" NaN or Inf coordinates: vertices {show(bad)}"
        )
    if V.size:
        big = np.max(np.abs(V), axis=1)
        largest = float(np.max(big))
        if largest > MAX_COORDINATE:
            far = np.flatnonzero(big > MAX_COORDINATE)
            raise ValueError(
                f"{name}: coordinates as large as {largest:.3g} in magnitude are beyond the"
                f" supported range (|x| <= {MAX_COORDINATE:g}: the frames, areas and lengths of"
                f" larger coordinates overflow float64); scale the mesh down: vertices {show(far)}"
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
                    f" z = {float(np.median(z)):.6g} include {show(far)}. Only planar meshes are"
                    " supported: flatten a 3D surface first, or drop z yourself if it is noise"
                )
        V = V[:, :2]
    return np.ascontiguousarray(V)


def _orient(V: np.ndarray, F: np.ndarray, name: str) -> np.ndarray:
    """Degenerate-face check, CCW orientation and the fold checks; returns oriented int32 faces."""
    n_vertices = V.shape[0]
    V = unit_scaled(V)  # signs, ratios and angles only: exact, and free of overflow
    areas = signed_areas(V, F)
    bad = np.flatnonzero(_degenerate(V, F, areas))
    if bad.size:
        raise ValueError(
            f"{name}: {plural(bad.size, 'face')} {verb(bad.size, 'is', 'are')} degenerate"
            f" (zero-area: |signed area| <= {DEGENERATE_RTOL:g} * longest edge**2): faces"
            f" {show(bad)}"
        )
    F = F.copy()
    cw = areas < 0
    F[cw] = F[cw][:, [0, 2, 1]]

    # Each interior edge must be used once in each direction.
    a, b = half_edges(F)
    directed = a * n_vertices + b
    check_directions(directed, n_vertices, name, geometric=True)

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
            f" {plural(bad.size, 'vertex', 'vertices')} wind around"
            f" {verb(bad.size, 'it', 'them')} more than once (e.g. vertex"
            f" {int(bad[0])}: angles sum to {turns[bad[0]]:.4g} * 2 pi): vertices {show(bad)}"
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
    F = check_faces(F, V.shape[0], name)
    check_combinatorics(F, V.shape[0], name)
    F = _orient(V, F, name)
    return V, F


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
            f"{name1}: {plural(bad.size, 'face')} {verb(bad.size, 'is', 'are')} flipped or"
            f" degenerate in the target ({n_flip} flipped, {n_deg} degenerate: signed area <= 0,"
            f" or <= {DEGENERATE_RTOL:g} * longest edge**2, with the source's orientation); the"
            f" logarithm of such a face's Jacobian does not exist: faces {show(bad)}"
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
            f"{prefix}: {plural(bad.size, 'face')} of {F0.shape[0]} differ: faces {show(bad)}"
            f" (e.g. face {int(bad[0])} is {F0[bad[0]].tolist()} in {name0},"
            f" {F1[bad[0]].tolist()} in {name1})"
        )
