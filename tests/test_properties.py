r"""Property-based tests of the interpolation on random valid meshes and deformations.

Every example uses the same connectivity (a 6 x 6 vertex grid, 50 faces) with randomly jittered
vertices, and a random smooth deformation of it: a small random polynomial perturbation of
degrees 2 and 3, then a rotation, a uniform scale and a translation (examples with a flipped or
nearly degenerate face are discarded with `assume`). All arrays have fixed shapes, so each
combination of realization and blend compiles once and serves every example; every call solves
the same batch of three times. `JAXINTERP_PROPERTY_EXAMPLES` (default 15) sets the number of
examples per test.

Properties:

- **Lagrange**: the frames at t = 0 and t = 1 are the source and the target (1e-7 relative).
- **Symmetry**: `Interpolator(V0, V1)(t)` and `Interpolator(V1, V0)(1 - t)` have the same shape
  (equal after a best-fit rigid motion, 1e-6 relative). In theory this holds for every spectral
  blend, because `f_{1-t}(1/s) s = f_t(s)` for `f_t(s) = s^t` (log), `sqrt((1-t) + t s^2)`
  (linear) and `(1-t) + t s` (sqrt): the soup triangle of a face from the target's side is the
  one from the source's side up to a rigid motion (the reverse Jacobian is `J^{-1}`), and the
  blended edge lengths are symmetric as well. The realizations that depend on the soup's (or the
  intrinsic mesh's) shape alone inherit it: LSCM, Local/Global ARAP and AEAP (up to their
  convergence tolerance), BFF and CETM. Baxter et al.'s Poisson solve is weighted by the source's
  face areas, so it is not symmetric (1e-3 on the test pair;
  `tests/test_baxter.py::test_baxter_is_not_symmetric`). The *placement* of the frame is not
  symmetric either: the default alignment turns the frame by the best-fit rotation weighted by
  the vertex areas of the source, which are not the target's.
- **Invariance**: moving both inputs by the same similarity (rotation, uniform scale,
  translation) moves every frame by that similarity.
- **Finite**: no NaN or Inf in any frame or its distortions.
- **Cor. 3.2**: with log blending, the blended metric of every face of the real Jacobians has
  `K_t = K^t` and `D_t = D^t` (`blend_metrics` and `blend_jacobians`), so both stay between 1 and
  their value in the target.
"""

import os

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st
from meshes import rigid_misfit

import jaxinterp as ji

N = 6  # vertices per side of the grid: 36 vertices, 50 faces, for every example
SETTINGS = settings(
    max_examples=int(os.environ.get("JAXINTERP_PROPERTY_EXAMPLES", "15")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def _grid_faces(n: int) -> np.ndarray:
    faces = []
    for j in range(n - 1):
        for i in range(n - 1):
            a, b, c, d = j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i
            faces += [[a, b, c], [a, c, d]] if (i + j) % 2 == 0 else [[a, b, d], [b, c, d]]
    return np.asarray(faces, dtype=np.int32)


F = _grid_faces(N)


def _areas(V: np.ndarray) -> np.ndarray:
    return np.asarray(ji.signed_areas(V, F))


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


@st.composite
def pairs(draw):
    """`(V0, V1)`: a jittered unit grid centred at the origin and a smooth deformation of it."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    h = 1.0 / (N - 1)
    x, y = np.meshgrid(np.linspace(-0.5, 0.5, N), np.linspace(-0.5, 0.5, N))
    V0 = np.stack([x.ravel(), y.ravel()], axis=1)
    V0 = V0 + rng.uniform(-0.2, 0.2, V0.shape) * h
    # a polynomial perturbation of degrees 2 and 3 (not holomorphic: angles change as well)
    strength = draw(st.floats(0.0, 0.4))
    px, py = V0[:, 0], V0[:, 1]
    monomials = np.stack([px**2, px * py, py**2, px**3, px**2 * py, px * py**2, py**3], axis=1)
    W = V0 + strength * monomials @ rng.normal(size=(7, 2))
    W = W * np.array([1.0, draw(st.floats(0.6, 1.6))])  # an anisotropic stretch
    angle = draw(st.floats(-3.0, 3.0))
    scale = draw(st.floats(0.5, 2.0))
    shift = np.array([draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0))])
    V1 = scale * W @ _rotation(angle).T + shift
    a0, a1 = _areas(V0), _areas(V1)
    # valid in the source, no face flipped or nearly degenerate in the target
    assume(np.all(a0 > 0.2 * h * h) and np.all(a1 > 0.05 * np.median(a1)))
    return V0, V1


times = st.floats(0.05, 0.95)


def _solve(interp: ji.Interpolator, ts) -> np.ndarray:
    return np.asarray(interp(jnp.asarray(ts, dtype=float)))


def _size(X: np.ndarray) -> float:
    return float(np.abs(X - X.mean(axis=0)).max())


def _no_triangle_inequality_violations(V0, V1, blend, ts) -> bool:
    return all(ji.triangle_inequality_violations(V0, V1, F, t, blend).size == 0 for t in ts)


METRIC = [("lscm", "log"), ("lscm", "linear"), ("lscm", "sqrt")]
EDGE = [("bff", "log"), ("bff", "sqrt")]
COMBOS = METRIC + EDGE + [("arap", "log")]


def _interpolators(realize, blend, V0, V1, t):
    """Forward and reverse interpolators, their frames at `(0, t, 1)` and `(1, 1 - t, 0)`."""
    if realize in ("bff", "cetm"):
        assume(_no_triangle_inequality_violations(V0, V1, blend, (t,)))
    X = _solve(ji.Interpolator(V0, V1, F, blend=blend, realize=realize), [0.0, t, 1.0])
    Y = _solve(ji.Interpolator(V1, V0, F, blend=blend, realize=realize), [1.0, 1.0 - t, 0.0])
    return X, Y


@pytest.mark.parametrize("realize, blend", COMBOS)
@SETTINGS
@given(pair=pairs(), t=times)
def test_lagrange_symmetry_and_finite(realize, blend, pair, t):
    V0, V1 = pair
    X, Y = _interpolators(realize, blend, V0, V1, t)
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(Y))
    # Lagrange: the ends are the inputs, from either side
    for frame, want in ((X[0], V0), (X[2], V1), (Y[0], V0), (Y[2], V1)):
        np.testing.assert_allclose(frame, want, rtol=0, atol=1e-7 * _size(want))
    # Symmetry of the shape
    assert rigid_misfit(X[1], Y[1]) < 1e-6
    # No NaN in the distortions of the frame either
    K, D = ji.distortion(V0, X[1], F)
    K_err, D_err = ji.distortion_error(V0, V1, X[1], F)
    assert all(np.all(np.isfinite(np.asarray(a))) for a in (K, D, K_err, D_err))


@pytest.mark.parametrize("realize, blend", METRIC + EDGE)
@SETTINGS
@given(
    pair=pairs(),
    t=times,
    angle=st.floats(-3.0, 3.0),
    scale=st.sampled_from([1e-3, 0.25, 1.0, 7.0, 1e3]),
    shift=st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)),
)
def test_similarity_of_both_inputs_moves_the_frames(realize, blend, pair, t, angle, scale, shift):
    V0, V1 = pair
    if realize in ("bff", "cetm"):
        assume(_no_triangle_inequality_violations(V0, V1, blend, (t,)))
    move = lambda V: scale * np.asarray(V) @ _rotation(angle).T + np.asarray(shift)
    ts = [0.0, t, 1.0]
    X = _solve(ji.Interpolator(V0, V1, F, blend=blend, realize=realize), ts)
    Z = _solve(ji.Interpolator(move(V0), move(V1), F, blend=blend, realize=realize), ts)
    for k in range(3):
        want = move(X[k])
        np.testing.assert_allclose(Z[k], want, rtol=0, atol=1e-8 * _size(want))


@SETTINGS
@given(pair=pairs(), t=st.floats(-0.5, 1.5))
def test_log_blended_metrics_of_real_jacobians_cor_3_2(pair, t):
    V0, V1 = pair
    J = np.asarray(ji.face_jacobians(V0, V1, F))
    s = np.linalg.svd(J, compute_uv=False)
    K, D = s[:, 0] / s[:, 1], s[:, 0] * s[:, 1]
    # from the blended Jacobians (Alg. 2) ...
    st_ = np.linalg.svd(np.asarray(ji.blend_jacobians(J, t, "log")), compute_uv=False)
    # (for t < 0 the order of the singular values flips: the ratio of the larger to the smaller
    # is K^|t|)
    np.testing.assert_allclose(st_[:, 0] / st_[:, 1], K ** abs(t), rtol=1e-10)
    np.testing.assert_allclose(st_[:, 0] * st_[:, 1], D**t, rtol=1e-10)
    # ... and from the blended metrics (Alg. 1): eigenvalues lambda^t
    g = np.swapaxes(J, 1, 2) @ J
    lam = np.linalg.eigvalsh(np.asarray(ji.blend_metrics(g, t, "log")))  # ascending
    K_t, D_t = np.sqrt(lam[:, 1] / lam[:, 0]), np.sqrt(lam[:, 1] * lam[:, 0])
    np.testing.assert_allclose(K_t, K ** abs(t), rtol=1e-9)
    np.testing.assert_allclose(D_t, D**t, rtol=1e-9)
    if 0 <= t <= 1:  # the bound: between the identity's distortion (1) and the target's
        assert np.all((K_t >= 1 - 1e-12) & (K_t <= K * (1 + 1e-12)))
        lo, hi = np.minimum(1.0, D), np.maximum(1.0, D)
        assert np.all((D_t >= lo * (1 - 1e-12)) & (D_t <= hi * (1 + 1e-12)))
