"""Tests of mesh validation, orientation, topology and source/target checks."""

import re

import numpy as np
import pytest
from meshes import square_cells as grid

from jaxinterp.geometry import (
    Mesh,
    MeshTopology,
    check_pair,
    check_same_faces,
    mesh_topology,
    signed_areas,
    validate_faces,
    validate_mesh,
)

# ------------------------------------------------------------------------------------------------
# Local mesh builders


def annulus(n: int = 12, rings: int = 2, r0: float = 1.0, r1: float = 2.0):
    """A counter-clockwise annulus with `n` vertices per ring and `rings` layers of faces."""
    theta = 2 * np.pi * np.arange(n) / n
    radii = np.linspace(r0, r1, rings + 1)
    V = np.concatenate([np.stack([r * np.cos(theta), r * np.sin(theta)], axis=1) for r in radii])
    F = []
    for k in range(rings):
        for i in range(n):
            a, b = k * n + i, k * n + (i + 1) % n
            c, d = b + n, a + n
            F += [[a, c, b], [a, d, c]]
    return V, np.array(F)


def two_triangles():
    V = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    return V, F


def rejects(match: str):
    return pytest.raises(ValueError, match=match)


# ------------------------------------------------------------------------------------------------
# Valid meshes and orientation


def test_valid_mesh_is_unchanged():
    V, F = grid()
    mesh = Mesh(V, F)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int32
    assert mesh.vertices.shape == (20, 2) and mesh.faces.shape == (24, 3)
    assert mesh.n_vertices == 20 and mesh.n_faces == 24
    np.testing.assert_array_equal(mesh.vertices, V)
    np.testing.assert_array_equal(mesh.faces, F)
    assert np.all(signed_areas(mesh.vertices, mesh.faces) > 0)
    assert not mesh.vertices.flags.writeable and not mesh.faces.flags.writeable
    assert repr(mesh) == "Mesh(n_vertices=20, n_faces=24)"


def test_clockwise_mesh_comes_back_ccw():
    V, F = grid()
    mesh = Mesh(V, F[:, [0, 2, 1]])
    np.testing.assert_array_equal(mesh.faces, F)
    np.testing.assert_array_equal(mesh.vertices, V)
    assert mesh == Mesh(V, F)


def test_mixed_orientation_comes_back_ccw(rng):
    V, F = grid()
    flip = rng.random(len(F)) < 0.5
    G = F.copy()
    G[flip] = G[flip][:, [0, 2, 1]]
    V2, F2 = validate_mesh(V, G)
    np.testing.assert_array_equal(F2, F)
    assert F2.dtype == np.int32 and V2.dtype == np.float64


def test_mesh_equality_and_hash():
    V, F = grid()
    a, b = Mesh(V, F), Mesh(V.copy(), F.copy())
    assert a == b and hash(a) == hash(b)
    V2 = V.copy()
    V2[5, 0] += 0.1
    assert a != Mesh(V2, F)
    assert a != "not a mesh"


def test_constant_z_is_dropped():
    V, F = grid()
    V3 = np.concatenate([V, np.full((len(V), 1), 0.25)], axis=1)
    mesh = Mesh(V3, F)
    np.testing.assert_array_equal(mesh.vertices, V)


def test_integer_valued_float_faces_are_accepted():
    V, F = grid()
    np.testing.assert_array_equal(Mesh(V, F.astype(float)).faces, F)


def test_annulus_is_valid():
    V, F = annulus()
    assert Mesh(V, F).n_faces == len(F)


# ------------------------------------------------------------------------------------------------
# Refused inputs: one test each, checking the problem and an offending index


def test_refuses_non_planar_vertices():
    V, F = grid()
    V3 = np.concatenate([V, np.zeros((len(V), 1))], axis=1)
    V3[7, 2] = 0.5
    with rejects(r"not planar.*\[7\]"):
        Mesh(V3, F)


@pytest.mark.parametrize("shape", [(20,), (20, 1), (20, 4)])
def test_refuses_bad_vertex_shape(shape):
    _, F = grid()
    with rejects(r"vertices must have shape \(n_vertices, 2\)"):
        validate_mesh(np.zeros(shape), F)


def test_refuses_bad_face_shape():
    V, F = grid()
    with rejects(r"faces must have shape \(n_faces, 3\)"):
        validate_mesh(V, np.concatenate([F, F[:, :1]], axis=1))


def test_refuses_empty_faces():
    V, _ = grid()
    with rejects("no faces"):
        validate_mesh(V, np.zeros((0, 3), dtype=int))


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_refuses_nan_or_inf_vertices(value):
    V, F = grid()
    V[3, 1] = value
    V[11, 0] = value
    with rejects(r"2 vertices have NaN or Inf coordinates: vertices \[3, 11\]"):
        validate_mesh(V, F)


def test_refuses_non_integer_faces():
    V, F = grid()
    F = F.astype(float)
    F[4, 2] = 2.5
    with rejects(r"non-integer values: faces \[4\]"):
        validate_mesh(V, F)


def test_refuses_non_numeric_faces():
    V, F = grid()
    with rejects("integer vertex indices"):
        validate_mesh(V, F.astype(str))


@pytest.mark.parametrize("index", [20, 25, -1])
def test_refuses_out_of_range_indices(index):
    V, F = grid()
    F[6, 1] = index
    with rejects(r"out of range \[0, 20\): faces \[6\]"):
        validate_mesh(V, F)


def test_refuses_face_repeating_a_vertex():
    V, F = grid()
    F[2] = [F[2, 0], F[2, 1], F[2, 0]]
    with rejects(r"repeat a vertex.*faces \[2\]"):
        validate_mesh(V, F)


def test_refuses_repeated_faces():
    V, F = grid()
    F = np.concatenate([F, F[[3]][:, [2, 0, 1]]])
    with rejects(r"repeated face.*faces \[24\] repeat faces \[3\]"):
        validate_mesh(V, F)


def test_refuses_unreferenced_vertices():
    V, F = grid()
    V = np.concatenate([V, [[10.0, 10.0], [11.0, 10.0]]])
    with rejects(r"2 unreferenced vertices.*vertices \[20, 21\]"):
        validate_mesh(V, F)


def test_refuses_degenerate_faces():
    V, F = grid()
    # Face 0 is (0, 1, 6); put vertex 0 on the line through vertices 1 and 6.
    V = V.copy()
    V[0] = [1.0, -1.0]
    with rejects(r"1 face is degenerate \(zero-area.*faces \[0\]"):
        validate_mesh(V, F)


def test_refuses_faces_with_coincident_vertices():
    V, F = grid()
    V[1] = V[0]  # face 0 is (0, 1, 6)
    with rejects(r"degenerate \(zero-area.*faces \[0\]"):
        validate_mesh(V, F)


def test_refuses_non_manifold_edge():
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0], [0.5, -1.0], [0.6, 2.0]])
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with rejects(
        r"1 non-manifold edge \(in more than two faces\): edges \[\(0, 1\)\].*\[0, 1, 2\]"
    ):
        validate_mesh(V, F)


def test_refuses_non_manifold_vertex():
    # Two triangles touching at vertex 2 only.
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 1.0], [0.0, 2.0], [1.0, 2.0]])
    F = np.array([[0, 1, 2], [2, 4, 3]])
    with rejects(r"1 non-manifold vertex .*vertices \[2\]"):
        validate_mesh(V, F)


def test_refuses_non_manifold_vertex_between_two_disks():
    # Two grids sharing one corner vertex.
    V, F = grid(2, 2)
    V2 = V + 2.0  # vertex 0 of the copy is at (2, 2), vertex 8 of the original
    F2 = np.where(F == 0, 8, F + len(V) - 1)
    V = np.concatenate([V, V2[1:]])
    with rejects(r"non-manifold vertex .*vertices \[8\]"):
        validate_mesh(V, np.concatenate([F, F2]))


def test_refuses_several_components():
    V, F = grid(2, 1)
    V = np.concatenate([V, V + [5.0, 0.0]])
    F = np.concatenate([F, F + 6])
    with rejects(
        r"2 connected components.*second component has vertices \[6, 7, 8, 9, 10, \.\.\.\]"
    ):
        validate_mesh(V, F)


def test_refuses_closed_mesh():
    # A tetrahedron drawn in the plane: triangle 0 1 2 with vertex 3 inside, all edges shared.
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.25, 0.25]])
    F = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    with rejects("no boundary"):
        validate_mesh(V, F)


def test_refuses_folded_mesh():
    # A strip of two squares whose second square is folded back over the first.
    V = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.0], [0.5, 1.0]])
    F = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    with rejects(r"overlapping or folded faces.*faces on either side of a fold include \[0, 3\]"):
        validate_mesh(V, F)


def test_refuses_fan_winding_twice():
    # A fan around vertex 0 whose ten triangles turn twice around it (a branch point).
    n = 10
    theta = 4 * np.pi * np.arange(n) / n
    r = np.where(np.arange(n) < n // 2, 1.0, 1.5)
    V = np.concatenate([[[0.0, 0.0]], np.stack([r * np.cos(theta), r * np.sin(theta)], 1)])
    F = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    with rejects(r"overlapping or folded faces.*interior 1 vertex.*vertex 0: angles sum to 2 \*"):
        validate_mesh(V, F)


def test_long_index_lists_are_truncated():
    V, F = grid()
    V[:12, 0] = np.nan
    with rejects(re.escape("vertices [0, 1, 2, 3, 4, ...] (12 in total)")):
        validate_mesh(V, F)


def test_error_names_the_mesh():
    V, F = grid()
    V[0, 0] = np.nan
    with rejects("^source: "):
        validate_mesh(V, F, name="source")


# ------------------------------------------------------------------------------------------------
# Topology


def check_topology(V, F, topo: MeshTopology):
    n_v, n_f = len(V), len(F)
    assert (topo.n_vertices, topo.n_faces, topo.n_edges) == (n_v, n_f, len(topo.edges))
    E = topo.edges
    assert E.dtype == np.int32 and np.all(E[:, 0] < E[:, 1])
    assert len(np.unique(E, axis=0)) == len(E)
    np.testing.assert_array_equal(E[np.lexsort((E[:, 1], E[:, 0]))], E)
    # face_edges: the edge opposite each corner.
    for c in range(3):
        opposite = np.sort(F[:, [(c + 1) % 3, (c + 2) % 3]], axis=1)
        np.testing.assert_array_equal(E[topo.face_edges[:, c]], opposite)
    # edge_faces: every face appears once per edge, column 0 runs i -> j, -1 only in column 1.
    ef = topo.edge_faces
    assert np.all(ef[:, 0] >= 0)
    boundary = ef[:, 1] < 0
    np.testing.assert_array_equal(topo.boundary_edges, np.flatnonzero(boundary))
    counts = np.bincount(ef[ef >= 0], minlength=n_f)
    np.testing.assert_array_equal(counts, np.full(n_f, 3))
    for e in np.flatnonzero(~boundary):
        i, j = E[e]
        for col, (a, b) in enumerate([(i, j), (j, i)]):
            face = list(F[ef[e, col]])
            k = face.index(a)
            assert face[(k + 1) % 3] == b
    # Boundary loops: consecutive vertices are boundary edges, with the mesh on the left.
    boundary_set = {tuple(e) for e in E[topo.boundary_edges].tolist()}
    directed = {(int(f[k]), int(f[(k + 1) % 3])) for f in F for k in range(3)}
    n_loop_edges = 0
    for loop in topo.boundary_loops:
        assert loop.dtype == np.int32 and loop[0] == loop.min()
        for a, b in zip(loop.tolist(), np.roll(loop, -1).tolist(), strict=True):
            assert (min(a, b), max(a, b)) in boundary_set
            assert (int(a), int(b)) in directed  # runs as in its counter-clockwise face
        n_loop_edges += len(loop)
    assert n_loop_edges == len(topo.boundary_edges)
    on_boundary = np.zeros(n_v, bool)
    on_boundary[np.concatenate(topo.boundary_loops)] = True
    np.testing.assert_array_equal(topo.is_boundary_vertex, on_boundary)


def loop_area(V, loop):
    x, y = V[loop, 0], V[loop, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


def test_topology_of_a_grid():
    V, F = grid(4, 3)
    topo = mesh_topology(F, len(V), V=V)
    check_topology(V, F, topo)
    assert topo.n_edges == len(V) + len(F) - 1  # Euler characteristic of a disk
    assert len(topo.boundary_loops) == 1
    (loop,) = topo.boundary_loops
    assert len(loop) == 2 * (4 + 3)
    assert loop_area(V, loop) == pytest.approx(12.0)  # counter-clockwise: positive


def test_topology_of_an_annulus():
    V, F = annulus(n=12, rings=2)
    topo = mesh_topology(F, len(V), V=V)
    check_topology(V, F, topo)
    assert len(V) - topo.n_edges + len(F) == 0
    outer, inner = topo.boundary_loops
    assert loop_area(V, outer) > 0 > loop_area(V, inner)
    assert set(outer.tolist()) == set(range(24, 36))
    assert set(inner.tolist()) == set(range(12))


def test_topology_loops_by_length_without_vertices():
    V, F = annulus(n=12, rings=1)
    # Without V, loops are in the stand-in order: most vertices first, then by their first vertex.
    topo = mesh_topology(F, len(V))
    assert [int(loop[0]) for loop in topo.boundary_loops] == [0, 12]
    # A 3 by 3 grid without its middle square: the outer loop (12) is longer than the hole (4).
    V, F = grid(3, 3)
    F = np.delete(F, [8, 9], axis=0)
    topo = mesh_topology(F, len(V))
    check_topology(V, F, topo)
    assert [len(loop) for loop in topo.boundary_loops] == [12, 4]
    np.testing.assert_array_equal(topo.boundary_loops[1], [5, 9, 10, 6])  # clockwise
    assert loop_area(V, topo.boundary_loops[1]) == pytest.approx(-1.0)


def star_hole_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A 4-point square with a thin 8-armed star hole of 64 points: the hole's loop is the longer
    one (64 vertices against 4), the square's the one enclosing the larger area."""
    from jaxinterp.inputs import mesh_from_outline, star_outline

    square = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])
    mesh = mesh_from_outline(square, [0.5 * star_outline(8, 0.2, 64)], quality=False, max_area=100)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def test_outer_loop_is_the_largest_area_not_the_longest_loop():
    import jaxinterp as ji
    from jaxinterp.geometry import connectivity

    V, F = star_hole_mesh()
    topo = mesh_topology(F, len(V), V=V)
    check_topology(V, F, topo)
    outer, hole = topo.boundary_loops
    assert (len(outer), len(hole)) == (4, 64)  # the two rules disagree on this mesh
    assert loop_area(V, outer) == pytest.approx(16.0)  # the square, counter-clockwise
    assert loop_area(V, hole) < 0
    np.testing.assert_array_equal(Mesh(V, F).topology.boundary_loops[0], outer)
    # The frame's connectivity follows the same rule when the source is known...
    for conn in (connectivity(F, len(V), V), ji.Interpolator(V, 1.5 * V, F).conn):
        np.testing.assert_array_equal(np.asarray(conn.outer_loop), outer)
        assert set(np.asarray(conn.pins).tolist()) <= set(outer.tolist())
        np.testing.assert_array_equal(np.asarray(conn.boundary)[:4], outer)
    # ... and without positions the loops are in the stand-in order, most vertices first.
    assert [len(loop) for loop in mesh_topology(F, len(V)).boundary_loops] == [64, 4]
    assert np.asarray(connectivity(F, len(V)).outer_loop).shape == (64,)


def test_topology_of_a_clockwise_mesh_after_validation():
    V, F = grid(3, 3)
    V, F = validate_mesh(V, F[:, [0, 2, 1]])
    check_topology(V, F, mesh_topology(F, len(V), V=V))


def test_mesh_topology_is_cached():
    mesh = Mesh(*annulus())
    assert mesh.topology is mesh.topology
    assert len(mesh.topology.boundary_loops) == 2


def test_mesh_topology_refuses_unvalidated_faces():
    V, F = grid()
    G = F.copy()
    G[0] = G[0, [0, 2, 1]]
    with rejects("not consistently oriented"):
        mesh_topology(G, len(V))
    with rejects("more than two faces"):
        mesh_topology(np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]), 5)


def test_signed_areas():
    V, F = two_triangles()
    np.testing.assert_array_equal(signed_areas(V, F), [0.5, 0.5])
    np.testing.assert_array_equal(signed_areas(V, F[:, [0, 2, 1]]), [-0.5, -0.5])


# ------------------------------------------------------------------------------------------------
# Source/target pairs


def test_check_pair_accepts_a_valid_pair():
    V0, F = grid()
    angle = 0.3
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    V1 = 2.0 * V0 @ R.T + 1.0
    V1[7] += 0.05
    W0, W1, G = check_pair(V0, V1, F[:, [0, 2, 1]])
    np.testing.assert_array_equal(G, F)  # oriented by the source
    np.testing.assert_array_equal(W0, V0)
    np.testing.assert_array_equal(W1, V1)
    assert G.dtype == np.int32 and W1.dtype == np.float64


def test_check_pair_accepts_constant_z_target():
    V0, F = grid()
    V1 = np.concatenate([V0, np.ones((len(V0), 1))], axis=1)
    np.testing.assert_array_equal(check_pair(V0, V1, F)[1], V0)


def test_check_pair_refuses_flipped_faces():
    V0, F = grid()
    V1 = V0.copy()
    V1[6] = [2.5, 2.5]  # interior vertex pushed across its neighbours
    areas = signed_areas(V1, F)
    bad = np.flatnonzero(areas <= 0)
    assert bad.size > 0
    message = rf"V1: {bad.size} faces are flipped or degenerate in the target \({bad.size} flipped"
    with rejects(message + r".*logarithm.*Jacobian does not exist: faces \[" + str(bad[0])):
        check_pair(V0, V1, F)


def test_check_pair_refuses_mirrored_target():
    V0, F = grid()
    with rejects(r"24 faces are flipped.*\(24 in total\)"):
        check_pair(V0, V0 * [-1.0, 1.0], F)


def test_check_pair_refuses_degenerate_target_faces():
    V0, F = grid()
    V1 = V0.copy()
    V1[1] = V1[0]  # face 0, (0, 1, 6), collapses; the others keep a positive area
    assert np.all(signed_areas(V1, F)[1:] > 0)
    with rejects(r"flipped or degenerate in the target \(0 flipped, 1 degenerate.*faces \[0\]"):
        check_pair(V0, V1, F)


def test_check_pair_refuses_a_bad_source():
    V0, F = grid()
    V0[2, 0] = np.nan
    with rejects(r"^V0: .*NaN or Inf.*\[2\]"):
        check_pair(V0, V0, F)


def test_check_pair_refuses_mismatched_target():
    V0, F = grid()
    with rejects(r"^target: the target has 19 vertices but the source source has 20"):
        check_pair(V0, V0[:-1], F, names=("source", "target"))
    V1 = V0.copy()
    V1[4, 1] = np.inf
    with rejects(r"^V1: .*NaN or Inf.*\[4\]"):
        check_pair(V0, V1, F)
    V3 = np.concatenate([V0, V0[:, :1]], axis=1)
    with rejects(r"^V1: the mesh is not planar"):
        check_pair(V0, V3, F)


def test_check_same_faces():
    _, F = grid()
    check_same_faces(F, F.copy())
    G = F.copy()
    G[[3, 9]] = G[[3, 9]][:, [1, 2, 0]]  # a rotation of a row is a difference too
    with rejects(
        r"source and target do not share connectivity: 2 faces of 24 differ: faces \[3, 9\]"
    ):
        check_same_faces(F, G)
    with rejects(r"do not share connectivity: source has 24 faces, target has 23"):
        check_same_faces(F, F[:-1])


# ------------------------------------------------------------------------------------------------
# Connectivity alone


def test_validate_faces_accepts_consistent_faces_either_way():
    V, F = grid()
    G = validate_faces(F, len(V))
    assert G.dtype == np.int32
    np.testing.assert_array_equal(G, F)
    np.testing.assert_array_equal(validate_faces(F[:, [0, 2, 1]], len(V)), F[:, [0, 2, 1]])


def test_validate_faces_refuses_inconsistent_orientation():
    V, F = grid()
    F[5] = F[5, [0, 2, 1]]
    with rejects(r"^faces: inconsistent orientation \(3 interior edges.*faces \[2, 4, 5, 12\]"):
        validate_faces(F, len(V))


def test_validate_faces_runs_the_combinatorial_checks():
    V, F = grid()
    with rejects(r"unreferenced vertex .*\[20\]"):
        validate_faces(F, len(V) + 1)
    with rejects(r"out of range \[0, 19\)"):
        validate_faces(F, len(V) - 1)
