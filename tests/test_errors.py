"""Refused and risky inputs that the other test files do not cover: one test per row of the
"Errors and limits" table in `docs/errors.md` (which names the tests elsewhere for the others).

Each refused input checks the error type and that the message names the problem. Rows that
document a limitation rather than an error (extreme scales, slivers, `EQX_ON_ERROR`) check the
behaviour the table states; the open defects of the table's last section are tested as they are
(e.g. the host Cholesky's own error), so that a fix shows up as a failure and the table is updated.
"""

import functools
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

    path = _write(tmp_path, "m.obj", text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"m\.obj: " + problem):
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
        (lambda: ji.CG(rtol=-1.0), "CG rtol must be a finite number >= 0, got -1.0"),
        (lambda: ji.CG(max_steps=0), "CG max_steps must be an integer >= 1, got 0"),
        (
            lambda: ji.Cholesky(backend="lapack"),
            "backend must be 'auto', 'qdldl', 'cholespy', 'scipy' or 'cholmod', got 'lapack'",
        ),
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


REALIZATIONS = ("lscm", "arap", "aeap", "baxter", "bff", "cetm")


@functools.cache
def _unit_frames(realize: str) -> np.ndarray:
    V0, V1, F = _disk_pair()
    return np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(jnp.asarray([0.0, 0.5, 1.0])))


@pytest.mark.parametrize("realize", REALIZATIONS)
@pytest.mark.parametrize("scale", [1e-150, 1e-100, 1e-75, 1e75, 1e100, 1e150])
def test_coordinates_beyond_1e75(realize, scale):
    # Every realization is scale-equivariant at any scale: the frame is solved in working units
    # (V / 2^k) and scaled back, so no area, energy or alignment sum over- or underflows.
    V0, V1, F = _disk_pair()
    X = _unit_frames(realize)
    Y = np.asarray(
        ji.Interpolator(scale * V0, scale * V1, F, realize=realize)(jnp.asarray([0.0, 0.5, 1.0]))
    )
    assert np.all(np.isfinite(Y))
    for k in range(3):
        assert _rel(Y[k] / scale, X[k]) < 1e-10  # measured: <= 3e-12 (aeap), 1.2e-14 others
    np.testing.assert_allclose(Y[0], scale * V0, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Y[2], scale * V1, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("exponent", [-900, -300, -70, 70, 300, 900])
def test_power_of_two_scales_give_the_same_frame_bit_for_bit(exponent):
    # Beyond 2^+-64 the frame is solved in working units (largest coordinate in [1, 2)): the
    # same arrays for every power of two, so the frames agree bit for bit once scaled back, out
    # to 2^+-900 (1e+-271; nearer the ends, entries close to 0 become subnormal).
    V0, V1, F = _disk_pair()
    ts = jnp.asarray([0.0, 0.5, 1.0])
    frames = lambda s: np.asarray(ji.Interpolator(s * V0, s * V1, F)(ts)) / s
    np.testing.assert_array_equal(frames(2.0**exponent), frames(2.0**200))


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_distortion_and_flips_at_extreme_scales(scale):
    V0, V1, F = _disk_pair()
    Vt = _unit_frames("lscm")[1]
    K, D = ji.distortion(V0, Vt, F)
    Ks, Ds = ji.distortion(scale * V0, scale * Vt, F)
    np.testing.assert_allclose(Ks, K, rtol=1e-13)
    np.testing.assert_allclose(Ds, D, rtol=1e-13)
    errors = ji.distortion_error(scale * V0, scale * V1, scale * Vt, F)
    for a, b in zip(errors, ji.distortion_error(V0, V1, Vt, F), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-13)
    assert not np.any(np.asarray(ji.flipped_faces(scale * Vt, F)))
    assert np.all(np.asarray(ji.flipped_faces(scale * Vt[:, ::-1], F)))  # mirrored: all flip


def test_coordinates_beyond_the_supported_range_name_the_argument():
    V0, V1, F = _disk_pair()
    with pytest.raises(ValueError, match=r"^V1: coordinates as large as .* beyond the supported"):
        ji.Interpolator(V0, 1e301 * V1, F)
    with pytest.raises(ValueError, match=r"^V0: every coordinate is smaller than 1e-300"):
        ji.Interpolator(1e-302 * V0, V1, F)


def test_source_and_target_of_very_different_sizes():
    # One working scale serves both poses, so the smaller pose's coordinates shrink by their
    # ratio: up to 1e+-75 every realization works (probed: all six, 1e+-20 .. 1e+-75); beyond,
    # LSCM and Baxter still do, while the others raise near the smaller end (no NaN frame).
    V0, V1, F = _disk_pair()
    ts = jnp.asarray([0.0, 1.0])
    for realize in ("lscm", "arap", "bff"):
        Y = np.asarray(ji.Interpolator(V0, 1e-60 * V1, F, realize=realize)(ts))
        assert _rel(Y[0], V0) < 1e-10 and _rel(Y[1], 1e-60 * V1) < 1e-10
    Y = np.asarray(ji.Interpolator(V0, 1e-100 * V1, F)(ts))
    assert _rel(Y[0], V0) < 1e-10 and _rel(Y[1], 1e-100 * V1) < 1e-10
    with pytest.raises(eqx.EquinoxRuntimeError, match="sparse direct solve failed"):
        jax.block_until_ready(ji.Interpolator(V0, 1e-100 * V1, F, realize="arap")(ts))
    # the host factorization's own error (the backend's message: "Matrix is not positive
    # definite!" from CHOLMOD; a ValueError or a jax.errors.JaxRuntimeError, by dispatch)
    with pytest.raises((ValueError, RuntimeError)):
        jax.block_until_ready(ji.Interpolator(V0, 1e-100 * V1, F, realize="bff")(ts))


def test_extreme_coordinates_under_jit():
    # Traced V0, V1: the run-time orientation check and the frame work in working units too.
    V0, V1, F = _disk_pair()
    frame = eqx.filter_jit(lambda a, b: ji.interpolate(a, b, F, 0.5))
    for scale in (1e-250, 1e250):
        Y = np.asarray(frame(jnp.asarray(scale * V0), jnp.asarray(scale * V1)))
        assert _rel(Y / scale, _unit_frames("lscm")[1]) < 1e-10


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


def _valid_range(x: np.ndarray) -> tuple[float, float]:
    """`(t_min, t_max)` where `(1 - t) + t x > 0` for every ratio `x`, directly: the roots
    `t = 1 / (1 - x)` of the ratios below and above 1."""
    x = x.ravel()
    return float(np.max(1 / (1 - x[x > 1]))), float(np.min(1 / (1 - x[x < 1])))


def _singular_values(V0, V1, F) -> np.ndarray:
    E = lambda V: np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=-1)
    J = E(V1) @ np.linalg.inv(E(V0))
    return np.linalg.svd(J, compute_uv=False)  # (F, 2), s1 >= s2


@pytest.mark.parametrize("blend", ["linear", "sqrt"])
def test_extrapolating_linear_and_sqrt_past_their_validity_names_t(blend):
    # The strong pair's singular values run from 0.21 to 3.6: linear blending's (1 - t) + t s^2
    # and sqrt blending's (1 - t) + t s reach 0 at t = 1 / (1 - s^2) (or 1 / (1 - s)), past 1 for
    # the squeezed faces and below 0 for the stretched ones.
    V0, V1, F = _disk_pair(strong=True)
    interp = ji.Interpolator(V0, V1, F, blend=blend)
    s = _singular_values(V0, V1, np.asarray(interp.F))
    x = s**2 if blend == "linear" else s
    t_min, t_max = _valid_range(x)
    assert t_min < 0 and 1 < t_max < 1.5
    np.testing.assert_allclose(interp.t_range(), (t_min, t_max), rtol=1e-12)
    quantity = {
        "linear": r"the blended squared singular value \(1 - t\) \+ t s\^2",
        "sqrt": r"the blended singular value \(1 - t\) \+ t s",
    }[blend]
    for t in (t_max + 0.01, 1.5, t_min - 0.01):  # t_max + 0.01: 6 (linear) or 2 faces fail
        faces = np.flatnonzero(np.any((1 - t) + t * x <= 0, axis=1))
        message = (
            rf"t = {t:.6g} is outside \({t_min:.6g}, {t_max:.6g}\), the range of t where"
            rf" {blend} blending is valid for this mesh: at this t {quantity} is <= 0 on"
            rf" {faces.size} of its {len(F)} faces, the first being face {faces[0]}\..*"
            r"blend='log' extrapolates further"
        )
        # a concrete t: at call time, a ValueError with the value of t and the valid range
        with pytest.raises(ValueError, match=message):
            interp(t)
        with pytest.raises(ValueError, match=r"t\[1\] = " + message[len("t = ") :]):
            interp(np.array([0.5, t]))
        # a traced t: at run time, through equinox, naming t, the blend and the first face
        runtime = (
            rf"t is outside the range of t where {blend} blending is valid for this mesh: at this"
            rf" t {quantity} is <= 0 on {faces.size} of its {len(F)} faces, the first being face"
            rf" {faces[0]}\."
        )
        with pytest.raises(eqx.EquinoxRuntimeError, match=runtime):
            jax.block_until_ready(eqx.filter_jit(lambda t: interp(t))(jnp.asarray(t)))
    # inside the range: finite frames, also past t = 1 and below 0
    inside = jnp.asarray([t_min + 0.01, (1 + t_max) / 2])
    assert np.all(np.isfinite(np.asarray(interp(inside))))
    # log blending extrapolates further, while float64 represents its soup
    # (tests/test_nothing_silent.py::test_log_extrapolation_past_its_range_is_refused)
    lo, hi = ji.Interpolator(V0, V1, F, blend="log").t_range()
    assert lo < t_min and hi > t_max


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_extrapolating_edge_length_blends_names_t(realize):
    # Edge-length blending: (1 - t) l0^2 + t l1^2 (linear) must stay positive per edge.
    V0, V1, F = _disk_pair(strong=True)
    interp = ji.Interpolator(V0, V1, F, blend="linear", realize=realize)
    conn = interp.conn
    edges, face_edges = np.asarray(conn.edges), np.asarray(conn.face_edges)
    length = lambda V: np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1)
    x = ((length(V1) / length(V0)) ** 2)[face_edges]
    t_min, t_max = _valid_range(x)
    np.testing.assert_allclose(interp.t_range(), (t_min, t_max), rtol=1e-12)
    t = t_max + 0.1
    faces = np.flatnonzero(np.any((1 - t) + t * x <= 0, axis=1))
    quantity = r"the blended squared edge length \(1 - t\) l0\^2 \+ t l1\^2 is <= 0"
    with pytest.raises(
        ValueError, match=rf"t = {t:.6g} is outside .*{quantity} on {faces.size} of its"
    ):
        interp(t)
    with pytest.raises(
        eqx.EquinoxRuntimeError,
        match=rf"{quantity} on {faces.size} of its {len(F)} faces, the"
        rf" first being face {faces[0]}\.",
    ):
        jax.block_until_ready(eqx.filter_jit(lambda t: interp(t))(jnp.asarray(t)))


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
