"""CETM, conformal equivalence of triangle meshes (`jaxinterp.realize.CETM`, Sec. 6.2, Alg. 5).

References: Lobachevsky's function against quadrature; the energy's gradient (`2 pi - angle
sum`) and Hessian (the intrinsic cotan Laplacian) against `jax.grad` and `jax.jacfwd` of the
energy; on the horse pair, the frame keeps the blended boundary lengths up to the area scale and
its Newton iteration flattens to rounding-level angle defects; non-convergence raises. (The
endpoint, hole, triangle-inequality and gradient checks shared with BFF are in
`tests/test_edge_lengths.py`.)
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
from conftest import HORSE_TS

import jaxinterp as ji
from jaxinterp.geometry._intrinsic import edge_lengths
from jaxinterp.realize._cetm import _hessian, cetm_energy, cetm_gradient, lobachevsky

TS = np.array(HORSE_TS)


def test_lobachevsky_and_cetm_derivatives(rng):
    """`Л` against quadrature; the CETM energy's gradient is 2 pi - angle sum and its Hessian is
    the intrinsic cotan Laplacian (on the interior block)."""
    from scipy.integrate import quad

    xs = np.linspace(0.0, np.pi, 9)
    ref = [-quad(lambda s: np.log(abs(2 * np.sin(s))), 0, x, limit=200)[0] for x in xs]
    np.testing.assert_allclose(lobachevsky(jnp.asarray(xs)), ref, atol=1e-14)

    V, F = meshes.disk(3)
    V1 = meshes.smooth_deformation(V, F)
    conn = ji.connectivity(F, len(V))
    ell = ji.blend_edge_lengths(
        edge_lengths(V, conn.edges), edge_lengths(V1, conn.edges), 0.5, "log"
    )
    free = np.ones(len(V))
    free[np.asarray(conn.boundary)] = 0
    u = jnp.asarray(0.05 * rng.normal(size=len(V)) * free)

    @jax.jit
    def derivatives(u, ell):
        g = cetm_gradient(u, ell, conn)
        g_ad = jax.grad(cetm_energy)(u, ell, conn)
        jac = jax.jacfwd(cetm_gradient)(u, ell, conn)
        H = _hessian(u, ell, conn)
        return g, g_ad, jac, jax.vmap(H.mv)(jnp.eye(len(V)))

    g, g_ad, jac, H = derivatives(u, ell)
    np.testing.assert_allclose(free * g_ad, g, atol=1e-13)
    mask = free[:, None] * free[None, :]
    np.testing.assert_allclose(jac * mask, H * mask, atol=1e-13)


def test_cetm_frame_is_flat_realization_of_conformal_metric(horse_log):
    """CETM keeps the boundary lengths (u = 0 there) up to the global area scale, and flattens:
    Newton ran and converged to rounding-level angle defects."""
    V0, V1, _ = meshes.real("horse")
    interp, frames = horse_log("cetm")
    conn = interp.conn
    k = int(np.flatnonzero(TS == 0.5)[0])
    X = np.asarray(frames.vertices[k])
    seg = np.stack([conn.boundary, conn.boundary_next], axis=1)
    lt = ji.blend_edge_lengths(edge_lengths(V0, seg), edge_lengths(V1, seg), 0.5, "log")
    ratio = np.asarray(edge_lengths(X, seg)) / np.asarray(lt)
    assert np.ptp(ratio) < 1e-8 * np.mean(ratio)
    assert int(frames.stats["iterations"][k]) >= 1
    assert float(frames.stats["residual"][k]) < 1e-10


def test_cetm_non_convergence_raises():
    # (LSCM/CG: tests/test_lscm.py::test_cg_non_convergence_raises; Local/Global:
    # tests/test_local_global.py::test_max_steps_reported_or_raised)
    V0, V1, F = meshes.disk_pair(strong=True)
    interp = ji.Interpolator(V0, V1, F, blend="linear", realize=ji.CETM(max_steps=1))
    with pytest.raises(eqx.EquinoxRuntimeError, match="CETM: Newton's method did not flatten"):
        jax.block_until_ready(interp(0.5))
