"""Pose-space IK (`jaxinterp.pose_ik`): targets made by known weights (and a known rigid motion)
are reached and the weights recovered; a strong regularization holds the weights."""

import meshes
import numpy as np
import optimistix as optx
import pytest

import jaxinterp as ji


@pytest.fixture(scope="module")
def case():
    V, F = meshes.grid(4)
    P = [V, V * [1.3, 0.8], meshes.rotate(V + 0.05 * np.sin(3 * V[:, ::-1]), 0.5)]
    pb = ji.PoseBlend(P, F)
    w_true = np.array([0.2, 0.5, 0.3])
    X = np.asarray(pb(w_true))
    c = X.mean(axis=0)  # move the frame rigidly: the IK's rigid motion must absorb it
    X = meshes.rotate(X - c, 0.3) + c + [0.1, -0.2]
    return pb, w_true, X


def test_ik_recovers_known_weights(case):
    pb, w_true, X = case
    handles = np.array([0, 3, 12, 15, 6])
    r = ji.pose_ik(pb, handles, X[handles])
    assert r.result == optx.RESULTS.successful
    assert int(r.steps) < 100
    np.testing.assert_allclose(np.asarray(r.weights), w_true, atol=1e-7)
    assert float(np.max(r.handle_error)) < 1e-9
    np.testing.assert_allclose(np.asarray(r.vertices), X, atol=1e-8)
    assert abs(float(r.rotation) - 0.3) < 1e-6


def test_ik_regularization_holds_weights(case):
    pb, w_true, X = case
    handles = np.array([0, 3, 12, 15, 6])
    w_reg = np.array([1.0, 0.0, 0.0])
    r = ji.pose_ik(pb, handles, X[handles], regularization=1e8, w_reg=w_reg)
    np.testing.assert_allclose(np.asarray(r.weights), w_reg, atol=1e-4)
    assert float(np.max(r.handle_error)) > 1e-2  # the handles no longer reach their targets


def test_ik_errors(case):
    pb, _, X = case
    with pytest.raises(ValueError, match="outside"):
        ji.pose_ik(pb, np.array([0, 99]), X[:2])
    with pytest.raises(ValueError, match="repeat"):
        ji.pose_ik(pb, np.array([1, 1]), X[:2])
    with pytest.raises(ValueError, match="targets"):
        ji.pose_ik(pb, np.array([0, 1]), X[:3])
    with pytest.raises(ValueError, match="w0"):
        ji.pose_ik(pb, np.array([0, 1]), X[:2], w0=np.array([0.5, 0.1, 0.1]))
