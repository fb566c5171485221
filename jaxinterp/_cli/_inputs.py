"""The command line's input errors and the checks made before anything is computed.

An `InputError` is a problem with what the user gave (a missing or malformed file, meshes that do
not match, an output that would overwrite an input or a non-empty folder): `main` reports it as
one line on stderr with exit status 1. The library's `ValueError`s are turned into it with
`_one_line`. Nothing here imports JAX at module level: `--help` and argument errors stay fast.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Sequence


class InputError(Exception):
    """An error in the user's input: reported as one line, exit status 1."""


def _jax():
    """JAX in float64, with the persistent compilation cache (imported on first use)."""
    import jax

    from .._cache import use_compilation_cache

    jax.config.update("jax_enable_x64", True)
    use_compilation_cache()  # compiled programs kept for the next run (JAXINTERP_CACHE_DIR)
    return jax


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


def _same_file(a: pathlib.Path, b: pathlib.Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _check_outputs(outputs: Sequence[pathlib.Path], inputs: Sequence[pathlib.Path]) -> None:
    """Refuse any output that is (or resolves to) one of the inputs."""
    resolved_inputs = {p.resolve() for p in inputs}
    for out in outputs:
        if out.resolve() in resolved_inputs or any(_same_file(out, p) for p in inputs):
            raise InputError(f"refusing to overwrite the input file {out}")


def _check_exists(path: pathlib.Path, what: str) -> None:
    if not path.exists():
        raise InputError(f"{what} file not found: {path}")
    if not path.is_file():
        raise InputError(f"{what} is not a file: {path}")


def _prepare_out_dir(out: pathlib.Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError(
            f"the output folder {out} is not empty; pass --force to write into it (or --resume"
            " to finish an interrupted run there)"
        )


def _check_ffmpeg(animation: str | None, fmt: str) -> None:
    """Refuse `--format mp4` without ffmpeg on the PATH (before anything is computed)."""
    if animation and fmt == "mp4":
        import shutil

        if shutil.which("ffmpeg") is None:
            raise InputError(
                "ffmpeg not found on the PATH, needed for --format mp4; use --format gif"
            )


def _planar(V, path: pathlib.Path):
    """Drop a constant z column; refuse a non-planar file: the library's own rule
    (`jaxinterp.geometry._mesh.PLANAR_RTOL`, relative to the bounding box, as `load_mesh`
    applies)."""
    from ..geometry._mesh import _check_vertices

    try:
        return _check_vertices(V, str(path))
    except ValueError as err:
        raise InputError(_one_line(err)) from None


def _size_hint(path: pathlib.Path) -> tuple[int, int]:
    """`(n_vertices, n_faces)` of a mesh file from a scan of its bytes, without parsing it (the
    counts of `v ` and `f ` lines of an OBJ file, the header of an OFF file), so that the memory
    check can refuse a mesh far too large before the parse and the mesh checks take minutes.
    `(3, 1)` (no refusal) when the file does not look like either."""
    try:
        data = path.read_bytes()
    except OSError:
        return 3, 1
    if path.suffix.lower() == ".obj":
        count = lambda key: data.count(b"\n" + key) + data.startswith(key)
        return max(3, count(b"v ")), max(1, count(b"f "))
    for line in data[:4096].splitlines()[1:]:  # the counts after the OFF header
        tokens = line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            try:
                return max(3, int(tokens[0])), max(1, int(tokens[1]))
            except ValueError:
                break
    return 3, 1


def _load_raw(path: pathlib.Path, what: str):
    """`(V (n, 2), F as in the file)`; InputError for a missing, unreadable or malformed file."""
    import jaxinterp as ji

    _check_exists(path, what)
    try:
        V, F = ji.load_mesh_raw(path)
    except ji.MeshFormatError as err:
        raise InputError(f"malformed {what} file: {_one_line(err)}") from None
    except (OSError, ValueError) as err:
        raise InputError(f"cannot read the {what} file: {_one_line(err)}") from None
    return _planar(V, path), F


def _load_same_faces(source: pathlib.Path, target: pathlib.Path):
    """Load a source and a target, refused unless they have the same faces: `(V0, F0, V1)`."""
    import jaxinterp as ji

    V0, F0 = _load_raw(source, "source")
    V1, F1 = _load_raw(target, "target")
    try:
        ji.check_same_faces(F0, F1, names=(str(source), str(target)))
    except ValueError as err:
        raise InputError(_one_line(err)) from None
    return V0, F0, V1


def _load_pair(source: pathlib.Path, target: pathlib.Path):
    """Load and check a source/target pair: `(V0, V1, F_file, F_ccw)`."""
    import jaxinterp as ji

    V0, F0, V1 = _load_same_faces(source, target)
    if V0.shape != V1.shape:
        raise InputError(
            f"{source} and {target} do not share vertices: {V0.shape[0]} and {V1.shape[0]}"
        )
    try:
        V0, V1, F = ji.check_pair(V0, V1, F0, names=(str(source), str(target)))
    except ValueError as err:
        raise InputError(_one_line(err)) from None
    return V0, V1, F0, F
