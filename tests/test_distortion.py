"""Tests of the per-face distortions (Eq. 1, 11) and the distortion error of a frame (Eq. 5-6)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxinterp as ji

distortion = jax.jit(ji.distortion)
distortion_error = jax.jit(ji.distortion_error)

TRI = np.array([[0.2, -0.1], [1.7, 0.3], [0.5, 1.1]])  # a generic counter-clockwise triangle
F1 = np.array([[0, 1, 2]], dtype=np.int32)


def rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def apply(A: np.ndarray, V: np.ndarray, c=(0.0, 0.0)) -> np.ndarray:
    return V @ np.asarray(A).T + np.asarray(c)


def grid_mesh(n: int, rng: np.random.Generator, jitter: float = 0.03):
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    V = np.stack([x.ravel(), y.ravel()], axis=1) + rng.uniform(-jitter, jitter, (n * n, 2))
    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            F += [[a, b, d], [a, d, c]]
    return V, np.asarray(F, dtype=np.int32)


def kd(V0, Vt, F=F1):
    K, D = distortion(V0, Vt, F)
    return np.asarray(K), np.asarray(D)


def errs(V0, V1, Vt, F=F1):
    K_err, D_err = distortion_error(V0, V1, Vt, F)
    return np.asarray(K_err), np.asarray(D_err)


# ------------------------------------------------------------------------------------------------
# distortion
# ------------------------------------------------------------------------------------------------


def test_distortion_hand_worked_stretch():
    # x -> (2x, y): singular values 2 and 1, so K = 2/1 and D = 2 * 1
    V0 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    K, D = kd(V0, apply(np.diag([2.0, 1.0]), V0))
    np.testing.assert_allclose(K, [2.0], rtol=1e-14)
    np.testing.assert_allclose(D, [2.0], rtol=1e-14)
    # the same map on a generic triangle, and with its metric eigenvalues 4, 1: K = sqrt(4/1)
    K, D = kd(TRI, apply(np.diag([2.0, 1.0]), TRI))
    np.testing.assert_allclose([K[0], D[0]], [2.0, 2.0], rtol=1e-13)


def test_distortion_hand_worked_general_map():
    # J = [[2, 3], [0, 1]]: J^T J = [[4, 6], [6, 10]], eigenvalues 7 +- sqrt(45)
    J = np.array([[2.0, 3.0], [0.0, 1.0]])
    l1, l2 = 7 + np.sqrt(45.0), 7 - np.sqrt(45.0)
    K, D = kd(TRI, apply(J, TRI, (4.0, -1.0)))
    np.testing.assert_allclose(K, [np.sqrt(l1 / l2)], rtol=1e-13)
    np.testing.assert_allclose(D, [2.0], rtol=1e-13)  # sqrt(l1 l2) = det J


@pytest.mark.parametrize("s", [0.3, 1.0, 2.5])
@pytest.mark.parametrize("theta", [0.0, 0.9, -2.8])
def test_distortion_of_similarity_and_rotation(s, theta):
    K, D = kd(TRI, apply(s * rot(theta), TRI, (3.0, 7.0)))
    np.testing.assert_allclose(K, [1.0], rtol=1e-13)
    np.testing.assert_allclose(D, [s**2], rtol=1e-13)


def test_distortion_of_rigid_mesh(rng):
    V, F = grid_mesh(6, rng)
    K, D = kd(V, apply(rot(1.3), V, (-2.0, 0.5)), F)
    assert K.shape == D.shape == (len(F),)
    np.testing.assert_allclose(K, 1.0, rtol=1e-12)
    np.testing.assert_allclose(D, 1.0, rtol=1e-12)


def test_distortion_of_flipped_face_is_finite():
    # the reflection diag(-2, 1) composed with a rotation: singular values 2 and 1
    A = rot(0.4) @ np.diag([-2.0, 1.0])
    Vt = apply(A, TRI)
    K, D = kd(TRI, Vt)
    assert np.all(np.isfinite(K)) and np.all(np.isfinite(D))
    assert K[0] > 0 and D[0] > 0
    np.testing.assert_allclose([K[0], D[0]], [2.0, 2.0], rtol=1e-13)
    assert bool(ji.flipped_faces(Vt, F1)[0])
    assert not bool(ji.flipped_faces(TRI, F1)[0])


def test_flipped_faces_on_a_mesh(rng):
    V, F = grid_mesh(5, rng)
    assert not np.any(np.asarray(ji.flipped_faces(V, F)))
    Vm = V * np.array([-1.0, 1.0])  # a mirror flips every face
    assert np.all(np.asarray(ji.flipped_faces(Vm, F)))
    # collapsing a face to a segment counts as flipped (area 0)
    Vc = V.copy()
    a, b, c = F[0]
    Vc[c] = 0.5 * (Vc[a] + Vc[b])
    assert bool(ji.flipped_faces(Vc, F)[0])


def test_distortion_matches_svd_on_random_maps(rng):
    V, F = grid_mesh(7, rng)
    Vt = V + 0.05 * rng.normal(size=V.shape)
    K, D = kd(V, Vt, F)
    P0, P1 = V[F], Vt[F]
    E0 = np.stack([P0[:, 1] - P0[:, 0], P0[:, 2] - P0[:, 0]], axis=-1)
    E1 = np.stack([P1[:, 1] - P1[:, 0], P1[:, 2] - P1[:, 0]], axis=-1)
    s = np.linalg.svd(E1 @ np.linalg.inv(E0), compute_uv=False)
    np.testing.assert_allclose(K, s[:, 0] / s[:, 1], rtol=1e-11)
    np.testing.assert_allclose(D, s[:, 0] * s[:, 1], rtol=1e-11)


# ------------------------------------------------------------------------------------------------
# distortion_error, Eq. (5)-(6)
# ------------------------------------------------------------------------------------------------


def test_distortion_error_scalings():
    V1 = 2.0 * TRI  # D_phi = 4, K_phi = 1
    for scale, d_err in [
        (3.0, np.log(9.0) - np.log(4.0)),  # above [0, ln 4]
        (0.5, np.log(0.25)),  # below [0, ln 4]: ln 0.25 - 0
        (1.5, 0.0),  # inside
        (1.0, 0.0),  # the source
        (2.0, 0.0),  # the target
    ]:
        K_err, D_err = errs(TRI, V1, scale * TRI + np.array([1.0, -3.0]))
        np.testing.assert_allclose(D_err, [d_err], atol=1e-13)
        np.testing.assert_allclose(K_err, [0.0], atol=1e-13)


def test_distortion_error_shrinking_target():
    # D_phi = 1/4: the interval is [ln 1/4, 0], its ends swapped
    V1 = 0.5 * TRI
    for scale, d_err in [(2.0, np.log(4.0)), (0.25, np.log(1 / 16) - np.log(1 / 4)), (0.7, 0.0)]:
        _, D_err = errs(TRI, V1, scale * TRI)
        np.testing.assert_allclose(D_err, [d_err], atol=1e-13)


def test_distortion_error_conformal_part():
    # K_phi = 2 (map diag(2, 1)); a frame with K_t = 3 is ln 3 - ln 2 above, one with K_t = 1.5
    # is inside; D_t = 3 against D_phi = 2 is ln 3 - ln 2 above as well
    V1 = apply(np.diag([2.0, 1.0]), TRI)
    K_err, D_err = errs(TRI, V1, apply(rot(0.3) @ np.diag([1.0, 3.0]), TRI))
    np.testing.assert_allclose(K_err, [np.log(3.0) - np.log(2.0)], atol=1e-13)
    np.testing.assert_allclose(D_err, [np.log(3.0) - np.log(2.0)], atol=1e-13)
    K_err, D_err = errs(TRI, V1, apply(np.diag([1.5, 1.0]), TRI))
    np.testing.assert_allclose([K_err[0], D_err[0]], [0.0, 0.0], atol=1e-13)
    # a similarity: K_t = 1 = K_source, inside; D_t = 0.25 below [0, ln 2]
    K_err, D_err = errs(TRI, V1, apply(0.5 * rot(2.0), TRI))
    np.testing.assert_allclose([K_err[0], D_err[0]], [0.0, np.log(0.25)], atol=1e-13)


def test_distortion_error_is_zero_at_the_keyframes(rng):
    V0, F = grid_mesh(6, rng)
    V1 = V0 + 0.04 * rng.normal(size=V0.shape)
    for Vt in (V0, V1):
        K_err, D_err = errs(V0, V1, Vt, F)
        assert K_err.shape == D_err.shape == (len(F),)
        np.testing.assert_allclose(K_err, 0.0, atol=1e-12)
        np.testing.assert_allclose(D_err, 0.0, atol=1e-12)


def test_distortion_error_gradient_matches_finite_differences(rng):
    V0, F = grid_mesh(4, rng)
    V1 = V0 + 0.03 * rng.normal(size=V0.shape)
    Vt = V0 + 0.08 * rng.normal(size=V0.shape)
    assert not np.any(np.asarray(ji.flipped_faces(Vt, F)))

    def loss(Vt):
        K_err, D_err = ji.distortion_error(V0, V1, Vt, F)
        return jnp.sum(D_err**2 + K_err**2)

    # the frame is away from the kinks: every error clearly nonzero or clearly inside
    K_err, D_err = errs(V0, V1, Vt, F)
    assert np.count_nonzero(K_err) >= len(F) // 3 and np.count_nonzero(D_err) >= len(F) // 3
    K_phi, D_phi = kd(V0, V1, F)
    K_t, D_t = kd(V0, Vt, F)
    for x, end in [(np.log(K_t), 0.0), (np.log(K_t), np.log(K_phi))]:
        assert np.min(np.abs(x - end)) > 1e-4
    for x, end in [(np.log(D_t), 0.0), (np.log(D_t), np.log(D_phi))]:
        assert np.min(np.abs(x - end)) > 1e-4

    loss_jit = jax.jit(loss)
    grad = np.asarray(jax.jit(jax.grad(loss))(Vt))
    assert np.all(np.isfinite(grad))
    h = 1e-6
    fd = np.zeros_like(Vt)
    for i in range(Vt.shape[0]):
        for j in range(2):
            E = np.zeros_like(Vt)
            E[i, j] = h
            fd[i, j] = (float(loss_jit(Vt + E)) - float(loss_jit(Vt - E))) / (2 * h)
    scale = np.max(np.abs(fd))
    assert scale > 1e-2  # the gradient is not trivially zero
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6 * scale)


def test_distortion_error_gradient_is_finite_at_keyframes(rng):
    # at Vt = V0 every face is conformal (s1 = s2), the kink of K; the gradient must not be NaN
    V0, F = grid_mesh(4, rng)
    V1 = V0 + 0.03 * rng.normal(size=V0.shape)

    def loss(Vt):
        K_err, D_err = ji.distortion_error(V0, V1, Vt, F)
        return jnp.sum(D_err**2 + K_err**2)

    g = jax.jit(jax.grad(loss))
    for Vt in (V0, V1, 1.3 * V0):
        assert np.all(np.isfinite(np.asarray(g(Vt))))
