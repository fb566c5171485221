"""The named test meshes: small, valid, counter-clockwise planar meshes and deformations of them.

Every mesh function returns `(V, F)`: `V` `(n, 2)` float64, `F` `(m, 3)` int32, every face
counter-clockwise and non-degenerate. They are small (under 300 faces) so that the JAX
computations built on them compile quickly; `real(name)` loads a coarse real pair (~1.5k faces)
from the shared data and skips the test when it is absent.

`MESHES` maps a name to its mesh function, for `pytest.mark.parametrize`.
"""

from collections.abc import Callable

import numpy as np
from conftest import data_path


def _ccw(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orient every face counter-clockwise; check that none is degenerate."""
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.array(F, dtype=np.int32)
    area = signed_areas(V, F)
    F[area < 0] = F[area < 0][:, [0, 2, 1]]
    assert np.all(np.abs(area) > 1e-12 * np.max(np.abs(area))), "degenerate test mesh"
    return V, F


def signed_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Signed areas of the faces (positive when counter-clockwise)."""
    P = np.asarray(V)[np.asarray(F)]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def bbox_diagonal(V: np.ndarray) -> float:
    """The length of the diagonal of the bounding box: the "mesh size" tolerances refer to."""
    V = np.asarray(V)
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def area_centroid(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The area-weighted centroid (NumPy reference)."""
    V = np.asarray(V)
    A = signed_areas(V, F)
    return np.sum(A[:, None] * V[F].mean(axis=1), axis=0) / np.sum(A)


def rel_to_extent(X: np.ndarray, Y: np.ndarray) -> float:
    """`max |X - Y|` relative to the extent of `Y` about its mean (`max |Y - mean Y|`)."""
    X, Y = np.asarray(X), np.asarray(Y)
    return float(np.abs(X - Y).max() / np.abs(Y - Y.mean(axis=0)).max())


def rigid_misfit(X: np.ndarray, Y: np.ndarray) -> float:
    """`max |R (X - mean X) - (Y - mean Y)|` over the best rotation `R` (Procrustes), relative
    to the size of `Y`."""
    A, B = X - X.mean(axis=0), Y - Y.mean(axis=0)
    U, _, Wt = np.linalg.svd(B.T @ A)
    R = U @ Wt
    assert np.linalg.det(R) > 0  # a rotation, never a reflection
    return float(np.abs(A @ R.T - B).max()) / float(np.abs(B).max())


# ------------------------------------------------------------------------------------------------
# Meshes


def one_triangle() -> tuple[np.ndarray, np.ndarray]:
    """A single right isosceles triangle (0,0), (1,0), (0,1)."""
    return _ccw([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[0, 1, 2]])


def _grid(xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A tensor-product grid over `xs` x `ys`, cells split along alternating diagonals."""
    nx, ny = len(xs), len(ys)
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    V = np.stack([X.ravel(), Y.ravel()], axis=1)
    idx = lambda i, j: j * nx + i
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            if (i + j) % 2 == 0:
                faces += [[a, b, c], [a, c, d]]
            else:
                faces += [[a, b, d], [b, c, d]]
    return _ccw(V, faces)


def square_cells(nx: int = 4, ny: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A `nx` by `ny` grid of unit squares, each split in two counter-clockwise triangles along the
    same diagonal (vertex `j (nx + 1) + i` at `(i, j)`)."""
    x, y = np.meshgrid(np.arange(nx + 1, dtype=float), np.arange(ny + 1, dtype=float))
    V = np.stack([x.ravel(), y.ravel()], axis=1)
    F = []
    for j in range(ny):
        for i in range(nx):
            a = j * (nx + 1) + i
            b, c, d = a + 1, a + nx + 2, a + nx + 1
            F += [[a, b, c], [a, c, d]]
    return V, np.array(F)


def grid(n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """The unit square as an `n` x `n` vertex grid: `(n - 1)**2 * 2` faces."""
    s = np.linspace(0.0, 1.0, n)
    return _grid(s, s)


def disk(n_rings: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A polar disk of unit area (radius `1/sqrt(pi)`): the centre and `n_rings` rings of `6k`
    vertices, Delaunay-triangulated (`6 n_rings**2` faces: 150 for 5 rings)."""
    from scipy.spatial import Delaunay

    r = 1 / np.sqrt(np.pi)
    pts = [np.zeros((1, 2))]
    for k in range(1, n_rings + 1):
        phi = 2 * np.pi * (np.arange(6 * k) + 0.5 * (k % 2)) / (6 * k)
        pts.append(r * k / n_rings * np.stack([np.cos(phi), np.sin(phi)], axis=1))
    V = np.concatenate(pts)
    return _ccw(V, Delaunay(V).simplices)


def disk_triangle(max_area: float, n_boundary: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """A quality (`triangle` 'pq30a') triangulation of a `n_boundary`-gon of area ~1, the
    boundary refined as needed; for the larger meshes of the benchmarks."""
    import triangle

    r = 1 / np.sqrt(np.pi)
    phi = 2 * np.pi * np.arange(n_boundary) / n_boundary
    pts = r * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    seg = np.stack([np.arange(n_boundary), (np.arange(n_boundary) + 1) % n_boundary], axis=1)
    out = triangle.triangulate({"vertices": pts, "segments": seg}, f"pq30a{max_area:.12f}")
    return _ccw(out["vertices"], out["triangles"])


def sliver() -> tuple[np.ndarray, np.ndarray]:
    """A 5 x 6 strip whose middle row is very thin: its 8 faces are needles with a 2 degree
    smallest angle (still valid, far from degenerate)."""
    dx = 0.25
    h = dx * np.tan(np.deg2rad(2.0))
    xs = np.arange(5) * dx
    ys = np.array([0.0, 0.25, 0.25 + h, 0.5 + h, 0.75 + h, 1.0 + h])
    return _grid(xs, ys)


def real(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The coarse real pair `pairs/coarse/{name}_{rest,deformed}.obj`: `(V0, V1, F)`.

    Skips the test when the shared data is absent. `F` is oriented counter-clockwise in `V0`.
    """
    from jaxinterp.inputs._io import load_mesh, load_mesh_raw

    rest = load_mesh(data_path("pairs", "coarse", f"{name}_rest.obj"))
    V1, F1 = load_mesh_raw(data_path("pairs", "coarse", f"{name}_deformed.obj"))
    F = np.asarray(rest.faces, dtype=np.int32)
    assert F1.shape == F.shape and np.array_equal(np.sort(F1, axis=1), np.sort(F, axis=1))
    V0 = np.array(rest.vertices, dtype=np.float64)
    V1 = np.array(V1[:, :2], dtype=np.float64)
    return V0, V1, F


REAL = ("horse", "giraffe", "elephant")

MESHES: dict[str, Callable[[], tuple[np.ndarray, np.ndarray]]] = {
    "one_triangle": one_triangle,
    "grid": grid,
    "disk": disk,
    "sliver": sliver,
}


# ------------------------------------------------------------------------------------------------
# Deformations


def normalize(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """`V` translated to its area centroid and scaled to total area pi ("unit size")."""
    V = np.asarray(V, dtype=np.float64)
    V = V - area_centroid(V, F)
    return V * np.sqrt(np.pi / np.sum(signed_areas(V, F)))


def conformal_pair(V: np.ndarray, F: np.ndarray, a: float = 0.6) -> tuple[np.ndarray, np.ndarray]:
    """`(V0, V1)`: `V0 = normalize(V, F)` and `V1 = exp(a z)` of it (a conformal deformation)."""
    V0 = normalize(V, F)
    w = np.exp(a * (V0[:, 0] + 1j * V0[:, 1]))
    return V0, np.stack([w.real, w.imag], axis=1)


def rotate(V: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.asarray(V) @ np.array([[c, -s], [s, c]]).T


def smooth_deformation(
    V: np.ndarray,
    F: np.ndarray,
    *,
    strength: float = 1.0,
    angle: float = 2.0,
    shift: tuple[float, float] = (0.7, -0.4),
) -> np.ndarray:
    """A smooth non-conformal deformation of `V` (a holomorphic quadratic, an anisotropic
    stretch and a shear), then a rotation by `angle` and a translation: no face flips for
    `strength <= 1`. Applied in the mesh's normalized frame, returned in its original one."""
    V = np.asarray(V, dtype=np.float64)
    c = area_centroid(V, F)
    size = np.sqrt(np.sum(signed_areas(V, F)) / np.pi)
    z = ((V[:, 0] - c[0]) + 1j * (V[:, 1] - c[1])) / size
    w = z + strength * (0.12 * z**2 + 0.05j * z**2)  # holomorphic, |w'| > 0 on |z| < 3
    x, y = w.real, w.imag
    x, y = x * (1 + 0.35 * strength) + 0.15 * strength * np.sin(y), y / (1 + 0.2 * strength)
    W = rotate(np.stack([x, y], axis=1), angle)
    W = W * size + c + np.asarray(shift) * size
    assert np.all(signed_areas(W, F) > 0), "the test deformation flipped a face"
    return W


def disk_pair(strong: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(V0, V1, F)`: the 54-face polar disk `disk(3)` at unit size (`normalize`) and its smooth
    (or, with `strong`, its strong) deformation."""
    V, F = disk(3)
    V0 = normalize(V, F)
    V1 = strong_deformation(V0, F) if strong else smooth_deformation(V0, F)
    return V0, V1, F


def thin_triangle_pair() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(V0, V1, F)`: one triangle, thin in the source (edges 1, 100, 100.5) and in the target
    (100, 1, 100.5): the geometric means of its edge lengths at t = 0.5 (10, 10, 100.5) are no
    triangle, so log edge-length blending breaks the triangle inequality there."""

    def triangle(a, b, c):  # |p1 p2| = a, |p0 p2| = b, |p0 p1| = c
        x = (b * b + c * c - a * a) / (2 * c)
        return np.array([[0.0, 0.0], [c, 0.0], [x, np.sqrt(b * b - x * x)]])

    return triangle(1.0, 100.0, 100.5), triangle(100.0, 1.0, 100.5), np.array([[0, 1, 2]])


def strong_deformation(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """A strongly anisotropic deformation (4x stretch along x, 4x squeeze along y, a bend),
    rotated by 1 rad: the soups at t = 0.5 are far from compatible."""
    V = normalize(V, F)
    x, y = V[:, 0], V[:, 1]
    W = np.stack([4.0 * x, 0.25 * y + 0.3 * x**2], axis=1)
    W = rotate(W, 1.0)
    assert np.all(signed_areas(W, F) > 0), "the test deformation flipped a face"
    return W
