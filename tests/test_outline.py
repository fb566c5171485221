"""Meshes from outlines (`mesh_from_outline`) and the built-in outlines (`demo_mesh`)."""

import numpy as np
import pytest

from jaxinterp.geometry import Mesh, signed_areas
from jaxinterp.geometry._topology import polygon_area
from jaxinterp.inputs._outline import demo_mesh, mesh_from_outline
from jaxinterp.inputs._polygon import first_crossing, polygon_centroid
from jaxinterp.inputs._shapes import blob_outline, figure_outline, star_outline

OUTLINES = {"figure": figure_outline, "star": star_outline, "blob": blob_outline}
SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
INNER = np.array([[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]])


def _check_disk(mesh: Mesh) -> None:
    assert np.all(signed_areas(mesh.vertices, mesh.faces) > 0)
    assert len(mesh.topology.boundary_loops) == 1


@pytest.mark.parametrize("name", sorted(OUTLINES))
@pytest.mark.parametrize("n", [None, 24, 97, 400, 1500])
def test_outline_is_simple_ccw_centred_area_pi(name, n):
    P = OUTLINES[name]() if n is None else OUTLINES[name](n=n)
    if n is not None:
        assert P.shape == (n, 2)
    assert P.dtype == np.float64
    assert first_crossing([P]) is None
    np.testing.assert_allclose(polygon_area(P), np.pi, rtol=1e-12)
    np.testing.assert_allclose(polygon_centroid(P), 0.0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(OUTLINES))
def test_default_outline_mesh_has_about_1000_faces(name):
    mesh = mesh_from_outline(OUTLINES[name]())
    _check_disk(mesh)
    assert 800 <= mesh.n_faces <= 1250, mesh.n_faces
    np.testing.assert_allclose(signed_areas(mesh.vertices, mesh.faces).sum(), np.pi, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(OUTLINES))
@pytest.mark.parametrize("n_faces", [200, 1000, 4000])
def test_demo_mesh_face_count(name, n_faces):
    mesh = demo_mesh(name, n_faces=n_faces)
    _check_disk(mesh)
    assert abs(mesh.n_faces / n_faces - 1) < 0.1, (mesh.n_faces, n_faces)
    np.testing.assert_allclose(signed_areas(mesh.vertices, mesh.faces).sum(), np.pi, rtol=1e-12)


def test_demo_mesh_refuses_unknown_name():
    with pytest.raises(ValueError, match="name"):
        demo_mesh("teapot")


def test_star_keeps_its_corners_and_arms():
    P = star_outline(n_arms=7, inner=0.4, n=140)
    r = np.linalg.norm(P, axis=1)
    tips = np.isclose(r, r.max(), rtol=1e-12)
    assert np.count_nonzero(tips) == 7
    assert np.argmax(P[:, 1]) == 0  # one tip points up
    with pytest.raises(ValueError, match="inner"):
        star_outline(inner=0.0)
    with pytest.raises(ValueError, match="n_arms"):
        star_outline(n_arms=1)


def test_clockwise_outline_and_min_angle():
    mesh = mesh_from_outline(SQUARE[::-1], max_area=0.01, min_angle=32.0)
    assert np.all(signed_areas(mesh.vertices, mesh.faces) > 0)
    np.testing.assert_allclose(signed_areas(mesh.vertices, mesh.faces).sum(), 4.0, rtol=1e-12)
    P = mesh.vertices[mesh.faces]
    e = np.linalg.norm(np.roll(P, -1, axis=1) - P, axis=-1)  # e[:, c]: edge from c to c+1
    a, b, c = e[:, 1], e[:, 2], e[:, 0]  # opposite corners 0, 1, 2
    cos = np.stack([(b**2 + c**2 - a**2) / (2 * b * c), (a**2 + c**2 - b**2) / (2 * a * c)], axis=1)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).min() >= 32.0 - 1e-6


def test_repeated_closing_point_is_dropped():
    mesh = mesh_from_outline(np.vstack([SQUARE, SQUARE[:1]]), max_area=0.1)
    np.testing.assert_allclose(signed_areas(mesh.vertices, mesh.faces).sum(), 4.0, rtol=1e-12)


def test_square_with_square_hole():
    for hole in (INNER, INNER[::-1]):
        mesh = mesh_from_outline(SQUARE, [hole], max_area=0.005)
        areas = signed_areas(mesh.vertices, mesh.faces)
        assert np.all(areas > 0)
        np.testing.assert_allclose(areas.sum(), 4.0 - 1.0, rtol=1e-12)
        loops = mesh.topology.boundary_loops
        assert len(loops) == 2
        np.testing.assert_allclose(polygon_area(mesh.vertices[loops[0]]), 4.0, rtol=1e-12)
        np.testing.assert_allclose(polygon_area(mesh.vertices[loops[1]]), -1.0, rtol=1e-12)
        # no face inside the hole
        centroids = mesh.vertices[mesh.faces].mean(axis=1)
        assert not np.any(np.all((centroids > 0.5) & (centroids < 1.5), axis=1))


def test_nonconvex_holes():
    outer = 3 * blob_outline(200)
    holes = [0.5 * star_outline(n=60) + [-1.2, 0.3], 0.4 * figure_outline(80) + [1.3, 0.0]]
    mesh = mesh_from_outline(outer, holes)
    areas = signed_areas(mesh.vertices, mesh.faces)
    assert np.all(areas > 0)
    assert len(mesh.topology.boundary_loops) == 3
    expected = 9 * np.pi - 0.25 * np.pi - 0.16 * np.pi
    np.testing.assert_allclose(areas.sum(), expected, rtol=1e-12)


@pytest.mark.parametrize(
    ("polygon", "match"),
    [
        (np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]), "not simple"),  # bow-tie
        (np.array([[0.0, 0.0], [1.0, 0.0]]), "at least 3"),
        (np.array([[0.0, 0.0], [1.0, 0.0], [np.nan, 1.0]]), "non-finite"),
        (np.array([[0.0, 0.0], [1.0, 0.0], [np.inf, 1.0]]), "non-finite"),
        (np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), "not simple|zero area"),  # collinear
        (np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), "repeats a point"),
        # a vertex touching a non-adjacent edge
        (np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [1.0, 0.0], [0.0, 2.0]]), "not simple"),
        # a spike folding back onto the previous edge
        (np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [1.0, 1.0]]), "not simple"),
        # a figure eight made of two squares sharing a vertex
        (
            np.array([[0, 0], [1, 0], [1, 1], [2, 1], [2, 2], [1, 2], [1, 1], [0, 1.0]]),
            "not simple",
        ),
        (np.zeros((3, 3)), "shape"),
    ],
)
def test_bad_polygons_refused(polygon, match):
    with pytest.raises(ValueError, match=match):
        mesh_from_outline(polygon)


def test_self_intersecting_builtin_scaled_copy_refused():
    P = figure_outline(200)
    Q = P.copy()
    Q[50] = Q[150]  # pull one point across the figure
    with pytest.raises(ValueError, match="not simple"):
        mesh_from_outline(Q)


def test_bad_holes_refused():
    with pytest.raises(ValueError, match="not inside"):
        mesh_from_outline(SQUARE, [INNER + 5.0])
    with pytest.raises(ValueError, match="not simple"):
        mesh_from_outline(SQUARE, [INNER + [1.0, 0.0]])  # crosses the outer boundary
    with pytest.raises(ValueError, match="not simple"):
        mesh_from_outline(SQUARE, [INNER, INNER + [0.2, 0.2]])  # two holes overlap
    with pytest.raises(ValueError, match="inside"):
        mesh_from_outline(4 * SQUARE, [4 * INNER, 2 * INNER + 2.0])  # nested
    with pytest.raises(ValueError, match="holes"):
        mesh_from_outline(SQUARE, INNER)  # one array, not a sequence of them


def test_bad_options_refused():
    with pytest.raises(ValueError, match="max_area"):
        mesh_from_outline(SQUARE, max_area=-1.0)
    with pytest.raises(ValueError, match="max_area"):
        mesh_from_outline(SQUARE, max_area=1e-12)
    with pytest.raises(ValueError, match="min_angle"):
        mesh_from_outline(SQUARE, min_angle=40.0)


def test_demo_mesh_small_area_bound_is_honoured():
    # A bound below 1e-4 once reached Triangle in exponent notation ("a4.9e-05"), which it reads
    # as "a4.9" followed by other switches: far too few faces.
    mesh = demo_mesh("blob", n_faces=60000)
    assert abs(mesh.n_faces / 60000 - 1) < 0.1
