"""Tests of reading and writing OBJ and OFF files (`jaxinterp.inputs._io`)."""

import pathlib

import numpy as np
import pytest
from conftest import data_path
from meshes import square_cells as grid

from jaxinterp.geometry import Mesh, check_pair, check_same_faces, mesh_topology, signed_areas
from jaxinterp.inputs._io import MeshFormatError, load_mesh, load_mesh_raw, save_mesh

# ------------------------------------------------------------------------------------------------
# Local helpers


def noisy_grid(rng) -> tuple[np.ndarray, np.ndarray]:
    """A grid with full-precision, awkward coordinates (tiny, huge, negative zero)."""
    V, F = grid()
    V = (V + 0.2 * rng.random(V.shape)) * np.pi * 1e-3
    V[0] = [-0.0, 1e-300]
    V[-1] += [1e5, 1e5]
    return V, F


def write(tmp_path: pathlib.Path, name: str, text: str) -> pathlib.Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def bits(A: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(A, dtype=np.float64).view(np.int64)


SQUARE_OBJ = """\
# a unit square
mtllib square.mtl
o square
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
vt 0 0
vn 0 0 1
g faces
usemtl red
s off
f 1 2 3
f 1 3 4
"""


# ------------------------------------------------------------------------------------------------
# Round trips


@pytest.mark.parametrize("suffix", [".obj", ".off", ".OBJ", ".Off"])
def test_round_trip_is_bit_exact(tmp_path, rng, suffix):
    V, F = noisy_grid(rng)
    mesh = Mesh(V, F)
    path = tmp_path / f"mesh{suffix}"
    save_mesh(path, mesh)
    back = load_mesh(path)
    np.testing.assert_array_equal(bits(back.vertices), bits(mesh.vertices))
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert back == mesh
    V2, F2 = load_mesh_raw(path)
    assert V2.shape == (len(V), 3) and F2.dtype == np.int64
    np.testing.assert_array_equal(bits(V2[:, :2]), bits(V))
    assert np.all(V2[:, 2] == 0)


@pytest.mark.parametrize("suffix", [".obj", ".off"])
def test_raw_3d_round_trip_is_bit_exact(tmp_path, rng, suffix):
    V = rng.standard_normal((7, 3))
    F = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 0, 3]])
    path = tmp_path / f"surface{suffix}"
    save_mesh(path, V, F)
    V2, F2 = load_mesh_raw(path)
    np.testing.assert_array_equal(bits(V2), bits(V))
    np.testing.assert_array_equal(F2, F)


def test_save_is_atomic_and_overwrites(tmp_path, rng):
    V, F = noisy_grid(rng)
    path = tmp_path / "mesh.obj"
    path.write_text("old contents")
    save_mesh(path, V, F)
    assert [p.name for p in tmp_path.iterdir()] == ["mesh.obj"]  # no temporary file left
    np.testing.assert_array_equal(load_mesh(path).vertices, V)


def test_save_refuses_bad_arguments(tmp_path):
    V, F = grid()
    mesh = Mesh(V, F)
    with pytest.raises(ValueError, match="not a Mesh and faces"):
        save_mesh(tmp_path / "a.obj", mesh, F)
    with pytest.raises(ValueError, match="faces are required"):
        save_mesh(tmp_path / "a.obj", V)
    with pytest.raises(ValueError, match=r"out of range.*\[3\]"):
        save_mesh(tmp_path / "a.obj", V, np.where(np.arange(len(F))[:, None] == 3, 99, F))
    with pytest.raises(ValueError, match="unsupported mesh file type '.ply'"):
        save_mesh(tmp_path / "a.ply", mesh)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------------
# Reading OBJ


def test_obj_other_lines_are_ignored(tmp_path):
    mesh = load_mesh(write(tmp_path, "square.obj", SQUARE_OBJ))
    np.testing.assert_array_equal(mesh.vertices, [[0, 0], [1, 0], [1, 1], [0, 1]])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize(
    "faces",
    [
        "f 1/1 2/2 3/3\nf 1/1 3/3 4/4",
        "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1",
        "f 1//1 2//1 3//1\nf 1//1 3//1 4//1",
        "f -4 -3 -2\nf -4 -2 -1",
        "f -4/-4 -3/-3 -2/-2\nf 1 -2//1 4",
    ],
)
def test_obj_face_corner_forms(tmp_path, faces):
    text = "v 0 0\nv 1 0\nv 1 1\nv 0 1\n" + faces + "\n"
    V, F = load_mesh_raw(write(tmp_path, "m.obj", text))
    assert V.shape == (4, 2)
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3]])


def test_obj_relative_indices_count_from_the_current_line(tmp_path):
    text = "v 0 0\nv 1 0\nv 1 1\nf -3 -2 -1\nv 0 1\nf -4 -2 -1\n"
    _, F = load_mesh_raw(write(tmp_path, "m.obj", text))
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3]])


def test_obj_weight_and_comments(tmp_path):
    text = "v 0 0 0 1 # a weight\nv 1 0 0 1\nv 0 1 0 1\nf 1 2 3 # the face\n"
    V, F = load_mesh_raw(write(tmp_path, "m.obj", text))
    assert V.shape == (3, 3)
    np.testing.assert_array_equal(F, [[0, 1, 2]])


def test_obj_clockwise_faces_come_back_ccw(tmp_path):
    text = "v 0 0\nv 1 0\nv 1 1\nv 0 1\nf 1 3 2\nf 1 4 3\n"
    mesh = load_mesh(write(tmp_path, "m.obj", text))
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])


@pytest.mark.parametrize(
    "text, line, problem",
    [
        ("v 0 0\nv 1 0\nv 1 1\nv 0 1\nf 1 2 3 4\n", 5, "non-triangle face with 4 vertices"),
        ("v 0 0\nv 1 0\nv 1 1\n\nf 1 2\n", 5, "non-triangle face with 2 vertices"),
        ("v 0 0\nv 1 zero\nv 1 1\nf 1 2 3\n", 2, "'zero' is not a number"),
        ("v 0 0\nv 1\nv 1 1\nf 1 2 3\n", 2, "a vertex needs 2 to 4 coordinates"),
        ("v 0 0\nv 1 0\nv 1 1\nf 1 2 x\n", 4, "'x' is not an integer index"),
        ("v 0 0\nv 1 0\nv 1 1\nf 0 1 2\n", 4, "index 0: OBJ indices start at 1"),
        ("v 0 0\nv 1 0\nv 1 1\nf 1 2 3\nf 1 3 4\n", 5, "index 4 is out of range"),
        ("v 0 0\nv 1 0\nf -3 -2 -1\nv 1 1\n", 3, "relative face vertex index -3 is out of range"),
    ],
)
def test_malformed_obj(tmp_path, text, line, problem):
    path = write(tmp_path, "bad.obj", text)
    with pytest.raises(MeshFormatError, match=rf"bad\.obj, line {line}: .*{problem}") as info:
        load_mesh_raw(path)
    assert info.value.line == line and isinstance(info.value, ValueError)


def test_obj_invalid_mesh_names_the_file(tmp_path):
    text = "v 0 0 0\nv 1 0 0\nv 1 1 0.5\nf 1 2 3\n"
    with pytest.raises(ValueError, match=r"m\.obj: the mesh is not planar"):
        load_mesh(write(tmp_path, "m.obj", text))
    text = "v 0 0\nv 1 0\nv 2 0\nf 1 2 3\n"
    with pytest.raises(ValueError, match=r"m\.obj: 1 face is degenerate"):
        load_mesh(write(tmp_path, "m.obj", text))


def test_unsupported_suffix(tmp_path):
    with pytest.raises(ValueError, match=r"unsupported mesh file type '\.stl'"):
        load_mesh(write(tmp_path, "m.stl", SQUARE_OBJ))


# ------------------------------------------------------------------------------------------------
# Reading OFF


def test_off_forms(tmp_path):
    text = (
        "OFF # header\n# a comment\n4 2 5\n0 0 0\n1 0 0\n\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3 1 0 0\n"
    )
    mesh = load_mesh(write(tmp_path, "m.off", text))
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])
    text = "OFF 3 1 0\n0 0\n1 0\n0 1\n3 0 1 2\n"  # counts on the header line, 2D vertices
    V, F = load_mesh_raw(write(tmp_path, "n.off", text))
    assert V.shape == (3, 2)
    np.testing.assert_array_equal(F, [[0, 1, 2]])


@pytest.mark.parametrize(
    "text, line, problem",
    [
        ("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n", None, "truncated file: 4 vertices declared, 3 found"),
        ("OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", None, "2 faces declared, 1 found"),
        ("OFF\n", None, "truncated file: the counts line is missing"),
        ("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n", 7, "non-triangle face with 4"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n", 5, "'one' is not a number"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 x\n", 6, "non-integer token"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", 6, r"out of range \[0, 3\)"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n", 6, "declares 3 vertices but lists 2"),
        ("OFF\n3 x 0\n", 2, "expected the counts"),
        ("3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", 1, "must start with the header 'OFF'"),
        ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n", 7, "after the last declared face"),
    ],
)
def test_malformed_off(tmp_path, text, line, problem):
    path = write(tmp_path, "bad.off", text)
    where = rf"bad\.off, line {line}: " if line is not None else r"bad\.off: "
    with pytest.raises(MeshFormatError, match=where + ".*" + problem) as info:
        load_mesh(path)
    assert info.value.line == line


# ------------------------------------------------------------------------------------------------
# Truncated files, non-finite and out-of-range values, bad indices and counts


GRID_OBJ = (
    "v 0 0\nv 1 0\nv 2 0\nv 0 1\nv 1 1\nv 2 1\n"
    "f 1 2 5\nf 1 5 4\nf 2 3 6\nf 2 6 5\n"  # fmt: skip
)


@pytest.mark.parametrize(
    "cut, problem",
    [
        (GRID_OBJ.index("f 2 6 5") + 5, "non-triangle face with 2 vertices"),  # mid-face
        (GRID_OBJ.index("v 2 1") + 3, "a vertex needs 2 to 4 coordinates"),  # mid-vertex
        (GRID_OBJ.index("f 1 2 5"), "the mesh has no faces"),  # after the vertices
        (GRID_OBJ.index("f 2 3 6"), r"2 unreferenced vertices .*: vertices \[2, 5\]"),
    ],
    ids=["mid-face", "mid-vertex", "no-faces", "some-faces"],
)
def test_truncated_obj_is_refused(tmp_path, cut, problem):
    path = write(tmp_path, "cut.obj", GRID_OBJ[:cut])
    with pytest.raises(ValueError, match=r"cut\.obj.*" + problem):
        load_mesh(path)


@pytest.mark.parametrize("token", ["nan", "-inf", "1e400"])
def test_nan_and_inf_in_a_file_are_refused(tmp_path, token):
    path = write(tmp_path, "m.obj", GRID_OBJ.replace("v 1 1", f"v 1 {token}"))
    with pytest.raises(ValueError, match=r"m\.obj: 1 vertex has NaN or Inf coordinates.*\[4\]"):
        load_mesh(path)


@pytest.mark.parametrize(
    "text, problem",
    [
        (
            "v 0 0\nv 1e308 0\nv 0 1e308\nf 1 2 3\n",
            r"coordinates as large as 1e\+308 in magnitude are beyond the supported range"
            r" \(\|x\| <= 1e\+300.*vertices \[1, 2\]",
        ),
        (
            "v 0 0\nv 1e-305 0\nv 0 1e-305\nf 1 2 3\n",
            r"every coordinate is smaller than 1e-300 in magnitude \(the largest is 1e-305\)",
        ),
    ],
    ids=["1e308", "1e-305"],
)
def test_coordinates_beyond_the_supported_range_are_refused(tmp_path, text, problem):
    # Finite coordinates near the float64 limits: refused by name, not as "degenerate" (their
    # areas would overflow or underflow) and without a RuntimeWarning.
    import warnings

    path = write(tmp_path, "m.obj", text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"m\.obj: " + problem):
            load_mesh(path)


def test_off_negative_index_is_refused(tmp_path):
    path = write(tmp_path, "m.off", "OFF\n3 1 0\n0 0\n1 0\n0 1\n3 0 1 -1\n")
    with pytest.raises(MeshFormatError, match=r"m\.off, line 6: .*out of range \[0, 3\)"):
        load_mesh(path)


def test_off_negative_counts_are_refused(tmp_path):
    path = write(tmp_path, "m.off", "OFF\n-3 1 0\n")
    with pytest.raises(MeshFormatError, match=r"m\.off, line 2: negative counts -3 1"):
        load_mesh(path)


def test_obj_index_beyond_the_file_is_refused(tmp_path):
    path = write(tmp_path, "m.obj", "v 0 0\nv 1 0\nv 0 1\nf 1 2 9223372036854775807\n")
    with pytest.raises(MeshFormatError, match=r"m\.obj, line 4: .*out of range"):
        load_mesh(path)


def test_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "missing.obj")


# ------------------------------------------------------------------------------------------------
# Real meshes


PLANAR = ["arm", "gecko", "interactive_mouth", "pants", "woody", "worm"]


@pytest.mark.parametrize("name", PLANAR)
def test_real_planar_meshes_round_trip(tmp_path, name):
    path = data_path("planar", f"{name}.obj")
    mesh = load_mesh(path)
    V, F = load_mesh_raw(path)
    np.testing.assert_array_equal(bits(mesh.vertices), bits(V[:, :2]))
    assert np.all(signed_areas(mesh.vertices, mesh.faces) > 0)
    for suffix in (".obj", ".off"):
        out = tmp_path / f"{name}{suffix}"
        save_mesh(out, mesh)
        assert load_mesh(out) == mesh


def test_real_man_is_not_planar_until_z_is_dropped():
    path = data_path("planar", "man.obj")
    with pytest.raises(ValueError, match=r"man\.obj: the mesh is not planar"):
        load_mesh(path)
    V, F = load_mesh_raw(path)
    assert V.shape == (214, 3) and F.shape == (332, 3)
    mesh = Mesh(V[:, :2], F)
    # The data README: faces are clockwise once z is dropped, so every face comes back flipped.
    assert np.all(signed_areas(V[:, :2], F) < 0)
    np.testing.assert_array_equal(mesh.faces, F[:, [0, 2, 1]])


def test_real_annulus_has_two_boundary_loops():
    mesh = load_mesh(data_path("planar", "interactive_mouth.obj"))
    topo = mesh_topology(mesh.faces, mesh.n_vertices, V=mesh.vertices)
    assert len(topo.boundary_loops) == 2
    assert topo.n_vertices - topo.n_edges + topo.n_faces == 0


@pytest.mark.parametrize("name", ["giraffe", "horse", "elephant", "deer"])
def test_real_pairs_share_faces(name):
    V0, F0 = load_mesh_raw(data_path("pairs", f"{name}_rest.obj"))
    V1, F1 = load_mesh_raw(data_path("pairs", f"{name}_deformed.obj"))
    check_same_faces(F0, F1)
    W0, W1, F = check_pair(V0, V1, F0)
    assert np.all(signed_areas(W1, F) > 0)
