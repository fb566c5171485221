"""Baxter et al. 2008's ARAP interpolation, the paper's baseline (`jaxinterp.realize.Baxter`,
Sec. 7.2): per face `J_f(t) = R(t theta_f) blend(S_f, t)` with `J_f = R(theta_f) S_f`, the
angles unwrapped along a face tree, realized by an area-weighted Poisson solve.

References: the unwrapping against a sequential recursion along the tree; the polar blend against
its closed form `R(t theta) ((1 - t) I + t S)` (blend="sqrt"); a rotated source, whose frames are
the source turned by `t theta` (every face has the same rotation and no stretch); the endpoints
on a strong deformation and on the horse pair; gradients against central differences; and the
documented asymmetry (the Poisson solve is weighted by the source's areas). The paper's ordering
(LG-ARAP below Baxter in area error) is checked beside Local/Global, in
`tests/test_local_global.py`.
"""

import functools

import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp.realize._baxter import consistent_angles, polar_blend


def _rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


# ------------------------------------------------------------------------------------------------
# The units: angle unwrapping and the polar blend


def test_consistent_angles_unwrap_along_the_tree():
    """On a chain the unwrapped angles continue across +-pi; on a random tree they are the
    sequential recursion `theta_f = theta_parent + wrap(raw_f - raw_parent)` (roots: `raw_f`)."""
    n = 4
    raw = np.array([3.0, -3.0, 3.1, -3.1])
    parent = np.array([n, 0, 1, 2], dtype=np.int32)  # `n`: the root's parent
    theta = np.asarray(consistent_angles(jnp.asarray(raw), jnp.asarray(parent)))
    np.testing.assert_allclose(theta, [3.0, 2 * np.pi - 3.0, 3.1, 2 * np.pi - 3.1], atol=1e-14)

    rng = np.random.default_rng(3)
    n = 50
    parent = np.array([n] + [rng.integers(0, i) for i in range(1, n)], dtype=np.int32)
    raw = rng.uniform(-np.pi, np.pi, n)
    ref = np.empty(n)
    for f in range(n):  # parents come first
        p = parent[f]
        ref[f] = raw[f] if p == n else ref[p] + np.angle(np.exp(1j * (raw[f] - raw[p])))
    theta = np.asarray(consistent_angles(jnp.asarray(raw), jnp.asarray(parent)))
    np.testing.assert_allclose(theta, ref, atol=1e-12)


@pytest.mark.parametrize("t", [0.0, 0.3, 1.0, 1.5])
def test_polar_blend_is_the_closed_form(t):
    rng = np.random.default_rng(4)
    theta = rng.uniform(-3.0, 3.0, 6)
    A = rng.normal(size=(6, 2, 2))
    S = A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(2)  # symmetric positive definite
    J = np.stack([_rotation(a) for a in theta]) @ S
    got = np.asarray(polar_blend(jnp.asarray(J), jnp.asarray(theta), jnp.asarray(t), "sqrt"))
    want = np.stack([_rotation(t * a) for a in theta]) @ ((1 - t) * np.eye(2) + t * S)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


# ------------------------------------------------------------------------------------------------
# Frames


def test_rotated_source_turns_by_t_theta():
    V0, _, F = meshes.disk_pair()  # area centroid at the origin
    angle, shift = 2.5, np.array([0.4, -0.2])
    V1 = meshes.rotate(V0, angle) + shift
    ts = np.array([0.0, 0.3, 0.7, 1.0])
    X = np.asarray(ji.Interpolator(V0, V1, F, realize="baxter")(jnp.asarray(ts)))
    for k, t in enumerate(ts):
        want = meshes.rotate(V0, t * angle) + t * shift
        np.testing.assert_allclose(X[k], want, rtol=0, atol=1e-12)


ENDPOINT_TOL = 1e-7  # relative to the bounding-box diagonal
TIMES = (0.0, 0.5, 1.0)


@functools.cache
def _pair(name: str):
    if name == "small-strong":  # the 96-face disk: strong, smooth, rotated by 2 rad
        V, F = meshes.disk(4)
        return V, meshes.smooth_deformation(V, F, strength=1.0, angle=2.0), F
    return meshes.real("horse")


@pytest.mark.parametrize("blend", ["linear", "sqrt", "log"])
@pytest.mark.parametrize("name", ["small-strong", "horse"])
def test_endpoints(name, blend):
    # (the small mesh with a tight solver, as for the finite differences of `test_gradients`,
    # which shares the compiled program)
    V0, V1, F = _pair(name)
    realize = ji.Baxter(solver=ji.CG(rtol=1e-13)) if name == "small-strong" else "baxter"
    frame = ji.Interpolator(V0, V1, F, blend=blend, realize=realize).solve(jnp.asarray(TIMES))
    X = np.asarray(frame.vertices)
    e0 = np.max(np.linalg.norm(X[0] - V0, axis=1)) / meshes.bbox_diagonal(V0)
    e1 = np.max(np.linalg.norm(X[2] - V1, axis=1)) / meshes.bbox_diagonal(V1)
    flips = [int(np.sum(np.asarray(ji.flipped_faces(x, F)))) for x in X]
    print(f"{name} baxter {blend}: |X(0)-V0| {e0:.2e}, |X(1)-V1| {e1:.2e}, flips {flips}")
    assert e0 <= ENDPOINT_TOL
    assert e1 <= ENDPOINT_TOL
    assert flips == [0, 0, 0]
    assert np.all(np.asarray(frame.stats["converged"]))


def test_baxter_is_not_symmetric():
    """Documented exception to the symmetry of `tests/test_properties.py`: Baxter's
    area-weighted Poisson solve uses the source's areas."""
    rng = np.random.default_rng(1)
    s = np.linspace(-0.5, 0.5, 6)
    V0, F = meshes._grid(s, s)  # the 6 x 6 vertex grid of tests/test_properties.py
    V1 = V0 + 0.3 * np.stack([V0[:, 0] ** 2, V0[:, 0] * V0[:, 1]], axis=1) @ rng.normal(size=(2, 2))
    V1 = 1.5 * V1 @ _rotation(1.0).T
    assert np.all(meshes.signed_areas(V1, F) > 0)
    X = np.asarray(ji.Interpolator(V0, V1, F, realize="baxter")(jnp.asarray([0.3])))[0]
    Y = np.asarray(ji.Interpolator(V1, V0, F, realize="baxter")(jnp.asarray([0.7])))[0]
    assert meshes.rigid_misfit(X, Y) > 1e-5


def test_gradients():
    """`jax.grad` (implicit derivatives of the Poisson solve) against central differences.

    A scalar loss `sum(W * frame)` (random `W`) at t = 0.4 on the 96-face disk under a moderate
    deformation; directional derivatives along random directions for `V0` and `V1`.
    """
    V, F = meshes.disk(4)
    V0, V1 = V, meshes.smooth_deformation(V, F, strength=0.5, angle=0.6, shift=(0.2, 0.1))
    rng = np.random.default_rng(11)
    W = jnp.asarray(rng.standard_normal(V0.shape))
    dV0 = rng.uniform(-1, 1, V0.shape)
    dV1 = rng.uniform(-1, 1, V0.shape)
    t = 0.4
    realize = ji.Baxter(solver=ji.CG(rtol=1e-13))

    def loss(t, V0, V1):
        frame = ji.Interpolator(V0, V1, F, blend="log", realize=realize).solve(t)
        return jnp.sum(W * frame.vertices)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))
    g_t, g_0, g_1 = (np.asarray(g) for g in grad(jnp.asarray(t), jnp.asarray(V0), jnp.asarray(V1)))
    assert all(np.all(np.isfinite(g)) for g in (g_t, g_0, g_1))

    def batched(ts, V0, V1):  # three times in one call (test_endpoints' compiled program)
        X = ji.Interpolator(V0, V1, F, blend="log", realize=realize)(jnp.asarray(ts))
        return np.asarray(jnp.sum(W * X, axis=(1, 2)))

    h = 1e-4
    hv = 1e-4 * meshes.bbox_diagonal(V0)
    Lt = batched((t - h, t + h, t), V0, V1)
    fd = {
        "t": (Lt[1] - Lt[0]) / (2 * h),
        "V0": (batched((t,) * 3, V0 + hv * dV0, V1)[0] - batched((t,) * 3, V0 - hv * dV0, V1)[0])
        / (2 * hv),
        "V1": (batched((t,) * 3, V0, V1 + hv * dV1)[0] - batched((t,) * 3, V0, V1 - hv * dV1)[0])
        / (2 * hv),
    }
    ad = {"t": float(g_t), "V0": float(np.sum(g_0 * dV0)), "V1": float(np.sum(g_1 * dV1))}
    for k in fd:
        err = abs(ad[k] - fd[k]) / abs(fd[k])
        print(f"baxter d/d{k}: implicit {ad[k]:+.10e}  FD {fd[k]:+.10e}  rel {err:.1e}")
        assert err <= 1e-4, k
