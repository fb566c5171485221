"""Pose-space IK (`jaxinterp.pose_ik`): targets made by known weights (and a known rigid motion)
are reached and the weights recovered, with LSCM and with Local/Global ARAP frames, each on its
default linear solver (the host Cholesky on the CPU); a strong regularization holds the
weights."""

import meshes
import numpy as np
import optimistix as optx
import pytest

import jaxinterp as ji


def _poses():
    V, F = meshes.grid(4)
    return [V, V * [1.3, 0.8], meshes.rotate(V + 0.05 * np.sin(3 * V[:, ::-1]), 0.5)], F


@pytest.fixture(scope="module")
def case():
    P, F = _poses()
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


def test_ik_through_arap_on_the_default_solver():
    """Local/Global ARAP frames on the host Cholesky (the CPU default): the weights that made
    the targets are recovered, and the host solver did the solves (its public counters)."""
    P, F = _poses()
    pb = ji.PoseBlend(P, F, realize="arap")
    solver = pb.realization.solver
    assert isinstance(solver, ji.Cholesky)
    w_true = np.array([0.3, 0.25, 0.45])
    X = np.asarray(pb(w_true))
    handles = np.array([0, 15, 6])
    calls = solver.host.stats().calls
    r = ji.pose_ik(pb, handles, X[handles], rigid=False)
    assert solver.host.stats().calls > calls
    assert r.result == optx.RESULTS.successful
    np.testing.assert_allclose(np.asarray(r.weights), w_true, atol=1e-7)
    assert float(np.max(r.handle_error)) < 1e-9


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
