"""Flattening disk-topology 3D surfaces into planar meshes with the package's own LSCM."""

import warnings

import numpy as np
import pytest
from conftest import data_path
from meshes import _grid, area_centroid, bbox_diagonal, grid, signed_areas

import jaxinterp as ji
from jaxinterp.geometry import mesh_topology
from jaxinterp.inputs._descent import (
    DistortionEnergy,
    _reference_gradients,
    _signed_svd,
)
from jaxinterp.inputs._flatten import flatten, flatten_file, isometric_soup
from jaxinterp.inputs._injective import BoundaryBarrier, _boundary_crossings, _isometric_soup_np


def _areas_3d(V, F):
    X = np.asarray(V, dtype=np.float64)[F]
    return 0.5 * np.linalg.norm(np.cross(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]), axis=1)


def _rigid_fit_error(A, B):
    """Max distance between `B` and the best rigid motion (Procrustes, no reflection) of `A`,
    and the best similarity's scale."""
    a, b = A - A.mean(axis=0), B - B.mean(axis=0)
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    c = np.vdot(za, zb)  # sum conj(a) b: the best similarity is z -> (c / |a|^2) z
    scale = abs(c) / np.vdot(za, za).real
    rot = c / abs(c)
    fit = rot * za
    return float(np.max(np.abs(fit - zb))), float(scale)


def _pins_positions_igl(V, F, mesh_pins, X):
    """`igl.lscm` with the same two pins at the positions `flatten` gave them."""
    igl = pytest.importorskip("igl")
    b = np.asarray(mesh_pins, dtype=np.int64)
    uv, _ = igl.lscm(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64), b, X[b])
    return uv


def _pins(F, n):
    loop = mesh_topology(np.asarray(F), n).boundary_loops
    outer = max(loop, key=len)
    return np.array([outer[0], outer[len(outer) // 2]])


# --------------------------------------------------------------------------------------------------
# real surfaces


def test_flatten_spothead_is_valid_and_interpolates():
    V, F = ji.load_mesh_raw(data_path("surfaces", "spothead.obj"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # LSCM is flip-free here: no fallback, no warning
        mesh = flatten(V, F)
    assert isinstance(mesh, ji.Mesh)
    assert mesh.n_vertices == len(V) and np.array_equal(mesh.faces, F)  # nothing removed
    areas = signed_areas(mesh.vertices, mesh.faces)
    assert np.all(areas > 0)
    np.testing.assert_allclose(areas.sum(), _areas_3d(V, F).sum(), rtol=1e-12)
    assert np.abs(area_centroid(mesh.vertices, mesh.faces)).max() <= 1e-12 * bbox_diagonal(V)
    # the same minimizer as libigl's LSCM with the same pins (a direct solve)
    uv = _pins_positions_igl(V, F, _pins(F, len(V)), mesh.vertices)
    assert np.abs(uv - mesh.vertices).max() <= 1e-7 * bbox_diagonal(mesh.vertices)
    # a valid interpolation input: Tutte's embedding of it as the target
    V1 = ji.deform.tutte(mesh.vertices, mesh.faces)
    interp = ji.Interpolator(mesh.vertices, V1, mesh.faces, blend="log", realize="lscm")
    Vt = np.asarray(interp(0.5))
    assert np.all(np.isfinite(Vt)) and Vt.shape == mesh.vertices.shape


def test_flatten_file_matches_flatten():
    path = data_path("surfaces", "spothead.obj")
    V, F = ji.load_mesh_raw(path)
    X = flatten(V, F).vertices
    np.testing.assert_array_equal(flatten_file(path).vertices, X)
    np.testing.assert_array_equal(flatten(V, F, method="lscm").vertices, X)  # "auto" is LSCM here


def _conformal_distortion(V3, F, X):
    """Per-face `K = s1 / s2` of the map from the 3D triangles to `X`, and the face areas."""
    P = _isometric_soup_np(np.asarray(V3, dtype=np.float64)[F])
    g, area = _reference_gradients(P)
    s1, s2, _, _ = _signed_svd(np.swapaxes(X[F], 1, 2) @ g)
    return s1 / s2, area


def test_flatten_camel_is_refused_by_lscm():
    """LSCM is not injective: on camel_b its flattening flips boundary faces at the feet (the
    conformal factor there is ~1e-5), whichever two boundary vertices are pinned. libigl's LSCM
    with the same pins flips the same faces, so the refusal is LSCM's, not a bug."""
    V, F = ji.load_mesh_raw(data_path("surfaces", "camel_b.obj"))
    with pytest.raises(ValueError, match=r"flipped") as info:
        flatten(V, F, method="lscm")
    count = int(str(info.value).split(" has ")[1].split()[0])
    assert count == 8
    igl = pytest.importorskip("igl")
    b = _pins(F, len(V)).astype(np.int64)
    uv, _ = igl.lscm(V, F.astype(np.int64), b, np.array([[0.0, 0.0], [1.0, 0.0]]))
    assert int(np.sum(signed_areas(uv, F) <= 0)) == count


def test_flatten_camel_falls_back_to_an_injective_embedding():
    """`method="auto"` warns with LSCM's flip count and returns the injective method's result:
    flip-free, its boundary a simple polygon (an embedding), the 3D area, moderate conformal
    distortion (max K ~3.2, area-weighted mean ~1.14; LSCM's own is unusable there)."""
    V, F = ji.load_mesh_raw(data_path("surfaces", "camel_b.obj"))
    with pytest.warns(UserWarning, match=r"LSCM flips 8 face\(s\).*injective method"):
        mesh = flatten(V, F)
    X, Fm = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    assert np.array_equal(Fm, F) and X.shape == (len(V), 2)
    areas = signed_areas(X, F)
    assert np.all(areas > 0)
    loop = mesh_topology(np.asarray(F), len(V)).boundary_loops[0]
    assert _boundary_crossings(X, np.asarray(loop)) == 0
    np.testing.assert_allclose(areas.sum(), _areas_3d(V, F).sum(), rtol=1e-12)
    assert np.abs(area_centroid(X, F)).max() <= 1e-12 * bbox_diagonal(V)
    K, area = _conformal_distortion(V, F, X)
    assert K.max() < 4.0, K.max()
    assert np.sum(K * area) / area.sum() < 1.2
    # `method="injective"` is the same computation, without the LSCM try or the warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(flatten(V, F, method="injective").vertices, X)


# --------------------------------------------------------------------------------------------------
# exact cases


def _lift(V2, R=None, shift=(0.0, 0.0, 0.0)):
    V3 = np.concatenate([V2, np.zeros((len(V2), 1))], axis=1)
    if R is not None:
        V3 = V3 @ R.T
    return V3 + np.asarray(shift)


def _random_rotation(rng):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q * np.sign(np.linalg.det(Q))


@pytest.mark.parametrize("source", ["grid", "figure", "woody"])
def test_planar_mesh_flattens_to_itself(source, rng):
    if source == "grid":
        V, F = grid(8)
    elif source == "figure":
        m = ji.demo_mesh("figure", 400)
        V, F = m.vertices, m.faces
    else:
        m = ji.load_mesh(data_path("planar", "woody.obj"))
        V, F = m.vertices, m.faces
    tol = 1e-8 * bbox_diagonal(V)
    for V3 in (_lift(V), _lift(V, _random_rotation(rng), (3.0, -1.0, 2.0))):
        X = flatten(V3, F).vertices
        err, scale = _rigid_fit_error(V, X)
        assert err <= tol, err
        assert abs(scale - 1) <= 1e-9
    # (V, 2) input is read as z = 0
    err, _ = _rigid_fit_error(V, flatten(V, F).vertices)
    assert err <= tol


@pytest.mark.parametrize("source", ["grid", "figure"])
def test_injective_method_flattens_a_planar_mesh_to_itself(source, rng):
    """The symmetric Dirichlet energy is minimal (zero) at an isometry, and Newton from Tutte's
    embedding gets there with the boundary free."""
    if source == "grid":
        V, F = grid(6)
    else:
        m = ji.demo_mesh("figure", 200)
        V, F = np.asarray(m.vertices), np.asarray(m.faces)
    X = flatten(_lift(V, _random_rotation(rng), (1.0, 2.0, 3.0)), F, method="injective").vertices
    err, scale = _rigid_fit_error(V, X)
    assert err <= 1e-8 * bbox_diagonal(V), err
    assert abs(scale - 1) <= 1e-9


def test_developable_cylinder_unrolls_exactly():
    """A grid rolled onto a cylinder along its rulings is exactly developable: it flattens to
    the rectangle grid whose column widths are the chords."""
    n_theta, n_z = 9, 5
    theta = np.linspace(0.0, 0.6 * np.pi, n_theta)
    z = np.linspace(0.0, 1.5, n_z)
    chord = 2 * np.sin(np.diff(theta) / 2)
    u = np.concatenate([[0.0], np.cumsum(chord)])
    flat, F = _grid(u, z)
    T, Z = np.meshgrid(theta, z, indexing="xy")
    V3 = np.stack([np.cos(T).ravel(), np.sin(T).ravel(), Z.ravel()], axis=1)
    # faces counter-clockwise in (u, z) are counter-clockwise seen from outside the cylinder
    X = flatten(V3, F).vertices
    err, scale = _rigid_fit_error(flat, X)
    assert err <= 1e-9 and abs(scale - 1) <= 1e-9


def test_isometric_soup_keeps_edge_lengths(rng):
    X = rng.normal(size=(20, 3, 3))
    P = np.asarray(isometric_soup(X))
    for c in range(3):
        d3 = np.linalg.norm(X[:, (c + 1) % 3] - X[:, c], axis=-1)
        d2 = np.linalg.norm(P[:, (c + 1) % 3] - P[:, c], axis=-1)
        np.testing.assert_allclose(d2, d3, rtol=1e-12)
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    assert np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0)  # counter-clockwise


def test_reversed_orientation_gives_the_mirror_image():
    m = ji.demo_mesh("blob", 200)
    V3 = _lift(m.vertices, _random_rotation(np.random.default_rng(3)))
    X = flatten(V3, m.faces).vertices
    Y = flatten(V3, m.faces[:, ::-1]).vertices
    assert np.all(signed_areas(Y, m.faces[:, ::-1]) > 0)
    err, _ = _rigid_fit_error(X * np.array([1.0, -1.0]), Y)
    assert err <= 1e-8 * bbox_diagonal(X)


# --------------------------------------------------------------------------------------------------
# refusals


def _octahedron():
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    )
    return V, F


def _torus(n=8, m=6, R=2.0, r=0.7):
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    u, v = 2 * np.pi * i / n, 2 * np.pi * j / m
    V = np.stack(
        [(R + r * np.cos(v)) * np.cos(u), (R + r * np.cos(v)) * np.sin(u), r * np.sin(v)], axis=-1
    ).reshape(-1, 3)
    idx = lambda a, b: (a % n) * m + (b % m)
    F = []
    for a in range(n):
        for b in range(m):
            F += [
                [idx(a, b), idx(a + 1, b), idx(a + 1, b + 1)],
                [idx(a, b), idx(a + 1, b + 1), idx(a, b + 1)],
            ]
    return V, np.array(F)


def test_refuses_closed_surface():
    with pytest.raises(ValueError, match="closed"):
        flatten(*_octahedron())


def test_refuses_several_boundary_loops():
    # an open tube: a cylinder all the way round has two boundary loops
    n, k = 12, 3
    theta = 2 * np.pi * np.arange(n) / n
    V = np.array([[np.cos(t), np.sin(t), z] for z in range(k) for t in theta])
    F = []
    for r in range(k - 1):
        for a in range(n):
            p, q = r * n + a, r * n + (a + 1) % n
            F += [[p, q, q + n], [p, q + n, p + n]]
    with pytest.raises(ValueError, match="2 boundary loops"):
        flatten(V, np.array(F))


def test_refuses_handles():
    V, F = _torus()
    with pytest.raises(ValueError, match="Euler characteristic"):
        flatten(V, F[1:])  # a torus with one face removed: one boundary loop, genus 1


def test_refuses_bad_input():
    V, F = _octahedron()
    with pytest.raises(ValueError, match="unknown method"):
        flatten(V, F[1:], method="tutte")
    F_open = F[1:]
    with pytest.raises(ValueError, match="unreferenced"):
        flatten(np.vstack([V, [[5.0, 5.0, 5.0]]]), F_open)  # nothing is removed silently
    with pytest.raises(ValueError, match="NaN"):
        flatten(np.where(np.arange(6)[:, None] == 2, np.nan, V), F_open)
    with pytest.raises(ValueError, match="shape"):
        flatten(V[:, :1], F_open)
    with pytest.raises(ValueError, match="out of range"):
        flatten(V, F_open + 1)
    W = V.copy()
    W[2] = 0.5 * (W[1] + W[4])  # face (2, 1, 4) collapses onto a segment
    with pytest.raises(ValueError, match="degenerate"):
        flatten(W, F_open)
    with pytest.raises(ValueError, match="orientation"):
        G = F_open.copy()
        G[0] = G[0, ::-1]
        flatten(V, G)


# --------------------------------------------------------------------------------------------------
# the injective method's boundary barrier (the descent engine: tests/test_descent.py)


def test_boundary_crossings_and_barrier(rng):
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    loop = np.arange(4)
    assert _boundary_crossings(square, loop) == 0
    assert _boundary_crossings(square[[0, 1, 3, 2]], loop) == 1  # a bow-tie
    # the barrier: zero when far, its gradient by finite differences when near
    V, F = grid(4)
    outer = mesh_topology(F, len(V), V).boundary_loops[0]
    inner = DistortionEnergy(V[F], F, len(V), arap=0.0, sd=1.0)
    energy = BoundaryBarrier(inner, np.asarray(outer), eps=0.5, weight=0.1)
    assert energy.value(V)[0] > 0  # opposite sides of the small grid are within eps
    far = BoundaryBarrier(inner, np.asarray(outer), eps=0.05, weight=0.1)
    assert far.value(V)[0] == inner.value(V)[0]
    X = V + 0.01 * rng.normal(size=V.shape)
    E, cache = energy.value(X)
    G = energy.gradient(cache).ravel()
    step = 1e-7
    for k in rng.choice(X.size, size=8, replace=False):
        dX = np.zeros(X.size)
        dX[k] = step
        num = energy.value(X + dX.reshape(X.shape))[0] - energy.value(X - dX.reshape(X.shape))[0]
        assert abs(num / (2 * step) - G[k]) <= 1e-5 * (1 + abs(G[k]))
