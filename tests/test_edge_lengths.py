"""Tests of edge-length blending (Alg. 3, Sec. 5.2, Fig. 3) and its realizations BFF and CETM
(Sec. 6.2, Alg. 5).

References: libigl's intrinsic cotan matrix (`-igl.cotmatrix_intrinsic(l, F)` is our positive
semi-definite Laplacian, with libigl's column convention `l[f, c]` = the edge opposite corner `c`),
the planar meshes at t = 0 and t = 1 (both realizations must give them back exactly), figures
measured by an independent implementation (Fig. 3: curvature under conformal and Tutte
deformations, triangle-inequality failures of log blending), and central finite differences.
"""

import equinox as eqx
import igl
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
from conftest import HORSE_TS, data_path

from jaxinterp._interpolate import Interpolator
from jaxinterp.blend._blend import blend_edge_lengths
from jaxinterp.blend._distortion import distortion_error
from jaxinterp.blend._lengths import curvature, triangle_inequality_violations
from jaxinterp.deform import tutte
from jaxinterp.geometry._connectivity import connectivity
from jaxinterp.geometry._intrinsic import (
    corner_angles,
    corner_lengths,
    edge_lengths,
    face_lengths,
    intrinsic_laplacian,
    triangle_inequality,
)
from jaxinterp.inputs._io import load_mesh
from jaxinterp.inputs._outline import demo_mesh
from jaxinterp.realize._bff import BFF
from jaxinterp.realize._cetm import CETM

TS = np.array(HORSE_TS)
DEG = 180 / np.pi


def _rel(X, Y) -> float:
    """Largest vertex deviation relative to the size of `Y`."""
    return float(np.max(np.abs(np.asarray(X) - Y)) / meshes.bbox_diagonal(Y))


# ------------------------------------------------------------------------------------------------
# Intrinsic geometry


def test_corner_angles_and_lengths_match_positions(rng):
    V, F = meshes.disk(4)
    V = V + 0.01 * rng.normal(size=V.shape)
    V, F = meshes._ccw(V, F)
    conn = connectivity(F, len(V))
    lengths = corner_lengths(edge_lengths(V, conn.edges), conn.face_edges)
    np.testing.assert_allclose(lengths, face_lengths(V, F), rtol=1e-15)
    P = V[F]
    u = np.roll(P, -1, axis=1) - P
    w = np.roll(P, 1, axis=1) - P
    ref = np.arctan2(u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0], np.sum(u * w, axis=-1))
    np.testing.assert_allclose(corner_angles(lengths), ref, atol=1e-14)
    # Past degeneracy the angles extend continuously: (pi, 0, 0) opposite a too-long edge.
    ext = np.asarray(corner_angles(jnp.array([[3.0, 1.0, 1.0], [1.0, 1.0, 2.0]])))
    np.testing.assert_allclose(ext, [[np.pi, 0, 0], [0, 0, np.pi]], atol=1e-15)
    # A needle keeps its tiny angle to full relative precision (arccos would not).
    a = float(corner_angles(jnp.array([[1e-9, 1.0, 1.0]]))[0, 0])
    assert abs(a - 1e-9) < 1e-22


def test_triangle_inequality_mask():
    lengths = jnp.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [1.0, 3.0, 1.0], [1, 1, 2 - 1e-13]])
    np.testing.assert_array_equal(triangle_inequality(lengths), [False, True, True, True])
    assert not bool(triangle_inequality(jnp.array([[1, 1, 2 - 1e-6]]))[0])
    assert bool(triangle_inequality(jnp.array([[1.0, np.nan, 1.0]]))[0])


@pytest.mark.parametrize("which", ["disk", "horse"])
def test_intrinsic_laplacian_matches_libigl(which):
    """Our Laplacian from lengths is `-igl.cotmatrix_intrinsic(l, F)` (PSD sign convention), with
    `l[f, c]` the length of the edge opposite corner `c` (libigl's `edge_lengths` order), on a
    non-flat intrinsic mesh (log-blended lengths at t = 0.5)."""
    if which == "disk":
        V, F = meshes.disk(5)
        V0, V1 = V, meshes.smooth_deformation(V, F)
    else:
        V0, V1, F = meshes.real("horse")
    conn = connectivity(F, len(V0))

    @jax.jit
    def laplacian(V0, V1, conn):
        e = conn.edges
        ell = blend_edge_lengths(edge_lengths(V0, e), edge_lengths(V1, e), 0.5, "log")
        lengths = corner_lengths(ell, conn.face_edges)
        L = intrinsic_laplacian(lengths, conn)
        return lengths, L.weights, L.diagonal(), face_lengths(V0, conn.F)

    lengths, w, diag, l0 = (np.asarray(x) for x in laplacian(V0, V1, conn))
    i, j = np.asarray(conn.edges).T
    ours = np.zeros((len(V0), len(V0)))
    np.add.at(ours, (i, j), -w)
    np.add.at(ours, (j, i), -w)
    ours[np.diag_indices(len(V0))] = diag
    ref = -igl.cotmatrix_intrinsic(lengths, np.asarray(F, dtype=np.int64)).toarray()
    assert np.max(np.abs(ours - ref)) <= 1e-12 * np.max(np.abs(ref))
    # The column convention is what libigl's own edge_lengths produces.
    np.testing.assert_allclose(igl.edge_lengths(V0, F), l0, rtol=1e-14)


# ------------------------------------------------------------------------------------------------
# Exactness at t = 0 and t = 1


def _holed_grid():
    """A 6 x 6 grid with its middle cell removed: two boundary loops."""
    V, F = meshes.grid(6)
    centre = np.mean(V[F], axis=1)
    keep = np.any(np.abs(centre - 0.5) > 0.1, axis=1)
    return V, F[keep]


def _generated(name):
    if name == "disk":
        V, F = meshes.disk(5)
    elif name == "demo":
        m = demo_mesh("figure", n_faces=300)
        V, F = np.asarray(m.vertices), np.asarray(m.faces)
    elif name == "grid":
        V, F = meshes.grid(6)
    else:
        V, F = _holed_grid()
    V0 = meshes.normalize(V, F)
    return V0, meshes.smooth_deformation(V0, F), F


@pytest.mark.parametrize(
    "name,realize,blend",
    [
        ("disk", "bff", "log"),
        ("grid", "bff", "sqrt"),
        ("demo", "cetm", "log"),
        ("holed", "cetm", "linear"),  # CETM handles holes (u = 0 on every loop)
    ],
)
def test_exact_at_ends_generated(name, realize, blend):
    V0, V1, F = _generated(name)
    frames = Interpolator(V0, V1, F, blend=blend, realize=realize).solve(jnp.array([0.0, 1.0]))
    assert bool(np.all(frames.stats["converged"]))
    assert _rel(frames.vertices[0], V0) < 1e-8
    assert _rel(frames.vertices[1], V1) < 1e-8


def test_bff_refuses_holes():
    V0, V1, F = _generated("holed")
    # Refused when the interpolator is built, before anything is compiled.
    with pytest.raises(ValueError, match="one boundary loop"):
        Interpolator(V0, V1, F, blend="log", realize="bff")


@pytest.fixture(scope="module")
def horse(horse_log):
    V0, V1, _ = meshes.real("horse")
    out = {"V0": V0, "V1": V1}
    for realize in ("bff", "cetm", "lscm"):  # shared with tests/test_cetm.py (conftest.py)
        out[realize], out[realize, "frames"] = horse_log(realize)
    out["F"] = np.asarray(out["bff"].F)
    return out


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_exact_at_ends_horse(horse, realize):
    frames = horse[realize, "frames"]
    assert bool(np.all(frames.stats["converged"]))
    assert _rel(frames.vertices[0], horse["V0"]) < 1e-8
    assert _rel(frames.vertices[-1], horse["V1"]) < 1e-8


# ------------------------------------------------------------------------------------------------
# Fig. 3: curvature of the blended intrinsic mesh


def _woody_conformal():
    m = load_mesh(data_path("planar", "woody.obj"))
    F = np.asarray(m.faces)
    V0 = meshes.normalize(np.asarray(m.vertices), F)
    z = np.exp(0.8 * (V0[:, 0] + 1j * V0[:, 1]))
    return V0, np.stack([z.real, z.imag], axis=1), F


def test_curvature_vanishes_at_ends():
    V0, V1, F = _generated("demo")
    for blend in ("log", "linear", "sqrt"):
        for t in (0.0, 1.0):
            K, mean_abs = curvature(V0, V1, F, t, blend)
            assert float(mean_abs) < 1e-12 and float(np.max(np.abs(K))) < 1e-12
        K, mean_abs = curvature(V0, V1, F, 0.5, blend)
        assert float(mean_abs) > 1e-6  # a non-conformal deformation is not flat in between


@pytest.mark.parametrize("which", ["woody", "disk"])
def test_log_blending_keeps_conformal_deformations_flat(which):
    """Fig. 3: for z -> exp(0.8 z) the log-blended intrinsic mesh stays nearly flat
    (woody, t = 0.5: 0.0025 deg) while linear (0.077 deg) and sqrt (0.043 deg) do not."""
    if which == "woody":
        V0, V1, F = _woody_conformal()
    else:
        V, F = meshes.disk(6)
        V0, V1 = meshes.conformal_pair(V, F, a=0.8)
    means = {
        b: np.array([float(curvature(V0, V1, F, t, b)[1]) * DEG for t in (0.25, 0.5, 0.75)])
        for b in ("log", "linear", "sqrt")
    }
    print(
        f"\n{which}: mean |K| (deg) at t = 0.25, 0.5, 0.75:",
        {b: m.round(5) for b, m in means.items()},
    )
    assert np.all(means["log"] < means["linear"] / 10)
    assert np.all(means["log"] < means["sqrt"] / 5)
    if which == "woody":
        assert 0.001 < means["log"][1] < 0.005
        assert 0.05 < means["linear"][1] < 0.1 and 0.03 < means["sqrt"][1] < 0.06


def test_tutte_breaks_triangle_inequality_for_log_only(horse):
    """Fig. 3: coarse horse (area pi) -> Tutte embedding of equal area. Linear and
    sqrt edge blending stay valid; log fails on 5 faces at t = 0.5 and 9 at t = 0.75, and the
    realizations refuse the frame, naming the first face."""
    F = horse["F"]
    V0 = meshes.normalize(horse["V0"], F)
    T = tutte(V0, F)
    for blend in ("linear", "sqrt"):
        for t in np.linspace(0, 1, 9):
            assert triangle_inequality_violations(V0, T, F, t, blend).size == 0
    bad = triangle_inequality_violations(V0, T, F, 0.5, "log")
    assert bad.size == 5
    assert triangle_inequality_violations(V0, T, F, 0.75, "log").size == 9
    with pytest.raises(ValueError, match="triangle inequality on 5 face"):
        curvature(V0, T, F, 0.5, "log")
    # Same shapes as the module fixture: the compiled frame function is reused.
    interp = Interpolator(V0, T, F, blend="log", realize="bff")
    with pytest.raises(Exception, match=rf"triangle inequality on 5 face.*face {bad[0]}\b"):
        jax.block_until_ready(interp(jnp.full(TS.shape, 0.5)))


# ------------------------------------------------------------------------------------------------
# Sec. 7.2 / Fig. 8: BFF against LSCM on a low-distortion pair


def test_bff_matches_lscm_distortion_on_low_distortion_pair(horse):
    V0, V1, F = horse["V0"], horse["V1"], horse["F"]
    k = int(np.flatnonzero(TS == 0.5)[0])
    err = {}
    for realize in ("lscm", "bff", "cetm"):
        K, D = distortion_error(V0, V1, horse[realize, "frames"].vertices[k], F)
        err[realize] = (float(jnp.mean(jnp.abs(K))), float(jnp.mean(jnp.abs(D))))
    print("\nhorse rest->deformed, log blending, t = 0.5: mean |K_err|, mean |D_err|:", err)
    for realize in ("bff", "cetm"):
        assert err[realize][0] <= 2 * err["lscm"][0] + 1e-6
        assert err[realize][1] <= 2 * err["lscm"][1]


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_log_edge_blending_that_breaks_the_triangle_inequality_raises(realize):
    V0, V1, F = meshes.thin_triangle_pair()
    np.testing.assert_array_equal(triangle_inequality_violations(V0, V1, F, 0.5, "log"), [0])
    assert triangle_inequality_violations(V0, V1, F, 0.5, "linear").size == 0
    interp = Interpolator(V0, V1, F, blend="log", realize=realize)
    with pytest.raises(
        eqx.EquinoxRuntimeError,
        match=r"break the triangle inequality on 1 face\(s\), the first being face 0",
    ):
        jax.block_until_ready(interp(0.5))
    # metric blending has no such limit
    assert np.all(np.isfinite(np.asarray(Interpolator(V0, V1, F, blend="log")(0.5))))


# ------------------------------------------------------------------------------------------------
# Gradients


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_gradients_match_finite_differences(realize):
    V, F = meshes.disk(3)
    V0 = meshes.normalize(V, F)
    V1 = meshes.smooth_deformation(V0, F)
    rng = np.random.default_rng(1)
    W = jnp.asarray(rng.normal(size=V0.shape))
    dV0, dV1 = (jnp.asarray(rng.normal(size=V0.shape)) for _ in range(2))

    def loss(A, B, t):
        return jnp.sum(W * Interpolator(A, B, F, blend="log", realize=realize)(t))

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))  # one compilation for both
    f = lambda A, B, t: vg(A, B, t)[0]
    _, (gA, gB, gt) = vg(V0, V1, 0.4)
    h = 1e-5
    checks = [
        (jnp.sum(gA * dV0), (f(V0 + h * dV0, V1, 0.4) - f(V0 - h * dV0, V1, 0.4)) / (2 * h)),
        (jnp.sum(gB * dV1), (f(V0, V1 + h * dV1, 0.4) - f(V0, V1 - h * dV1, 0.4)) / (2 * h)),
        (gt, (f(V0, V1, 0.4 + h) - f(V0, V1, 0.4 - h)) / (2 * h)),
    ]
    for ad, fd in checks:
        assert abs(float(ad) - float(fd)) <= 1e-5 * abs(float(fd))


def test_realizations_are_registered():
    from jaxinterp.realize import realization

    assert isinstance(realization("bff"), BFF) and isinstance(realization("cetm"), CETM)
