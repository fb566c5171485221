"""Target generators: Tutte's embedding and Cauchy-coordinate cage deformations."""

import numpy as np
import pytest
from conftest import data_path

from jaxinterp.deform import cage_around, cauchy, cauchy_coordinates, tutte
from jaxinterp.geometry import mesh_topology, signed_areas
from jaxinterp.inputs._outline import demo_mesh, mesh_from_outline


def _load_woody():
    from jaxinterp.inputs._io import load_mesh

    mesh = load_mesh(data_path("planar", "woody.obj"))
    return mesh.vertices, mesh.faces


def _conformal_distortion(V0, V1, F):
    """Per-face `K = s1 / s2` of the piecewise linear map `V0 -> V1` (NumPy, independent)."""
    E0 = np.stack([V0[F[:, 1]] - V0[F[:, 0]], V0[F[:, 2]] - V0[F[:, 0]]], axis=-1)
    E1 = np.stack([V1[F[:, 1]] - V1[F[:, 0]], V1[F[:, 2]] - V1[F[:, 0]]], axis=-1)
    J = E1 @ np.linalg.inv(E0)
    s = np.linalg.svd(J, compute_uv=False)
    return s[:, 0] / s[:, 1]


# --------------------------------------------------------------------------------------------------
# Tutte


def _check_tutte(V, F, U, radius):
    topo = mesh_topology(F, len(V), V=V)
    areas = signed_areas(V, F)
    center = np.sum(areas[:, None] * V[F].mean(axis=1), axis=0) / areas.sum()
    loop = topo.boundary_loops[0]
    # boundary on the circle
    np.testing.assert_allclose(np.linalg.norm(U[loop] - center, axis=1), radius, rtol=1e-12)
    # boundary by arc length, counter-clockwise
    P = V[loop]
    seg = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)  # seg[k] = |P[k+1] - P[k]|
    ang = np.unwrap(np.arctan2(U[loop, 1] - center[1], U[loop, 0] - center[0]))
    np.testing.assert_allclose(np.diff(ang), 2 * np.pi * seg[:-1] / seg.sum(), atol=1e-12)
    # interior vertices are the average of their neighbours
    E = topo.edges
    n = len(V)
    sums = np.zeros_like(U)
    np.add.at(sums, E[:, 0], U[E[:, 1]])
    np.add.at(sums, E[:, 1], U[E[:, 0]])
    deg = np.bincount(E.ravel(), minlength=n)
    interior = ~topo.is_boundary_vertex
    err = np.abs(U[interior] - sums[interior] / deg[interior, None]).max()
    assert err <= 1e-10 * radius, err
    # no flips
    assert np.all(signed_areas(U, F) > 0)


def test_tutte_on_generated_mesh():
    mesh = demo_mesh("figure", 800)
    V, F = mesh.vertices, mesh.faces
    U = tutte(V, F)
    area = signed_areas(V, F).sum()
    r = np.sqrt(area / np.pi)
    _check_tutte(V, F, U, r)
    np.testing.assert_allclose(np.pi * r**2, area, rtol=1e-12)  # the circle has the mesh's area
    # the paper's unit circle
    _check_tutte(V, F, tutte(V, F, radius=1.0), 1.0)


def test_tutte_on_woody():
    V, F = _load_woody()
    U = tutte(V, F)
    r = np.sqrt(signed_areas(V, F).sum() / np.pi)
    _check_tutte(V, F, U, r)
    U1 = tutte(V, F[:, ::-1], radius=1.0)  # clockwise faces are oriented by V
    _check_tutte(V, F, U1, 1.0)


def test_tutte_does_not_depend_on_vertex_order(rng):
    mesh = demo_mesh("blob", 400)
    V, F = mesh.vertices, mesh.faces
    perm = rng.permutation(len(V))  # V2[k] = V[perm[k]]
    inv = np.argsort(perm)
    U = tutte(V, F)
    U2 = tutte(V[perm], inv[F])
    np.testing.assert_allclose(U2, U[perm], atol=1e-12)


def test_tutte_refuses_holes_and_bad_radius():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    hole = np.array([[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]])
    mesh = mesh_from_outline(square, [hole], max_area=0.05)
    with pytest.raises(ValueError, match="2 boundary loops"):
        tutte(mesh.vertices, mesh.faces)
    disk = demo_mesh("blob", 100)
    for radius in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="radius"):
            tutte(disk.vertices, disk.faces, radius=radius)


def test_tutte_single_triangle_and_no_interior():
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    F = np.array([[0, 1, 2], [1, 3, 2]])
    U = tutte(V, F)  # no interior vertex: the boundary only
    assert np.all(signed_areas(U, F) > 0)


# --------------------------------------------------------------------------------------------------
# Cauchy coordinates


@pytest.fixture(scope="module")
def fine():
    mesh = demo_mesh("figure", 1500)
    return mesh.vertices, mesh.faces


def test_cauchy_coordinates_reproduce_linear_functions(fine):
    V, _ = fine
    for cage in (cage_around(V, 16), cage_around(V, 7, margin=0.3)[::-1]):
        C = cauchy_coordinates(cage, V)
        assert C.shape == (len(V), len(cage)) and C.dtype == np.complex128
        w = cage[:, 0] + 1j * cage[:, 1]
        z = V[:, 0] + 1j * V[:, 1]
        np.testing.assert_allclose(C.sum(axis=1), 1.0, atol=1e-12)
        np.testing.assert_allclose(C @ w, z, atol=1e-12)


def test_cauchy_coordinates_nonconvex_cage():
    # a star-shaped, non-convex cage: the branch of each logarithm matters
    theta = 2 * np.pi * np.arange(10) / 10
    r = np.where(np.arange(10) % 2 == 0, 2.0, 0.8)
    cage = r[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=1)
    rho = np.linspace(0.0, 0.75, 6)
    phi = np.linspace(0, 2 * np.pi, 13)
    pts = (rho[:, None, None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)).reshape(-1, 2)
    pts = np.vstack([pts, [[1.7, 0.05], [1.9, 0.0]]])  # inside a tip
    C = cauchy_coordinates(cage, pts)
    w = cage[:, 0] + 1j * cage[:, 1]
    np.testing.assert_allclose(C.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(C @ w, pts[:, 0] + 1j * pts[:, 1], atol=1e-12)
    with pytest.raises(ValueError, match="outside"):
        cauchy_coordinates(cage, [[1.0, 0.5]])  # in a notch between two tips


def test_cauchy_identity_and_similarity(fine):
    V, F = fine
    cage = cage_around(V, 16)
    np.testing.assert_allclose(cauchy(V, cage, cage, F=F), V, atol=1e-10)
    a, b = 0.7 * np.exp(0.9j), 0.3 - 1.1j
    w = cage[:, 0] + 1j * cage[:, 1]
    aw = a * w + b
    U = cauchy(V, cage, np.stack([aw.real, aw.imag], axis=1), F=F)
    az = a * (V[:, 0] + 1j * V[:, 1]) + b
    np.testing.assert_allclose(U, np.stack([az.real, az.imag], axis=1), atol=1e-10)
    # a clockwise cage (and new cage) gives the same map
    U_cw = cauchy(V, cage[::-1], np.stack([aw.real, aw.imag], axis=1)[::-1])
    np.testing.assert_allclose(U_cw, U, atol=1e-10)


def test_cauchy_does_not_reproduce_general_affine_maps(fine):
    V, _ = fine
    cage = cage_around(V, 16)
    M = np.array([[1.5, 0.4], [0.0, 0.7]])  # not a similarity: not holomorphic
    U = cauchy(V, cage, cage @ M.T)
    err = np.abs(U - V @ M.T).max() / np.abs(V).max()
    assert err > 0.05, err


def test_cauchy_is_conformal_and_converges():
    max_k = []
    for n_faces in (1000, 4000):
        mesh = demo_mesh("figure", n_faces)
        V, F = mesh.vertices, mesh.faces
        cage = cage_around(V, 16)
        theta = np.arctan2(cage[:, 1], cage[:, 0])
        new = cage * (1 + 0.3 * np.cos(2 * theta))[:, None]
        new[:, 0] += 0.3 * np.sin(3 * theta)
        U = cauchy(V, cage, new, F=F)
        K = _conformal_distortion(V, U, F)
        # the map is far from a similarity, yet conformal up to discretization
        D = signed_areas(U, F) / signed_areas(V, F)
        assert D.max() / D.min() > 2.0
        print(f"Cauchy deformation, {len(F)} faces: max K - 1 = {K.max() - 1:.4g}")
        max_k.append(K.max() - 1)
    assert max_k[1] < 0.05
    assert max_k[1] < 0.7 * max_k[0]


def test_cauchy_refusals(fine):
    V, F = fine
    cage = cage_around(V, 12)
    with pytest.raises(ValueError, match=r"1 point\(s\) lie outside"):
        cauchy(np.vstack([V, [[50.0, 0.0]]]), cage, cage)
    with pytest.raises(ValueError, match="on the cage"):
        cauchy_coordinates(cage, np.vstack([V[:3], cage[3:4], 0.5 * (cage[:1] + cage[1:2])]))
    with pytest.raises(ValueError, match="new_cage"):
        cauchy(V, cage, cage[:-1])
    bowtie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="simple"):
        cauchy_coordinates(bowtie, [[0.5, 0.25]])
    # reflecting the cage folds the map: flipped faces are reported when F is given
    with pytest.raises(ValueError, match="flips or collapses"):
        cauchy(V, cage, cage * [1.0, -1.0], F=F)


def test_cage_around_encloses(fine):
    V, _ = fine
    for n in (3, 8, 32):
        cage = cage_around(V, n, margin=0.05)
        assert cage.shape == (n, 2)
        C = cauchy_coordinates(cage, V)  # raises if any point were outside
        assert C.shape == (len(V), n)
    with pytest.raises(ValueError, match="n"):
        cage_around(V, 2)
    with pytest.raises(ValueError, match="margin"):
        cage_around(V, 8, margin=0.0)
