"""The injective descent engine (`jaxinterp.inputs._descent`): the signed SVD, the largest
flip-free step, and the distortion energy's derivatives (used by `flatten` and `deform.arap`)."""

import numpy as np
import pytest
from meshes import grid, signed_areas

from jaxinterp.inputs._descent import DistortionEnergy, _signed_svd, max_step


def test_signed_svd_and_max_step(rng):
    J = rng.normal(size=(50, 2, 2))
    s1, s2, U, V = _signed_svd(J)
    np.testing.assert_allclose(U * np.stack([s1, s2], 1)[:, None, :] @ np.swapaxes(V, 1, 2), J)
    np.testing.assert_allclose(s1 * s2, np.linalg.det(J))
    assert (
        np.all(s1 >= np.abs(s2))
        and np.allclose(np.linalg.det(U), 1)
        and np.allclose(np.linalg.det(V), 1)
    )
    V0, F = grid(4)
    for _ in range(5):
        D = rng.normal(size=V0.shape)
        t, face = max_step(V0, D, F)
        assert 0 < t < np.inf
        areas = signed_areas(V0 + t * D, F)
        assert abs(areas[face]) <= 1e-9 and np.all(signed_areas(V0 + 0.999 * t * D, F) > 0)
    assert max_step(V0, np.ones_like(V0), F) == (np.inf, -1)  # a translation collapses nothing


@pytest.mark.parametrize("arap, sd", [(1.0, 0.0), (0.0, 1.0), (1.0, 0.01)])
def test_distortion_energy_derivatives(arap, sd, rng):
    """The gradient matches finite differences, and so does the Hessian where it needs no
    projection (every face stretched, so the twist eigenvalue is positive)."""
    V, F = grid(3)
    energy = DistortionEnergy(V[F], F, len(V), arap=arap, sd=sd)
    X = 1.6 * V @ np.array([[0.8, -0.6], [0.6, 0.8]]).T + 0.03 * rng.normal(size=V.shape)
    E, svd = energy.value(X)
    G = energy.gradient(svd).ravel()
    H = energy.hessian(svd).toarray()
    assert np.allclose(H, H.T) and np.linalg.eigvalsh(H).min() > -1e-9
    step = 1e-6
    for k in rng.choice(X.size, size=8, replace=False):
        dX = np.zeros(X.size)
        dX[k] = step
        Ep, svd_p = energy.value(X + dX.reshape(X.shape))
        Em, svd_m = energy.value(X - dX.reshape(X.shape))
        assert abs((Ep - Em) / (2 * step) - G[k]) <= 1e-6 * (1 + abs(G[k]))
        dG = (energy.gradient(svd_p).ravel() - energy.gradient(svd_m).ravel()) / (2 * step)
        np.testing.assert_allclose(dG, H[:, k], atol=1e-5 * (1 + np.abs(H).max()))
    assert energy.value(V)[0] == 0.0  # the rest pose
    Y = V.copy()
    Y[4] = [2.0, 2.0]  # drags the centre vertex across its neighbours
    assert energy.value(Y)[0] == np.inf
