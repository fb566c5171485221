"""Tests of the conformal realization (Sec. 6.1.2): LSCM with the corner Laplacian of the soup.

References: libigl's `igl.lscm` (same pins, same pin positions) on the source mesh and on a 3D
height field over it; similarities, which LSCM must reproduce exactly; the continuous result of
Prop. 3.3 / Lemma 3.4 (a conformal deformation blended logarithmically has a flat metric with
the conformal factor `u t`, so the realized frame has no area-distortion error), discretized.
"""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import equinox as eqx
import igl
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
import scipy.sparse

from jaxinterp._interpolate import Interpolator
from jaxinterp.blend._blend import blend_jacobians, face_jacobians
from jaxinterp.blend._distortion import distortion, distortion_error
from jaxinterp.geometry._connectivity import connectivity
from jaxinterp.geometry._laplacian import EdgeLaplacian, corner_laplacian
from jaxinterp.geometry._soup import soup_triangles
from jaxinterp.realize._lscm import LSCM, conformal_energy, lscm
from jaxinterp.solve._linear_solve import CG

BLENDS = ("log", "linear", "sqrt")


@jax.jit
def _soup_laplacian(V0, V1, conn, t):
    Jt = blend_jacobians(face_jacobians(V0, V1, conn.F), t, "log")
    return corner_laplacian(soup_triangles(V0, conn.F, Jt), conn)


@jax.jit
def _lscm(L, conn, pins, bc):
    return lscm(L, conn, pins, bc)


def fit_similarity(X: np.ndarray, Y: np.ndarray) -> tuple[complex, complex, float]:
    """The least-squares similarity `y = alpha x + beta` (complex form) and its max residual."""
    x = X[:, 0] + 1j * X[:, 1]
    y = Y[:, 0] + 1j * Y[:, 1]
    A = np.stack([x, np.ones_like(x)], axis=1)
    (alpha, beta), *_ = np.linalg.lstsq(A, y, rcond=None)
    return alpha, beta, float(np.max(np.abs(A @ np.array([alpha, beta]) - y)))


def _as_complex(V: np.ndarray) -> np.ndarray:
    V = np.asarray(V)
    return V[..., 0] + 1j * V[..., 1]


def _from_complex(z: np.ndarray) -> np.ndarray:
    return np.stack([z.real, z.imag], axis=1)


# ------------------------------------------------------------------------------------------------
# Against libigl


@pytest.fixture(
    scope="module",
    params=["disk", "grid", "sliver", pytest.param("real:horse", marks=pytest.mark.slow)],
)
def source(request):
    name = request.param
    if name.startswith("real:"):
        V0, _, F = meshes.real(name.split(":")[1])
    else:
        V0, F = meshes.MESHES[name]()
    return name, V0, F, connectivity(F, V0.shape[0])


def test_lscm_of_source_matches_igl(source):
    """LSCM of the t = 0 soup (the source's cotan Laplacian) is `igl.lscm` with the same pins."""
    name, V0, F, conn = source
    V1 = meshes.smooth_deformation(V0, F)
    L = _soup_laplacian(jnp.asarray(V0), jnp.asarray(V1), conn, jnp.asarray(0.0))
    pins = np.asarray(conn.pins)
    # The pins away from their source positions, so that the answer is a proper similarity.
    bc = np.array([[0.0, 0.0], [1.0, 0.3]])
    u, stats = _lscm(L, conn, conn.pins, jnp.asarray(bc))
    assert bool(stats.converged)
    u = np.asarray(u)
    ref, _ = igl.lscm(V0, F.astype(np.int64), pins.astype(np.int64), bc)
    size = meshes.bbox_diagonal(ref)
    np.testing.assert_array_equal(u[pins], bc)
    assert np.max(np.abs(u - ref)) <= 1e-8 * size
    # Both are the similarity of V0 taking the pins to bc.
    _, _, res = fit_similarity(V0, u)
    assert res <= 1e-8 * size


def test_lscm_of_height_field_matches_igl(source):
    """A non-trivial LSCM: the cotan Laplacian of a 3D height field over the mesh, as an
    `EdgeLaplacian`, against `igl.lscm` of the 3D surface (same pins and positions)."""
    name, V, F, conn = source
    x, y = (V - V.mean(axis=0)).T / meshes.bbox_diagonal(V)
    z = (0.3 * np.sin(6 * x) * np.cos(4 * y) + 0.4 * x**2) * meshes.bbox_diagonal(V)
    V3 = np.column_stack([V, z])
    C = scipy.sparse.csr_matrix(igl.cotmatrix(V3, F.astype(np.int64)))
    e = np.asarray(conn.edges)
    w = np.asarray(C[e[:, 0], e[:, 1]]).ravel()
    L = EdgeLaplacian(conn.edges, jnp.asarray(w), conn.n_vertices)
    pins = np.asarray(conn.pins)
    bc = np.array([[0.0, 0.0], [1.0, 0.3]])
    u, stats = _lscm(L, conn, conn.pins, jnp.asarray(bc))
    assert bool(stats.converged)
    ref, _ = igl.lscm(V3, F.astype(np.int64), pins.astype(np.int64), bc)
    _, _, res = fit_similarity(V, ref)
    if name != "one_triangle":
        assert res > 1e-3 * meshes.bbox_diagonal(ref)  # not a similarity: the test is not vacuous
    assert np.max(np.abs(np.asarray(u) - ref)) <= 1e-8 * meshes.bbox_diagonal(ref)


# ------------------------------------------------------------------------------------------------
# Similarities


S, THETA, SHIFT = 1.8, 1.2, np.array([0.5, -0.3])


@pytest.fixture(scope="module")
def similarity_pair():
    V, F = meshes.disk()
    V1 = S * meshes.rotate(V, THETA) + SHIFT
    return V, V1, F


@pytest.fixture(scope="module", params=BLENDS)
def similarity_interp(request, similarity_pair):
    V0, V1, F = similarity_pair
    return request.param, Interpolator(V0, V1, F, blend=request.param)


def _blended_scale(blend: str, s: float, t: float) -> float:
    return {
        "log": s**t,
        "linear": np.sqrt((1 - t) + t * s**2),
        "sqrt": (1 - t) + t * s,
    }[blend]


@pytest.mark.parametrize("t", [0.0, 0.25, 0.5, 0.8, 1.0])
def test_lscm_of_similarity_is_similarity(similarity_interp, similarity_pair, t):
    """V1 = s R V0 + c: every frame is the interpolated similarity: scale f(s) (s^t for log)
    about the centroid path (1-t) c0 + t c1, rotation t theta."""
    blend, interp = similarity_interp
    V0, V1, F = similarity_pair
    frame = interp.solve(t)
    assert bool(frame.stats["converged"])
    Vt = np.asarray(frame.vertices)
    size = meshes.bbox_diagonal(V1)
    alpha, _, res = fit_similarity(V0, Vt)
    assert res <= 1e-8 * size
    c0, c1 = meshes.area_centroid(V0, F), meshes.area_centroid(V1, F)
    scale = _blended_scale(blend, S, t)
    z = scale * np.exp(1j * t * THETA) * _as_complex(V0 - c0) + _as_complex((1 - t) * c0 + t * c1)
    np.testing.assert_allclose(Vt, _from_complex(z), rtol=0, atol=1e-8 * size)
    assert abs(alpha) == pytest.approx(scale, rel=1e-8)
    assert np.angle(alpha) == pytest.approx(t * THETA, abs=1e-8)


def test_conformal_energy_of_similarity_is_zero(similarity_pair):
    V0, V1, F = similarity_pair
    conn = connectivity(F, V0.shape[0])
    L0 = corner_laplacian(jnp.asarray(V0)[conn.F], conn)
    E = float(conformal_energy(jnp.asarray(V1), L0, conn))
    dirichlet = float(L0.energy(jnp.asarray(V1)))
    assert abs(E) <= 1e-13 * dirichlet
    assert float(conformal_energy(jnp.asarray(V0), L0, conn)) == pytest.approx(0, abs=1e-14)
    # A map that is not conformal has positive energy.
    W = V0 * np.array([2.0, 0.5])
    assert float(conformal_energy(jnp.asarray(W), L0, conn)) > 0.1 * float(
        L0.energy(jnp.asarray(W))
    )


# ------------------------------------------------------------------------------------------------
# Prop. 3.3 / Lemma 3.4, discrete


@pytest.fixture(scope="module")
def conformal_frames():
    V, F = meshes.disk()
    V0, V1 = meshes.conformal_pair(V, F, a=0.6)
    frames = {b: np.asarray(Interpolator(V0, V1, F, blend=b)(0.5)) for b in ("log", "linear")}
    return V0, V1, F, frames


def test_prop_3_3_log_lscm_has_no_area_error(conformal_frames):
    """A conformal deformation (z -> exp(0.6 z) of a unit-size disk, 150 faces), at t = 0.5:
    log blending + LSCM stays inside the area-distortion interval (max |D_err| < 1e-3), linear
    blending leaves it clearly (> 3e-3). Measured (disk(5), 150 faces): log 0, linear 9.7e-3;
    disk(10): log 0, linear 1.5e-2; disk(20): log 0, linear 1.8e-2."""
    V0, V1, F, frames = conformal_frames
    out = {}
    for blend, Vt in frames.items():
        K_err, D_err = distortion_error(V0, V1, Vt, F)
        out[blend] = (float(jnp.max(jnp.abs(D_err))), float(jnp.max(jnp.abs(K_err))))
    (d_log, k_log), (d_lin, k_lin) = out["log"], out["linear"]
    print(
        f"\nProp 3.3 (disk, 150 faces, exp(0.6 z), t = 0.5): max|D_err| log {d_log:.3e},"
        f" linear {d_lin:.3e}; max|K_err| log {k_log:.3e}, linear {k_lin:.3e}"
    )
    assert out["log"][0] < 1e-3
    assert out["linear"][0] > 3e-3
    # LSCM is conformal: neither leaves the conformal-distortion interval.
    assert out["log"][1] < 1e-3 and out["linear"][1] < 1e-3


def test_prop_3_3_conformal_factor_is_blended_linearly(conformal_frames):
    """Prop. 3.3: the conformal factor of the log frame is `u t`: ln D_t = t ln D_phi per face,
    up to the discretization (5.4e-4 on 150 faces, 1.5e-4 on 600); linear blending is far off."""
    V0, V1, F, frames = conformal_frames
    _, D_phi = distortion(V0, V1, F)
    dev = {}
    for blend, Vt in frames.items():
        _, D_t = distortion(V0, Vt, F)
        dev[blend] = float(jnp.max(jnp.abs(jnp.log(D_t) - 0.5 * jnp.log(D_phi))))
    print(f"\nmax |ln D_t - t ln D_phi|: log {dev['log']:.3e}, linear {dev['linear']:.3e}")
    assert dev["log"] < 1e-3
    assert dev["linear"] > 0.1


# ------------------------------------------------------------------------------------------------
# CG non-convergence is reported


@pytest.fixture(scope="module")
def disk_pair():
    V, F = meshes.disk()
    return V, meshes.smooth_deformation(V, F), F


def test_cg_non_convergence_raises(disk_pair):
    V0, V1, F = disk_pair
    interp = Interpolator(V0, V1, F, realize=LSCM(solver=CG(max_steps=1)))
    with pytest.raises(eqx.EquinoxRuntimeError, match="did not converge"):
        interp(0.5)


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
    """A CG solve that cannot converge (max_steps=1) raises by default
    (`test_cg_non_convergence_raises`); with EQX_ON_ERROR=nan (read when equinox is imported: a
    fresh process) its frames are NaN and the statistics say `converged: False`.
    (EQX_ON_ERROR=off returns the unconverged, finite frames: not tested here, one more process
    start.)"""
    env = dict(os.environ, EQX_ON_ERROR="nan")
    tests = str(pathlib.Path(__file__).parent)
    proc = subprocess.run(
        [sys.executable, "-c", EQX_SCRIPT, tests], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["converged"] == [False, False]
    assert result["all_nan"]


def test_cg_non_convergence_reported_in_stats(disk_pair):
    V0, V1, F = disk_pair
    interp = Interpolator(V0, V1, F, realize=LSCM(solver=CG(max_steps=1, throw=False)))
    # A batch (one compiled call) reports per frame.
    batch = interp.solve(jnp.array([0.25, 0.75]))
    assert batch.stats["converged"].shape == (2,)
    assert not np.any(np.asarray(batch.stats["converged"]))
    np.testing.assert_array_equal(np.asarray(batch.stats["cg_steps"]), [1, 1])
    assert np.all(np.asarray(batch.stats["cg_residual"]) > 1e-6)
    assert np.all(np.isfinite(np.asarray(batch.vertices)))


def test_cg_converges_with_its_defaults(disk_pair):
    V0, V1, F = disk_pair
    frame = Interpolator(V0, V1, F, realize=LSCM(solver=CG())).solve(0.5)
    assert bool(frame.stats["converged"])
    assert float(frame.stats["cg_residual"]) <= 1e-10 * 10
    assert 0 < int(frame.stats["cg_steps"]) < 2 * 2 * V0.shape[0]  # the default cap


def test_default_solver_is_cholesky_on_cpu(disk_pair):
    from jaxinterp.solve import _linear_solve

    V0, V1, F = disk_pair
    interp = Interpolator(V0, V1, F)
    assert isinstance(interp.realization.solver, _linear_solve.Cholesky)
    frame = interp.solve(0.5)
    assert bool(frame.stats["converged"]) and float(frame.stats["cg_residual"]) < 1e-12


# ------------------------------------------------------------------------------------------------
# The host direct solver gives the same frames as CG


def test_host_cholesky_matches_cg(disk_pair):
    from jaxinterp.solve import _linear_solve

    if not hasattr(_linear_solve, "Cholesky"):
        pytest.skip("jaxinterp has no host direct solver (Cholesky) yet")
    V0, V1, F = disk_pair
    ref = Interpolator(V0, V1, F, realize=LSCM(solver=CG())).solve(0.5)  # CG, compiled above
    chol = Interpolator(V0, V1, F, realize=LSCM(solver=_linear_solve.Cholesky()))
    size = meshes.bbox_diagonal(V1)
    for t, expected in ((0.0, V0), (0.5, np.asarray(ref.vertices)), (1.0, V1)):
        frame = chol.solve(t)
        assert bool(frame.stats["converged"])
        np.testing.assert_allclose(np.asarray(frame.vertices), expected, rtol=0, atol=1e-8 * size)
