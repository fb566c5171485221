"""The alignment rules (`jaxinterp.Centroid`, the default, and `jaxinterp.Anchors`; Alg. 4
line 12) against their closed forms.

`Centroid` moves the area-weighted centroid linearly and turns the frame so that its best-fit
rotation relative to the source (weighted by the source's lumped vertex areas) is `t theta`,
`theta` that of the target, in (-pi, pi]: a rigid copy of the source between a source and its
rotated, translated copy lands at `c0 + t d + R(t theta) (V0 - c0)`, and for any shape the
centroid and the best-fit angle of the result are those of the rule (NumPy references).
`Anchors(vertex, edge)` moves one vertex linearly and turns one edge by `t` times its principal
angle, moving the frame rigidly.
"""

import equinox as eqx
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji


def _shape():
    """`(V0, F)`: the 54-face disk, deformed (no symmetry), its centroid away from the origin."""
    V0, V1, F = meshes.disk_pair()
    return meshes.smooth_deformation(V0, F, strength=0.5, angle=0.3, shift=(0.3, -0.2)), F


@eqx.filter_jit  # one compiled program per rule, not an op-by-op dispatch per call
def _jit_place(rule, X, V0, V1, F, t):
    return rule(X, V0, V1, F, t)


def _place(rule, X, V0, V1, F, t):
    args = (jnp.asarray(X), jnp.asarray(V0), jnp.asarray(V1), jnp.asarray(F), jnp.asarray(t))
    return np.asarray(_jit_place(rule, *args))


def _best_fit_angle(X, V0, F):
    """NumPy reference: `arg sum_i w_i conj(P_i) Q_i`, `P`, `Q` centred at the area centroids,
    `w` the lumped vertex areas of `V0`."""
    w = np.zeros(len(V0))
    np.add.at(w, F.ravel(), np.repeat(meshes.signed_areas(V0, F) / 3, 3))
    P = V0 - meshes.area_centroid(V0, F)
    Q = X - meshes.area_centroid(X, F)
    return float(np.angle(np.sum(w * (P[:, 0] - 1j * P[:, 1]) * (Q[:, 0] + 1j * Q[:, 1]))))


@pytest.mark.parametrize("theta", [1.2, -2.9, 4.0])  # 4.0: its principal value 4 - 2 pi
@pytest.mark.parametrize("t", [0.0, 0.35, 1.0, 1.4])
def test_centroid_of_a_rigid_motion_is_the_closed_form(theta, t):
    V0, F = _shape()
    c0, d = meshes.area_centroid(V0, F), np.array([1.0, 0.5])
    V1 = c0 + d + meshes.rotate(V0 - c0, theta)
    X = meshes.rotate(V0, 0.4) + 5.0  # where a realization might leave the shape
    principal = np.angle(np.exp(1j * theta))
    want = c0 + t * d + meshes.rotate(V0 - c0, t * principal)
    np.testing.assert_allclose(_place(ji.Centroid(), X, V0, V1, F, t), want, rtol=0, atol=1e-13)


@pytest.mark.parametrize("t", [0.25, 0.8])
def test_centroid_places_any_shape_by_its_centroid_and_best_fit_angle(t):
    V0, F = _shape()
    V1 = meshes.smooth_deformation(V0, F, strength=1.0, angle=2.0)
    X = meshes.smooth_deformation(V0, F, strength=0.3, angle=-1.0)  # not a rigid copy of V0
    Y = _place(ji.Centroid(), X, V0, V1, F, t)
    c = (1 - t) * meshes.area_centroid(V0, F) + t * meshes.area_centroid(V1, F)
    np.testing.assert_allclose(meshes.area_centroid(Y, F), c, rtol=0, atol=1e-13)
    angle = _best_fit_angle(Y, V0, F)
    np.testing.assert_allclose(angle, t * _best_fit_angle(V1, V0, F), rtol=0, atol=1e-13)
    assert meshes.rigid_misfit(Y, X) < 1e-13  # moved rigidly


@pytest.mark.parametrize("theta", [2.0, 4.0])
@pytest.mark.parametrize("t", [0.0, 0.5, 1.0])
def test_anchors_move_the_vertex_linearly_and_turn_the_edge(theta, t):
    V0, F = _shape()
    V1 = meshes.rotate(meshes.smooth_deformation(V0, F, strength=0.5, angle=0.0), theta)
    vertex, edge = 7, (int(F[3, 0]), int(F[3, 1]))
    X = meshes.smooth_deformation(V0, F, strength=0.2, angle=1.0)
    Y = _place(ji.Anchors(vertex=vertex, edge=edge), X, V0, V1, F, t)
    np.testing.assert_allclose(Y[vertex], (1 - t) * V0[vertex] + t * V1[vertex], atol=1e-13)
    direction = lambda V: np.angle(complex(*(V[edge[1]] - V[edge[0]])))
    turn = np.angle(np.exp(1j * (direction(V1) - direction(V0))))  # in (-pi, pi]
    got = np.angle(np.exp(1j * (direction(Y) - direction(V0) - t * turn)))
    assert abs(got) < 1e-13
    assert meshes.rigid_misfit(Y, X) < 1e-13
