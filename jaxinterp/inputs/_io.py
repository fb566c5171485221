"""Reading and writing triangle meshes as OBJ and OFF files."""

import codecs
import os
import pathlib

import numpy as np
from jaxtyping import Float, Int

from ..geometry._mesh import Mesh, validate_mesh
from ._atomic import write_atomically

__all__ = ["MeshFormatError", "load_mesh", "load_mesh_raw", "save_mesh"]

_SUFFIXES = (".obj", ".off")


class MeshFormatError(ValueError):
    """A mesh file is malformed. The message names the file, the line and what is wrong.

    **Attributes:**

    - `path`: the file, or `None`.
    - `line`: the 1-based line number, or `None` when the problem is not on one line.
    """

    def __init__(self, message: str, *, path=None, line: int | None = None):
        super().__init__(message)
        self.path = path
        self.line = line


# No mesh has more vertices than this; larger indices would overflow int64.
_MAX_INDEX = 2**62


def _error(path, line: int | None, problem: str) -> MeshFormatError:
    where = f"{path}, line {line}" if line is not None else f"{path}"
    return MeshFormatError(f"{where}: {problem}", path=path, line=line)


def _suffix(path: pathlib.Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in _SUFFIXES:
        raise ValueError(
            f"{path}: unsupported mesh file type {path.suffix!r}; use .obj or .off"
            " (the suffix picks the format)"
        )
    return suffix


_WIDE_BOMS = {
    codecs.BOM_UTF32_LE: "UTF-32",
    codecs.BOM_UTF32_BE: "UTF-32",
    codecs.BOM_UTF16_LE: "UTF-16",
    codecs.BOM_UTF16_BE: "UTF-16",
}


def _read_lines(path: pathlib.Path) -> list[str]:
    """The file's lines, as UTF-8 text (a UTF-8 byte-order mark is skipped; bytes that are not
    UTF-8 become U+FFFD). A UTF-16 or UTF-32 file, or one holding NUL bytes (binary data), is
    refused as not a mesh file of its suffix."""
    data = path.read_bytes()
    kind = path.suffix.lower()[1:].upper()
    for bom, name in _WIDE_BOMS.items():  # UTF-32-LE's mark starts with UTF-16-LE's: 32 first
        if data.startswith(bom):
            raise _error(
                path, None, f"not an {kind} file: it is {name} text (save it as UTF-8 or ASCII)"
            )
    nul = data.find(b"\0")
    if nul >= 0:
        raise _error(
            path,
            data.count(b"\n", 0, nul) + 1,
            f"not an {kind} file: it holds a NUL byte (at byte {nul}): binary data, or UTF-16"
            " text without a byte-order mark",
        )
    return data.decode("utf-8-sig", errors="replace").splitlines()


def _floats(tokens: list[str], path, line: int, what: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise _error(path, line, f"{what}: {bad!r} is not a number") from None


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _stack_vertices(rows: list[list[float]], width: int) -> np.ndarray:
    if not rows:
        return np.zeros((0, width), dtype=np.float64)
    return np.array([r + [0.0] * (width - len(r)) for r in rows], dtype=np.float64)


def _read_obj(path: pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    vertices: list[list[float]] = []
    faces: list[list[int]] = []
    face_lines: list[int] = []  # for out-of-range forward references, checked at the end
    width = 2
    for lineno, raw in enumerate(_read_lines(path), start=1):
        text = raw.split("#", 1)[0]
        tokens = text.split()
        if not tokens:
            continue
        kind = tokens[0]
        if kind == "v":
            coords = tokens[1:]
            if not 2 <= len(coords) <= 4:
                raise _error(
                    path,
                    lineno,
                    f"a vertex needs 2 to 4 coordinates (x y [z [w]]), got {len(coords)}",
                )
            xyz = _floats(coords[:3], path, lineno, "vertex coordinate")
            _floats(coords[3:], path, lineno, "vertex weight")
            width = max(width, len(xyz))
            vertices.append(xyz)
        elif kind == "f":
            corners = tokens[1:]
            if len(corners) != 3:
                raise _error(
                    path,
                    lineno,
                    f"non-triangle face with {len(corners)} vertices; only triangles are"
                    " supported (triangulate the mesh first)",
                )
            n = len(vertices)
            face = []
            for corner in corners:
                index = corner.split("/", 1)[0]
                try:
                    i = int(index)
                except ValueError:
                    raise _error(
                        path, lineno, f"face vertex {corner!r} is not an integer index"
                    ) from None
                if i == 0:
                    raise _error(path, lineno, "face vertex index 0: OBJ indices start at 1")
                if abs(i) > _MAX_INDEX:
                    raise _error(path, lineno, f"face vertex index {i} is out of range")
                if i < 0:  # relative to the vertices read so far
                    if -i > n:
                        raise _error(
                            path,
                            lineno,
                            f"relative face vertex index {i} is out of range: only {n} vertices"
                            " come before this line",
                        )
                    i = n + i
                else:
                    i = i - 1
                face.append(i)
            faces.append(face)
            face_lines.append(lineno)
        # vt, vn, vp, o, g, s, usemtl, mtllib, l, p, ...: ignored
    if not faces:
        what = "" if vertices else "; not an OBJ file: it has no vertex ('v') lines either"
        raise _error(path, None, f"the mesh has no faces (no 'f' lines){what}")
    V = _stack_vertices(vertices, width)
    F = np.array(faces, dtype=np.int64).reshape(-1, 3)
    bad = np.flatnonzero(np.any(F >= V.shape[0], axis=1))
    if bad.size:
        f = int(bad[0])
        raise _error(
            path,
            face_lines[f],
            f"face vertex index {int(F[f].max()) + 1} is out of range: the file has"
            f" {V.shape[0]} vertices ({bad.size} faces with out-of-range indices)",
        )
    return V, F


def _next_line(it, path, declared: int, what: str, found: int) -> tuple[int, list[str]]:
    """The next `(line number, tokens)` of an OFF file that declared `declared` `what`s."""
    try:
        return next(it)
    except StopIteration:
        raise _error(
            path, None, f"truncated file: {declared} {what} declared, {found} found"
        ) from None


def _read_off(path: pathlib.Path) -> tuple[np.ndarray, np.ndarray]:
    lines = [
        (lineno, raw.split("#", 1)[0].split())
        for lineno, raw in enumerate(_read_lines(path), start=1)
    ]
    lines = [(lineno, tokens) for lineno, tokens in lines if tokens]
    if not lines or lines[0][1][0] != "OFF":
        line = lines[0][0] if lines else None
        raise _error(path, line, "an OFF file must start with the header 'OFF'")
    it = iter(lines)
    lineno, tokens = next(it)
    counts = tokens[1:]  # counts may follow the header on the same line
    if not counts:
        try:
            lineno, counts = next(it)
        except StopIteration:
            raise _error(path, None, "truncated file: the counts line is missing") from None
    try:
        n_vertices, n_faces = (int(t) for t in counts[:2])
        if len(counts) > 3:
            raise ValueError
        [int(t) for t in counts[2:]]
    except ValueError:
        raise _error(
            path, lineno, f"expected the counts 'n_vertices n_faces [n_edges]', got {counts}"
        ) from None
    if n_vertices < 0 or n_faces < 0:
        raise _error(path, lineno, f"negative counts {n_vertices} {n_faces}")

    vertices = []
    width = 2
    for k in range(n_vertices):
        lineno, tokens = _next_line(it, path, n_vertices, "vertices", k)
        if not 2 <= len(tokens) <= 3:
            raise _error(
                path, lineno, f"a vertex needs 2 or 3 coordinates (x y [z]), got {len(tokens)}"
            )
        xyz = _floats(tokens, path, lineno, "vertex coordinate")
        width = max(width, len(xyz))
        vertices.append(xyz)
    faces = []
    for k in range(n_faces):
        lineno, tokens = _next_line(it, path, n_faces, "faces", k)
        try:
            ints = [int(t) for t in tokens[:4]]
        except ValueError:
            raise _error(path, lineno, f"face {tokens[:4]} holds a non-integer token") from None
        if ints[0] != 3:
            raise _error(
                path,
                lineno,
                f"non-triangle face with {ints[0]} vertices; only triangles are supported"
                " (triangulate the mesh first)",
            )
        if len(ints) != 4:
            raise _error(path, lineno, f"face declares 3 vertices but lists {len(ints) - 1}")
        _floats(tokens[4:], path, lineno, "face colour")
        face = ints[1:]
        if any(i < 0 or i >= n_vertices for i in face):
            raise _error(
                path,
                lineno,
                f"face vertex index out of range [0, {n_vertices}): {face}",
            )
        faces.append(face)
    for lineno, tokens in it:
        raise _error(path, lineno, f"unexpected content after the last declared face: {tokens}")
    V = _stack_vertices(vertices, width)
    F = np.array(faces, dtype=np.int64).reshape(-1, 3)
    return V, F


def load_mesh_raw(
    path: str | os.PathLike,
) -> tuple[Float[np.ndarray, "V d"], Int[np.ndarray, "F 3"]]:
    """Read the vertices and triangles of an OBJ or OFF file, without validating the mesh.

    Use this for 3D surfaces (to flatten) or meshes to repair; use `load_mesh` otherwise.

    **Arguments:**

    - `path`: a `.obj` or `.off` file (the suffix, in any case, picks the format). OBJ: `v x y
        [z [w]]` vertices, `f` triangles with `i`, `i/j`, `i/j/k` or `i//k` corners, 1-based or
        negative (relative) indices; other lines (`vt`, `vn`, `o`, `g`, `s`, `usemtl`, ...) and
        comments are ignored. OFF: the header `OFF` (the counts may follow it on the same line),
        the counts `n_vertices n_faces [n_edges]`, vertices with 2 or 3 coordinates, faces `3 i j
        k` (0-based, optionally followed by a colour); `#` starts a comment.

    **Returns:**

    `(V, F)`: `(n_vertices, 3)` float64 (`(n_vertices, 2)` when every vertex has two coordinates;
    missing z are 0) and `(n_faces, 3)` int64 0-based indices, as in the file.

    **Raises:**

    `MeshFormatError` (a `ValueError`) naming the file and the line when the file is malformed:
    a face that is not a triangle (faces are never triangulated silently), a token that is not a
    number, an index out of range (or 0 in an OBJ file), a truncated OFF file. `ValueError` for
    an unsupported suffix, `OSError` when the file cannot be read.
    """
    path = pathlib.Path(path)
    if _suffix(path) == ".obj":
        return _read_obj(path)
    return _read_off(path)


def load_mesh(path: str | os.PathLike) -> Mesh:
    """Read a planar triangle mesh from an OBJ or OFF file.

    The file is read by `load_mesh_raw` and the mesh validated by `Mesh`: a constant z
    coordinate is dropped, and faces are oriented counter-clockwise.

    **Arguments:**

    - `path`: a `.obj` or `.off` file.

    **Returns:**

    A valid `Mesh`.

    **Raises:**

    `MeshFormatError` for a malformed file (see `load_mesh_raw`); `ValueError`, naming the file,
    for an invalid mesh (see `validate_mesh`), e.g. one that is not planar.
    """
    V, F = load_mesh_raw(path)
    V, F = validate_mesh(V, F, name=str(path))
    return Mesh._from_validated(V, F)


def _format_rows(prefix: str, A: np.ndarray, fmt: str) -> str:
    row = prefix + " ".join([fmt] * A.shape[1]) + "\n"
    return "".join(row % tuple(r) for r in A.tolist())


def save_mesh(
    path: str | os.PathLike,
    mesh_or_V: Mesh | Float[np.ndarray, "V d"],
    F: Int[np.ndarray, "F 3"] | None = None,
) -> None:
    """Write a triangle mesh to an OBJ or OFF file, exactly.

    Coordinates are written with 17 significant digits, so `load_mesh_raw` (or `load_mesh`, for
    a valid planar mesh with counter-clockwise faces) reads back the same float64 values bit for
    bit. Planar vertices are written with `z = 0`. The file is written atomically
    (`jaxinterp.inputs._atomic`): to a temporary file in the same folder, then renamed over
    `path`.

    **Arguments:**

    - `path`: a `.obj` or `.off` file (the suffix picks the format).
    - `mesh_or_V`: a `Mesh`, or `(n_vertices, 2)` or `(n_vertices, 3)` vertex positions.
    - `F`: `(n_faces, 3)` 0-based vertex indices; required with vertex positions, not allowed
        with a `Mesh`.
    """
    path = pathlib.Path(path)
    suffix = _suffix(path)
    if isinstance(mesh_or_V, Mesh):
        if F is not None:
            raise ValueError("F: pass either a Mesh or vertices and faces, not a Mesh and faces")
        V, F = mesh_or_V.vertices, mesh_or_V.faces
    else:
        if F is None:
            raise ValueError("F: faces are required when vertices are given as an array")
        V = np.asarray(mesh_or_V, dtype=np.float64)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise ValueError(f"V must have shape (n_vertices, 2) or (n_vertices, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise ValueError(f"F must be an (n_faces, 3) integer array, got {F.dtype} {F.shape}")
    bad = np.flatnonzero(np.any((F < 0) | (F >= V.shape[0]), axis=1))
    if bad.size:
        raise ValueError(
            f"F: {bad.size} faces have vertex indices out of range [0, {V.shape[0]}): faces"
            f" {bad[:5].tolist()}"
        )
    if V.shape[1] == 2:
        V = np.concatenate([V, np.zeros((V.shape[0], 1))], axis=1)
    F = F.astype(np.int64)
    if suffix == ".obj":
        text = (
            f"# {V.shape[0]} vertices, {F.shape[0]} faces\n"
            + _format_rows("v ", V, "%.17g")
            + _format_rows("f ", F + 1, "%d")
        )
    else:
        text = (
            f"OFF\n{V.shape[0]} {F.shape[0]} 0\n"
            + _format_rows("", V, "%.17g")
            + _format_rows("3 ", F, "%d")
        )
    write_atomically(path, text)
