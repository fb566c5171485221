"""Keyframe animation (`jaxinterp.Keyframes`): B-spline weights against SciPy, the Lagrange
property of the piecewise spline, C2 continuity of the B-spline frames across knots, and
gradients of the weights with respect to `t` and the key times against central differences (the
frames' gradients with respect to the weights are in test_pose_blend.py)."""

import jax
import meshes
import numpy as np
import pytest
from scipy.interpolate import BSpline

import jaxinterp as ji


def _poses(V, F, n):
    """`n` smooth poses of `(V, F)`: growing bends, stretches and turns."""
    out = [V]
    for k in range(1, n):
        a = k / n
        W = V * [1 + 0.3 * a, 1 - 0.2 * a] + 0.08 * np.sin(3 * V[:, ::-1] + k)
        out.append(meshes.rotate(W, 0.6 * a * (-1) ** k) + [0.2 * k, 0.0])
    return np.stack(out)


@pytest.mark.parametrize("kind", ["times", "uniform"])
@pytest.mark.parametrize("n", [3, 4, 6, 7])
def test_bspline_weights_are_scipys(kind, n):
    """`bspline_weights` is SciPy's B-spline basis on the same knots; convex at every t."""
    times = np.cumsum(np.r_[0.0, np.linspace(0.5, 1.5, n - 1)])
    p = min(3, n - 1)
    U = np.asarray(ji.bspline_knots(times, p, kind))
    assert U.shape == (n + p + 1,)
    t = np.linspace(times[0], times[-1], 41)
    W = np.asarray(jax.vmap(lambda s: ji.bspline_weights(s, U, p))(t))
    ref = np.stack([BSpline(U, np.eye(n)[i], p)(t[:-1]) for i in range(n)], axis=1)
    np.testing.assert_allclose(W[:-1], ref, atol=1e-14)
    assert np.all(W >= 0)
    np.testing.assert_allclose(W.sum(axis=1), 1, atol=1e-14)
    np.testing.assert_allclose(W[-1], np.eye(n)[-1], atol=1e-14)


def test_bspline_weight_gradients():
    """d w / d t and d w / d times against central differences."""
    times = np.array([0.0, 0.7, 1.5, 2.0, 3.2, 4.0])
    f = jax.jit(lambda t, times: ji.bspline_weights(t, ji.bspline_knots(times, 3), 3))
    t, h = 1.9, 1e-6
    gt = np.asarray(jax.jacfwd(f)(t, times))
    np.testing.assert_allclose(gt, (f(t + h, times) - f(t - h, times)) / (2 * h), atol=1e-8)
    gT = np.asarray(jax.jacfwd(f, argnums=1)(t, times))
    for k in range(len(times)):
        e = np.eye(len(times))[k] * h
        fd = (f(t, times + e) - f(t, times - e)) / (2 * h)
        np.testing.assert_allclose(gT[:, k], fd, atol=1e-8)


@pytest.fixture(scope="module")
def mesh():
    return meshes.grid(4)


def test_piecewise_passes_through_keys(mesh):
    """`"piecewise"` frames at the key times are the keys (Lagrange), and between keys are
    the two-pose interpolation of the segment."""
    V, F = mesh
    P = _poses(V, F, 3)
    times = np.array([0.0, 0.5, 2.0])
    kf = ji.Keyframes(P, times, F, spline="piecewise")
    X = np.asarray(kf(np.array([0.0, 0.25, 0.5, 2.0])))  # two frames a segment: one program
    for k, i in enumerate([0, 2, 3]):
        np.testing.assert_allclose(X[i], P[k], atol=1e-9)
    mid = np.asarray(ji.Interpolator(P[0], P[1], F)(np.array([0.0, 0.5])))
    np.testing.assert_allclose(X[1], mid[1], atol=1e-12)
    np.testing.assert_allclose(np.asarray(kf.weights(1.25)), [0, 0.5, 0.5], atol=1e-15)


@pytest.fixture(scope="module")
def bspline(mesh):
    V, F = mesh
    P = _poses(V, F, 6)
    times = np.array([0.0, 0.6, 1.0, 1.8, 2.4, 3.0])
    return P, times, F, ji.Keyframes(P, times, F)


def test_bspline_frames_c2_across_knots(bspline):
    """Second differences of the frames from the left and from the right of every inner knot
    agree to O(h) (a C1-only path would jump by O(1)); the ends are the first and last keys."""
    P, times, F, kf = bspline
    U = np.asarray(kf.knot_vector())
    inner = U[4:-4]
    assert inner.size == 2
    h = 1e-3
    offsets = np.array([-2, -1, 0, 1, 2]) * h
    t = np.concatenate([u + offsets for u in inner] + [times[[0, -1]]])
    X = np.asarray(kf(t))
    for j in range(inner.size):
        x = X[5 * j : 5 * j + 5]
        d2l = (x[2] - 2 * x[1] + x[0]) / h**2
        d2r = (x[4] - 2 * x[3] + x[2]) / h**2
        d1l, d1r = (x[2] - x[1]) / h, (x[3] - x[2]) / h
        scale = np.max(np.abs(d2l))
        assert scale > 0.1  # the motion really bends here
        assert np.max(np.abs(d2l - d2r)) < 0.02 * scale
        assert np.max(np.abs(d1l - d1r)) < 2 * h * scale + 1e-6
    np.testing.assert_allclose(X[-2], P[0], atol=1e-9)
    np.testing.assert_allclose(X[-1], P[-1], atol=1e-9)


def test_bspline_with_baxter(mesh):
    """`spline="bspline"` with Baxter's several-pose blend: over 4 keys a single cubic Bezier
    segment, so the weights are the Bernstein polynomials of `s = (t - t0) / (t3 - t0)`; the
    frames are `PoseBlend(..., realize="baxter")`'s at those weights and the ends the keys."""
    V, F = mesh
    P = _poses(V, F, 4)
    times = np.array([0.0, 0.4, 1.1, 2.0])
    kf = ji.Keyframes(P, times, F, realize="baxter")
    t = np.array([0.0, 0.7, 2.0])
    s = (t - times[0]) / (times[-1] - times[0])
    bernstein = np.stack([(1 - s) ** 3, 3 * s * (1 - s) ** 2, 3 * s**2 * (1 - s), s**3], axis=1)
    X = np.asarray(kf(t))
    ref = np.asarray(ji.PoseBlend(P, F, realize="baxter")(bernstein))  # the same program
    assert np.max(np.abs(ref[1] - ref[0])) > 0.1  # the frames depend on the weights
    np.testing.assert_allclose(X, ref, atol=1e-12)
    np.testing.assert_allclose(X[0], P[0], atol=1e-9)
    np.testing.assert_allclose(X[-1], P[-1], atol=1e-9)


def test_chordal_knots(mesh):
    """`knots="chordal"`: de Boor's averaging of the cumulated area-weighted RMS distances
    between consecutive poses, mapped onto the key times' range (a NumPy reference)."""
    V, F = mesh
    P = _poses(V, F, 6)
    times = np.array([1.0, 1.5, 2.0, 3.0, 3.5, 5.0])
    kf = ji.Keyframes(P, times, F, knots="chordal")
    A = meshes.signed_areas(V, F)
    m = np.zeros(len(V))
    np.add.at(m, F.ravel(), np.repeat(A / 3, 3))
    d = np.sqrt([np.sum(m[:, None] * (P[k + 1] - P[k]) ** 2) / m.sum() for k in range(5)])
    tau = times[0] + (times[-1] - times[0]) * np.r_[0, np.cumsum(d)] / d.sum()
    inner = [tau[j : j + 3].mean() for j in (1, 2)]
    expected = np.r_[[times[0]] * 4, inner, [times[-1]] * 4]
    np.testing.assert_allclose(np.asarray(kf.knot_vector()), expected, atol=1e-14)


def test_keyframes_errors(mesh):
    V, F = mesh
    P = _poses(V, F, 3)
    with pytest.raises(ValueError, match="increase strictly"):
        ji.Keyframes(P, [0.0, 1.0, 1.0], F)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        ji.Keyframes(P, [0.0, 1.0], F)
    with pytest.raises(ValueError, match="spline must be"):
        ji.Keyframes(P, [0.0, 1.0, 2.0], F, spline="catmull")
