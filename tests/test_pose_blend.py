"""Pose blending (`jaxinterp.PoseBlend`): the two bounds of log blending at every face, the
two-pose reduction to `Interpolator`, gradients against central differences, weight checks."""

import os

import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import jaxinterp as ji
from jaxinterp.blend._pose_kernel import blend_margin

SETTINGS = settings(
    max_examples=int(os.environ.get("JAXINTERP_PROPERTY_EXAMPLES", "15")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
N_POSES = 4


def random_poses(seed: int, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """`N_POSES` poses: the rest mesh, then random smooth deformations, each rotated (up to
    +-2.5 rad) and shifted; none flips a face."""
    rng = np.random.default_rng(seed)
    poses = [V]
    while len(poses) < N_POSES:
        k = rng.uniform(1, 4, size=(2, 2))
        amp = rng.uniform(0.02, 0.12, size=2)
        W = V * rng.uniform(0.5, 1.8, size=2)
        W = W + amp * np.sin(V @ k + rng.uniform(0, 6, size=2))
        W = meshes.rotate(W, rng.uniform(-2.5, 2.5)) + rng.normal(size=2)
        if np.all(meshes.signed_areas(W, F) > 1e-4):
            poses.append(W)
    return np.stack(poses)


def np_jacobians(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """The Jacobians `(P, F, 2, 2)` of every pose relative to the first (NumPy)."""
    E = lambda X: np.stack([X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]], axis=-1)
    J = np.stack([E(X) @ np.linalg.inv(E(P[0])) for X in P])
    J[0] = np.eye(2)
    return J


@pytest.fixture(scope="module")
def mesh():
    return meshes.grid(5)


@jax.jit
def _bounds(J, w, theta):
    """The blended Jacobians `J_w` of the three blends."""
    return {b: ji.blend_pose_jacobians(J, w, theta, b) for b in ("log", "linear", "sqrt")}


def _log_KD(J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`log K`, `log D` from NumPy's SVD (an independent reference)."""
    s = np.linalg.svd(J, compute_uv=False)
    return np.log(s[..., 0] / s[..., 1]), np.log(s[..., 0] * s[..., 1])


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), data=st.data())
def test_log_blend_bounds_every_face(mesh, seed, data):
    """For convex weights, at every face: log D_w == sum w_i log D_i (1e-12) and
    log K_w <= sum w_i log K_i; linear blending's area only grows (log det is concave)."""
    V, F = mesh
    P = random_poses(seed, V, F)
    J = np_jacobians(P, F)
    raw = data.draw(st.lists(st.floats(0.0, 1.0), min_size=N_POSES, max_size=N_POSES))
    w = np.asarray(raw) + 1e-3
    w /= w.sum()
    theta = np.asarray(ji.pose_angles(J, np.zeros(N_POSES)))
    out = _bounds(J, w, theta)
    lK, lD = _log_KD(J)
    K_sum, D_sum = w @ lK, w @ lD
    K_log, D_log = _log_KD(np.asarray(out["log"]))
    np.testing.assert_allclose(D_log, D_sum, rtol=0, atol=1e-12)
    assert np.all(K_log <= K_sum + 1e-12)
    _, D_lin = _log_KD(np.asarray(out["linear"]))
    assert np.all(D_lin >= D_sum - 1e-12)
    # The rotation of J_w is the weighted mean of the unwrapped angles.
    for blend in ("log", "linear", "sqrt"):
        Jw = np.asarray(out[blend])
        angle = np.arctan2(Jw[:, 1, 0] - Jw[:, 0, 1], Jw[:, 0, 0] + Jw[:, 1, 1])
        d = angle - w @ theta
        np.testing.assert_allclose(np.sin(d), 0, atol=1e-12)


def test_two_pose_kernel_is_the_paper_blend(mesh):
    """With w = (1 - t, t) the metric of J_w is `blend_metrics(g, t)` (Eq. 2-4) for the three
    blends, also at equal singular values (a similarity pose) and for t outside [0, 1]."""
    V, F = mesh
    P = random_poses(3, V, F)
    J = np.stack([np.eye(2)[None].repeat(len(F), 0), np.asarray(ji.face_jacobians(V, P[1], F))])
    J[1, 0] = 1.7 * np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    theta = np.asarray(ji.pose_angles(J, np.zeros(2)))
    g = np.swapaxes(J[1], -1, -2) @ J[1]
    for t in (0.3, 0.8, -0.2, 1.1):
        out, ref = _bounds(J, np.array([1 - t, t]), theta), _paper_metrics(g, t)
        for blend in ("log", "linear", "sqrt"):
            Jw = np.asarray(out[blend])
            got = np.swapaxes(Jw, -1, -2) @ Jw
            np.testing.assert_allclose(got, np.asarray(ref[blend]), rtol=0, atol=1e-12)


@jax.jit
def _paper_metrics(g, t):
    return {b: ji.blend_metrics(g, t, b) for b in ("log", "linear", "sqrt")}


@pytest.fixture(scope="module")
def pair():
    V, F = meshes.disk(3)
    return V, meshes.smooth_deformation(V, F), F


def test_two_poses_equal_interpolator(pair):
    """PoseBlend([V0, V1])((1 - t, t)) is Interpolator(V0, V1)(t) to 1e-12 of the mesh size."""
    V0, V1, F = pair
    t = np.array([0.0, 0.35, 1.0, 1.3])
    A = np.asarray(ji.Interpolator(V0, V1, F)(t))
    B = np.asarray(ji.PoseBlend([V0, V1], F)(np.stack([1 - t, t], axis=1)))
    np.testing.assert_allclose(B, A, rtol=0, atol=1e-12 * meshes.bbox_diagonal(V1))


@pytest.mark.parametrize("realize", ["bff", "cetm"])
def test_edge_length_realizations_blend_poses(pair, realize):
    """BFF and CETM realize the poses' blended edge lengths: with two poses they are
    `Interpolator`'s frames, and at a pose's own weights (Lagrange) they give that pose."""
    V0, V1, F = pair
    t = np.array([0.0, 0.35, 1.0])
    A = np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(t))
    pb = ji.PoseBlend([V0, V1, 1.5 * meshes.rotate(V1, 0.3)], F, realize=realize)
    w = np.concatenate([np.stack([1 - t, t, 0 * t], axis=1), [[0.0, 0.0, 1.0]]])
    B = np.asarray(pb(w))  # one batched call: one compilation
    np.testing.assert_allclose(B[:3], A, rtol=0, atol=1e-10 * meshes.bbox_diagonal(V1))
    np.testing.assert_allclose(B[3], pb.poses[2], rtol=0, atol=1e-9 * meshes.bbox_diagonal(V1))


def coil() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A strip `(V, F)` and its pose `C` coiled into a spiral: its faces turn by 0 to 7 rad, so
    their angles span more than a turn and only Baxter's face-tree unwrapping keeps them
    continuous (a principal-value rule would wrap some of them)."""
    V, F = meshes.square_cells(12, 2)
    V = V / [12, 10]
    a = 7.0 * V[:, 0]
    r = 0.4 + 0.12 * a - V[:, 1]
    return V, np.stack([r * np.cos(a), r * np.sin(a)], axis=1), F


def test_baxter_blends_poses():
    """Baxter for several poses: with the weights (1 - t, t, 0) it is `Interpolator(...,
    realize="baxter")` to 1e-10 of the mesh size, on a coil whose rotations exceed a turn
    (where the face tree matters: LSCM's frames differ by 10% there), and at a pose's own
    weights it gives that pose."""
    V, C, F = coil()
    t = np.array([0.0, 0.3, 0.7, 1.0])
    A = np.asarray(ji.Interpolator(V, C, F, realize="baxter")(t))
    third = meshes.rotate(V * [1.2, 0.9], 0.4)
    pb = ji.PoseBlend([V, C, third], F, realize="baxter")
    w = np.concatenate([np.stack([1 - t, t, 0 * t], axis=1), [[0.0, 0.0, 1.0]]])
    B = np.asarray(pb(w))  # one batched call: one compilation
    d = meshes.bbox_diagonal(C)
    np.testing.assert_allclose(B[:4], A, rtol=0, atol=1e-10 * d)
    np.testing.assert_allclose(B[4], third, rtol=0, atol=1e-10 * d)
    np.testing.assert_allclose(B[0], V, rtol=0, atol=1e-10 * d)
    np.testing.assert_allclose(B[3], C, rtol=0, atol=1e-10 * d)
    theta = np.asarray(
        ji.realize._baxter.pose_angles(
            pb.pose_jacobians(), pb.pose_rotations(), pb.conn.face_parent
        )
    )
    assert np.ptp(theta[1]) > 2 * np.pi  # the coil's face angles really span more than a turn
    np.testing.assert_allclose(theta[0], 0.0, atol=0)


@pytest.fixture(scope="module")
def three(mesh):
    V, F = mesh
    P = random_poses(7, V, F)[:3]
    return P, F, ji.PoseBlend(P, F)


def test_gradients_weights_and_poses(three):
    """`jax.grad` of a frame functional w.r.t. the weights and the poses against central
    differences (directions keeping the weights' sum)."""
    P, F, pb = three
    rng = np.random.default_rng(1)
    R = rng.normal(size=(P.shape[1], 2))
    w = np.array([0.5, 0.2, 0.3])
    loss = lambda P, w: jnp.sum(R * ji.PoseBlend(P, F)(w))
    gP, gw = jax.grad(loss, argnums=(0, 1))(jnp.asarray(P), jnp.asarray(w))
    d = np.array([1.0, -2.0, 1.0])
    D = rng.normal(size=P.shape) * 0.1
    h = 1e-5
    fd = (loss(P, w + h * d) - loss(P, w - h * d)) / (2 * h)
    np.testing.assert_allclose(np.asarray(gw) @ d, fd, rtol=1e-6, atol=1e-9)
    fd = (loss(P + h * D, w) - loss(P - h * D, w)) / (2 * h)
    np.testing.assert_allclose(np.sum(np.asarray(gP) * D), fd, rtol=1e-6, atol=1e-9)


def test_frames_at_the_poses(three):
    """w = e_i gives pose i (rigidly placed by the generalized Centroid rule, so exactly pose i
    up to the solver's precision)."""
    P, F, pb = three
    for i in range(3):  # single rows: the program of the gradient test's differences
        X = np.asarray(pb(np.eye(3)[i]))
        np.testing.assert_allclose(X, P[i], atol=1e-9 * meshes.bbox_diagonal(P[i]))


class _OnlyPairs(ji.AbstractRealization):
    """A plug-in realization that reads the pair's Jacobians (neither a soup nor an edge-length
    realization): `PoseBlend` has no frame to hand it."""

    def __call__(self, interp, t):
        return interp.V0 + t * (interp.V1 - interp.V0), {}


def test_weight_errors(three):
    P, F, pb = three
    with pytest.raises(ValueError, match="sum to 1"):
        pb(np.array([0.5, 0.2, 0.2]))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        pb(np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match="finite"):
        pb(np.array([np.nan, 0.5, 0.5]))
    with pytest.raises(ValueError, match="reference"):
        ji.PoseBlend(P, F, reference=3)
    with pytest.raises(ValueError, match=r"soup or edge-length .* or Baxter's \('baxter',\)"):
        ji.PoseBlend(P, F, realize=_OnlyPairs())
    flipped = P.copy()
    flipped[2, :, 0] *= -1
    with pytest.raises(ValueError, match=r"poses\[2\]"):
        ji.PoseBlend(flipped, F)


def test_linear_outside_simplex_refused(three):
    """Linear blending extrapolates only while the blended metric stays positive definite."""
    P, F, _ = three
    J = np.asarray(ji.PoseBlend(P, F).pose_jacobians())
    w = np.array([11.0, -5.0, -5.0])
    margin = np.asarray(blend_margin(J, w, "linear"))
    assert np.any(margin <= 0)  # the case really is undefined somewhere
    lin = ji.PoseBlend(P, F, blend="linear")
    with pytest.raises(ValueError, match="positive definite on"):
        lin(w)
