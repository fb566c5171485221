"""Refused and risky inputs that the other test files do not cover: one test per row of the
"Errors and limits" table in `docs/errors.md` (which names the tests elsewhere for the others).

Each refused input checks the error type and that the message names the problem. Rows that
document a limitation rather than an error (extreme scales, slivers, `EQX_ON_ERROR`) check the
behaviour the table states, and known defects are strict `xfail`s (they fail loudly once fixed,
so the table can be updated).
"""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji

CLI = [sys.executable, "-m", "jaxinterp._cli"]


def _disk_pair(strong: bool = False):
    """The 54-face polar disk (unit size) and a smooth (or strong) deformation of it."""
    V, F = meshes.disk(3)
    V0 = meshes.normalize(V, F)
    V1 = meshes.strong_deformation(V0, F) if strong else meshes.smooth_deformation(V0, F)
    return V0, V1, F


def _rel(X, Y) -> float:
    X, Y = np.asarray(X), np.asarray(Y)
    return float(np.abs(X - Y).max() / np.abs(Y - Y.mean(axis=0)).max())


def _write(tmp_path: pathlib.Path, name: str, text: str) -> pathlib.Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------------
# Mesh files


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
    path = _write(tmp_path, "cut.obj", GRID_OBJ[:cut])
    with pytest.raises(ValueError, match=r"cut\.obj.*" + problem):
        ji.load_mesh(path)


@pytest.mark.parametrize("token", ["nan", "-inf", "1e400"])
def test_nan_and_inf_in_a_file_are_refused(tmp_path, token):
    path = _write(tmp_path, "m.obj", GRID_OBJ.replace("v 1 1", f"v 1 {token}"))
    with pytest.raises(ValueError, match=r"m\.obj: 1 vertex has NaN or Inf coordinates.*\[4\]"):
        ji.load_mesh(path)


def test_huge_finite_coordinates_are_refused_as_degenerate(tmp_path):
    # Coordinates near the float64 limit overflow the signed areas: refused, though the message
    # says "degenerate" rather than naming the overflow.
    path = _write(tmp_path, "m.obj", "v 0 0\nv 1e308 0\nv 0 1e308\nf 1 2 3\n")
    with pytest.warns(RuntimeWarning, match="overflow"):
        with pytest.raises(ValueError, match=r"m\.obj: 1 face is degenerate"):
            ji.load_mesh(path)


def test_off_negative_index_is_refused(tmp_path):
    path = _write(tmp_path, "m.off", "OFF\n3 1 0\n0 0\n1 0\n0 1\n3 0 1 -1\n")
    with pytest.raises(ji.MeshFormatError, match=r"m\.off, line 6: .*out of range \[0, 3\)"):
        ji.load_mesh(path)


def test_off_negative_counts_are_refused(tmp_path):
    path = _write(tmp_path, "m.off", "OFF\n-3 1 0\n")
    with pytest.raises(ji.MeshFormatError, match=r"m\.off, line 2: negative counts -3 1"):
        ji.load_mesh(path)


def test_obj_index_beyond_the_file_is_refused(tmp_path):
    path = _write(tmp_path, "m.obj", "v 0 0\nv 1 0\nv 0 1\nf 1 2 9223372036854775807\n")
    with pytest.raises(ji.MeshFormatError, match=r"m\.obj, line 4: .*out of range"):
        ji.load_mesh(path)


def test_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        ji.load_mesh(tmp_path / "missing.obj")


# ------------------------------------------------------------------------------------------------
# Options


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ji.CG(rtol=-1.0), "CG tolerances must be non-negative"),
        (lambda: ji.CG(max_steps=0), "CG max_steps must be at least 1, got 0"),
        (lambda: ji.Cholesky(backend="lapack"), "backend must be 'auto', 'cholespy' or 'scipy'"),
        (lambda: ji.LocalGlobal(mode="asap"), "mode must be 'arap' or 'aeap', got 'asap'"),
    ],
    ids=["cg-rtol", "cg-max-steps", "cholesky-backend", "local-global-mode"],
)
def test_bad_solver_options_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# ------------------------------------------------------------------------------------------------
# Pairs under jit


def test_flipped_target_under_jit_raises_at_run_time():
    V0, V1, F = _disk_pair()
    V1 = V1.copy()
    V1[0] = V1[0] + 3 * (V1[1] - V1[0])  # the centre pushed across the first ring
    assert np.any(meshes.signed_areas(V1, F) < 0)
    frame = eqx.filter_jit(lambda a, b: ji.interpolate(a, b, F, 0.5))
    with pytest.raises(eqx.EquinoxRuntimeError, match="flipped or degenerate in V1"):
        jax.block_until_ready(frame(jnp.asarray(V0), jnp.asarray(V1)))


# ------------------------------------------------------------------------------------------------
# Slivers, holes, scale


def _sliver(ratio: float):
    """`meshes.sliver` with the thin row's height/width ratio `ratio`: 8 needle faces."""
    dx = 0.25
    h = dx * ratio
    ys = np.array([0.0, 0.25, 0.25 + h, 0.5 + h, 0.75 + h, 1.0 + h])
    V0, F = meshes._grid(np.arange(5) * dx, ys)
    return V0, meshes.smooth_deformation(V0, F, strength=0.5), F


def test_near_degenerate_slivers_lose_accuracy_then_fail_loudly():
    # h / l = 1e-8: accepted; the ends are still met, to about the sliver ratio
    V0, V1, F = _sliver(1e-8)
    ends = np.asarray(ji.Interpolator(V0, V1, F)(jnp.asarray([0.0, 1.0])))
    assert _rel(ends[0], V0) < 1e-6 and _rel(ends[1], V1) < 1e-6
    # h / l = 1e-11 (still above the degeneracy threshold 1e-12): the solve fails at run time
    V0, V1, F = _sliver(1e-11)
    with pytest.raises(eqx.EquinoxRuntimeError, match="sparse direct solve failed"):
        jax.block_until_ready(ji.Interpolator(V0, V1, F)(jnp.asarray([0.0, 1.0])))


def _annulus(n: int = 10):
    """A two-ring annulus (4n faces; the middle circle interior): two boundary loops."""
    theta = 2 * np.pi * np.arange(n) / n
    rings = [r * np.stack([np.cos(theta + k * np.pi / n), np.sin(theta + k * np.pi / n)], 1)
             for k, r in enumerate((0.5, 0.75, 1.0))]  # fmt: skip
    V = np.concatenate(rings)
    i, j = np.arange(n), (np.arange(n) + 1) % n
    F = np.concatenate(
        [np.concatenate([np.stack([k * n + i, (k + 1) * n + i, k * n + j], 1),
                         np.stack([k * n + j, (k + 1) * n + i, (k + 1) * n + j], 1)])
         for k in range(2)]
    )  # fmt: skip
    V, F = ji.validate_mesh(V, F)
    return V, meshes.smooth_deformation(V, F, strength=0.5), F


@pytest.mark.parametrize("realize", ["lscm", "arap", "baxter", "cetm"])
def test_meshes_with_holes_are_supported(realize):
    # BFF refuses them (tests/test_edge_lengths.py::test_bff_refuses_holes). AEAP is the same
    # Local/Global code as ARAP (not repeated here, one more compilation): it handles holes, but
    # converges slowly on this annulus (about 3900 iterations, past the default max_steps=1000,
    # which raises): equiareal maps are a large family, so its minimum is flat.
    V0, V1, F = _annulus()
    assert len(ji.mesh_topology(F, len(V0)).boundary_loops) == 2
    X = np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(jnp.asarray([0.0, 0.5, 1.0])))
    assert np.all(np.isfinite(X))
    assert _rel(X[0], V0) < 1e-8 and _rel(X[2], V1) < 1e-8
    assert not np.any(np.asarray(ji.flipped_faces(X[1], F)))


@pytest.mark.parametrize("realize", ["lscm", "bff"])
@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_coordinates_of_1e_6_and_1e6_scale_the_frames(realize, scale):
    V0, V1, F = _disk_pair()
    ts = jnp.asarray([0.0, 0.5, 1.0])
    X = np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(ts))
    Y = np.asarray(ji.Interpolator(scale * V0, scale * V1, F, realize=realize)(ts))
    for k in range(3):
        assert _rel(Y[k] / scale, X[k]) < 1e-10


@pytest.mark.xfail(
    strict=True,
    reason="the default alignment's best-fit rotation sums products of 4 coordinates, which "
    "underflow below |x| ~ 1e-75 (a wrong rotation, no error) and overflow above ~1e75 (NaN "
    "frames, no error); normalizing the inputs avoids it",
)
@pytest.mark.parametrize("scale", [1e-100, 1e100])
def test_coordinates_beyond_1e75(scale):
    V0, V1, F = _disk_pair()
    ts = jnp.asarray([0.0, 0.5, 1.0])
    X = np.asarray(ji.Interpolator(V0, V1, F)(ts))
    Y = np.asarray(ji.Interpolator(scale * V0, scale * V1, F)(ts))
    assert np.all(np.isfinite(Y))
    assert _rel(Y[1] / scale, X[1]) < 1e-8


# ------------------------------------------------------------------------------------------------
# Run-time failures inside jit


def test_cetm_non_convergence_raises():
    # (LSCM/CG: tests/test_lscm.py::test_cg_non_convergence_raises; Local/Global:
    # tests/test_local_global.py::test_max_steps_reported_or_raised)
    V0, V1, F = _disk_pair(strong=True)
    interp = ji.Interpolator(V0, V1, F, blend="linear", realize=ji.CETM(max_steps=1))
    with pytest.raises(eqx.EquinoxRuntimeError, match="CETM: Newton's method did not flatten"):
        jax.block_until_ready(interp(0.5))


def _thin_triangle_pair():
    """One triangle, thin in the source (edges 1, 100, 100.5) and in the target (100, 1,
    100.5): the geometric means of its edge lengths at t = 0.5 (10, 10, 100.5) are no triangle."""

    def triangle(a, b, c):  # |p1 p2| = a, |p0 p2| = b, |p0 p1| = c
        x = (b * b + c * c - a * a) / (2 * c)
        return np.array([[0.0, 0.0], [c, 0.0], [x, np.sqrt(b * b - x * x)]])

    return triangle(1.0, 100.0, 100.5), triangle(100.0, 1.0, 100.5), np.array([[0, 1, 2]])


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_log_edge_blending_that_breaks_the_triangle_inequality_raises(realize):
    V0, V1, F = _thin_triangle_pair()
    np.testing.assert_array_equal(ji.triangle_inequality_violations(V0, V1, F, 0.5, "log"), [0])
    assert ji.triangle_inequality_violations(V0, V1, F, 0.5, "linear").size == 0
    interp = ji.Interpolator(V0, V1, F, blend="log", realize=realize)
    with pytest.raises(
        eqx.EquinoxRuntimeError,
        match=r"break the triangle inequality on 1 face\(s\), the first being face 0",
    ):
        jax.block_until_ready(interp(0.5))
    # metric blending has no such limit
    assert np.all(np.isfinite(np.asarray(ji.Interpolator(V0, V1, F, blend="log")(0.5))))


def test_extrapolating_linear_and_sqrt_past_their_validity_raises():
    # The strong pair's smaller singular value is 0.21: at t = 1.5 the sqrt blend's
    # (1 - t) + t s is negative (a flipped soup triangle), and linear blending's
    # (1 - t) + t s^2 has no square root. Both raise, though not with a message naming t.
    V0, V1, F = _disk_pair(strong=True)
    with pytest.raises(eqx.EquinoxRuntimeError, match="sparse direct solve failed"):
        jax.block_until_ready(ji.Interpolator(V0, V1, F, blend="linear")(1.5))
    with pytest.raises(jax.errors.JaxRuntimeError, match="Matrix is not positive definite"):
        jax.block_until_ready(ji.Interpolator(V0, V1, F, blend="sqrt")(1.5))
    # log blending extrapolates (tests/test_interpolate.py::test_log_extrapolation_is_finite)
    assert np.all(np.isfinite(np.asarray(ji.Interpolator(V0, V1, F, blend="log")(1.5))))


# ------------------------------------------------------------------------------------------------
# EQX_ON_ERROR


EQX_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import jaxinterp as ji
    sys.path.insert(0, sys.argv[1])
    import meshes
    V, F = meshes.disk(3)
    V1 = meshes.smooth_deformation(V, F)
    interp = ji.Interpolator(V, V1, F, realize=ji.LSCM(solver=ji.CG(max_steps=1)))
    frame = interp.solve(jax.numpy.asarray([0.25, 0.5]))
    X = np.asarray(frame.vertices)
    print(json.dumps({"all_nan": bool(np.isnan(X).all()), "finite": bool(np.isfinite(X).all()),
                      "converged": np.asarray(frame.stats["converged"]).tolist()}))
    """
)


def test_eqx_on_error_nan_gives_nan_frames():
    """A CG solve that cannot converge (max_steps=1) raises by default (tests/test_lscm.py); with
    EQX_ON_ERROR=nan (read when equinox is imported: a fresh process) its frames are NaN and the
    statistics say `converged: False`. (EQX_ON_ERROR=off returns the unconverged, finite frames:
    not tested here, one more process start.)"""
    env = dict(os.environ, EQX_ON_ERROR="nan")
    tests = str(pathlib.Path(__file__).parent)
    proc = subprocess.run(
        [sys.executable, "-c", EQX_SCRIPT, tests], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["converged"] == [False, False]
    assert result["all_nan"]


@pytest.mark.parametrize("mode", ["raise", "nan"])
def test_cli_run_time_failure_is_one_line_and_writes_no_frame(tmp_path, mode):
    V0, V1, F = _thin_triangle_pair()
    ji.save_mesh(tmp_path / "a.obj", V0, F)
    ji.save_mesh(tmp_path / "b.obj", V1, F)
    proc = subprocess.run(
        [*CLI, "interpolate", "a.obj", "b.obj", "--t", "0.5", "--realize", "bff", "--out", "o"],
        cwd=tmp_path,
        env=dict(os.environ, EQX_ON_ERROR=mode),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    if mode == "raise":
        assert line.startswith("jaxinterp: error: the interpolation failed: the blended edge")
        assert "triangle inequality on 1 face(s)" in line
    else:  # the NaN frame is caught before it is written
        assert (
            line == "jaxinterp: error: the interpolation produced non-finite vertices in frames [0]"
        )
    assert not list((tmp_path / "o").glob("frame_*"))
