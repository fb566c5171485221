"""Tests of the corner Laplace-Beltrami operator `Delta_cor` of a blended soup (Sec. 6.1.1).

References: libigl's cotan matrix (`-igl.cotmatrix(V, F)` is the positive semi-definite cotan
Laplacian) for the compatible soups at t = 0 and t = 1, the decomposition `E^T A_F^{-1} E / 4`
(symmetric PSD) for the blended ones, and a triangle worked by hand.
"""

import igl
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest
import scipy.sparse

from jaxinterp.blend._blend import blend_jacobians, face_jacobians
from jaxinterp.geometry._connectivity import connectivity
from jaxinterp.geometry._laplacian import (
    EdgeLaplacian,
    corner_laplacian,
    cotangents,
    edge_laplacian,
)
from jaxinterp.geometry._soup import soup_triangles

BLENDS = ("log", "linear", "sqrt")


TIMES = (0.0, 0.5, 1.0)


@jax.jit
def _all_soups(V0, V1, conn, ts):
    """Soup triangles and corner-Laplacian weights for every blend and every `t` in `ts`, in one
    compiled call per mesh (compiling per blend and mesh would dominate the test time)."""
    J = face_jacobians(V0, V1, conn.F)
    out = {}
    for blend in BLENDS:

        def one(t, blend=blend):
            P = soup_triangles(V0, conn.F, blend_jacobians(J, t, blend))
            return P, corner_laplacian(P, conn).weights

        out[blend] = jax.vmap(one)(ts)
    return out


class Soups:
    """The soups of a pair `(V0 -> V1, F)` at `TIMES` for every blend."""

    def __init__(self, V0, V1, F):
        self.V0, self.V1, self.F = V0, V1, F
        self.conn = connectivity(np.asarray(F), V0.shape[0])
        out = _all_soups(jnp.asarray(V0), jnp.asarray(V1), self.conn, jnp.asarray(TIMES))
        self._out = {b: (np.asarray(P), np.asarray(w)) for b, (P, w) in out.items()}

    def soup(self, blend: str, t: float) -> np.ndarray:
        return self._out[blend][0][TIMES.index(t)]

    def laplacian(self, blend: str, t: float) -> EdgeLaplacian:
        w = self._out[blend][1][TIMES.index(t)]
        return EdgeLaplacian(self.conn.edges, jnp.asarray(w), self.conn.n_vertices)


def scipy_csr(L: EdgeLaplacian) -> scipy.sparse.csr_matrix:
    """The matrix of `L` as SciPy CSR, assembled in NumPy from its edge list and weights.

    An independent assembly (not `to_bcoo`, which `test_to_bcoo` checks against this one), so
    that a bug in `to_bcoo` does not mask the checks of the weights themselves.
    """
    i, j = np.asarray(L.edges).T
    w = np.asarray(L.weights)
    n = L.n_vertices
    A = scipy.sparse.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
    A = A + A.T
    return (scipy.sparse.diags(np.asarray(A.sum(axis=1)).ravel()) - A).tocsr()


def dense(L: EdgeLaplacian) -> np.ndarray:
    return scipy_csr(L).toarray()


def igl_laplacian(V, F) -> scipy.sparse.csr_matrix:
    return -igl.cotmatrix(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)).tocsr()


# ------------------------------------------------------------------------------------------------
# Fixtures: the generated meshes with a smooth deformation, and the real coarse pairs


@pytest.fixture(scope="module", params=[*meshes.MESHES, "real:horse"])
def pair(request):
    name = request.param
    if name.startswith("real:"):
        return Soups(*meshes.real(name.split(":")[1]))
    V0, F = meshes.MESHES[name]()
    return Soups(V0, meshes.smooth_deformation(V0, F), F)


# ------------------------------------------------------------------------------------------------
# Compatible soups: the cotan Laplacian of the source and of the target


@pytest.mark.parametrize("blend", BLENDS)
@pytest.mark.parametrize("t", [0.0, 1.0])
def test_compatible_soup_is_cotan_laplacian(pair, blend, t):
    V0, V1, F = pair.V0, pair.V1, pair.F
    L = pair.laplacian(blend, t)
    ref = igl_laplacian(V0 if t == 0 else V1, F)
    scale = abs(ref).max()
    if V0.shape[0] <= 200:
        err = np.max(np.abs(dense(L) - ref.toarray()))
    else:  # compare the sparse entries (same pattern: the mesh's edges plus the diagonal)
        diff = scipy_csr(L) - ref
        err = abs(diff).max()
        assert scipy_csr(L).nnz == ref.nnz
    # Exact at t = 0 (the soup is the source itself); at t = 1 the soup is J (V0 - p0), equal to
    # the target's triangle up to a few ulps of the Jacobian.
    assert err <= 1e-12 * max(scale, 1.0), (err, scale)


# ------------------------------------------------------------------------------------------------
# Blended (incompatible) soups: symmetric, PSD, constants in the kernel


def _psd_checks(L: EdgeLaplacian):
    M = dense(L)
    np.testing.assert_array_equal(M, M.T)
    lam = np.linalg.eigvalsh(M)
    assert lam[0] >= -1e-10 * lam[-1], (lam[0], lam[-1])
    ones = np.ones(M.shape[0])
    assert np.max(np.abs(M @ ones)) <= 1e-12 * np.max(np.abs(M))
    # Only the constants: the mesh is connected, so the second eigenvalue is positive.
    assert lam[1] > 1e-8 * lam[-1]


@pytest.fixture(scope="module", params=["real:horse", "strong:disk", "strong:grid"])
def strong_pair(request):
    kind, name = request.param.split(":")
    if kind == "real":
        return Soups(*meshes.real(name))
    V, F = meshes.MESHES[name]()
    V0 = meshes.normalize(V, F)
    return Soups(V0, meshes.strong_deformation(V0, F), F)


@pytest.mark.parametrize("blend", BLENDS)
def test_blended_soup_laplacian_is_symmetric_psd(strong_pair, blend):
    V0, V1, F = strong_pair.V0, strong_pair.V1, strong_pair.F
    L = strong_pair.laplacian(blend, 0.5)
    # The soup is really incompatible: Delta_cor differs from both cotan Laplacians.
    for V in (V0, V1):
        assert abs(scipy_csr(L) - igl_laplacian(V, F)).max() > 1e-3
    _psd_checks(L)


def test_blended_soup_negative_cotangents_still_psd():
    """A soup with obtuse triangles (negative edge weights) is still PSD (E^T A^-1 E / 4)."""
    V, F = meshes.sliver()
    V0 = meshes.normalize(V, F)
    soups = Soups(V0, meshes.strong_deformation(V0, F), F)
    for blend in BLENDS:
        L = soups.laplacian(blend, 0.5)
        assert np.min(np.asarray(L.weights)) < 0  # the test is not vacuous
        _psd_checks(L)


def test_delta_cor_factorization(strong_pair):
    """`x^T Delta_cor x = sum_f |grad_f x|^2 A_f` on the soup triangles (`E^T A^-1 E / 4`)."""
    V0, F = strong_pair.V0, strong_pair.F
    P = strong_pair.soup("log", 0.5)
    L = strong_pair.laplacian("log", 0.5)
    x = np.random.default_rng(1).normal(size=V0.shape[0])
    # Per face: the gradient of the linear interpolant of x[F[f]] on the soup triangle P[f].
    E = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=1)  # (F, 2, 2), rows are edges
    dx = np.stack([x[F[:, 1]] - x[F[:, 0]], x[F[:, 2]] - x[F[:, 0]]], axis=1)
    grad = np.linalg.solve(E, dx[..., None])[..., 0]
    area = 0.5 * np.abs(np.linalg.det(E))
    expected = np.sum(area * np.sum(grad**2, axis=1))
    assert float(x @ dense(L) @ x) == pytest.approx(expected, rel=1e-10)
    assert float(L.energy(jnp.asarray(x))) == pytest.approx(expected / 2, rel=1e-10)


# ------------------------------------------------------------------------------------------------
# EdgeLaplacian operations


def test_to_bcoo(strong_pair):
    """`to_bcoo().todense()` is the matrix of the edge list (under strict dtype promotion)."""
    V0 = strong_pair.V0
    L = strong_pair.laplacian("log", 0.5)
    M = L.to_bcoo()
    assert M.shape == (V0.shape[0], V0.shape[0])
    np.testing.assert_allclose(
        np.asarray(M.todense()), dense(L), rtol=0, atol=1e-13 * np.abs(dense(L)).max()
    )


def test_bcoo_matvec(strong_pair, rng):
    """The BCOO matrix times `x` is `L.mv(x)`."""
    V0 = strong_pair.V0
    L = strong_pair.laplacian("linear", 0.5)
    x = jnp.asarray(rng.normal(size=(V0.shape[0], 2)))
    ref = np.asarray(L.mv(x))
    np.testing.assert_allclose(
        np.asarray(L.to_bcoo() @ x), ref, rtol=0, atol=1e-12 * np.abs(ref).max()
    )


def test_mv_diagonal_energy_match_matrix(strong_pair, rng):
    L = strong_pair.laplacian("linear", 0.5)
    M = dense(L)
    n = M.shape[0]
    x = rng.normal(size=n)
    X = rng.normal(size=(n, 2))
    np.testing.assert_allclose(
        np.asarray(L.mv(jnp.asarray(x))),
        M @ x,
        rtol=0,
        atol=1e-12 * np.abs(M).max() * np.abs(x).sum(),
    )
    np.testing.assert_allclose(
        np.asarray(L.mv(jnp.asarray(X))),
        M @ X,
        rtol=0,
        atol=1e-12 * np.abs(M).max() * np.abs(X).sum(),
    )
    np.testing.assert_allclose(np.asarray(L.diagonal()), np.diag(M), rtol=1e-13, atol=0)
    assert float(L.energy(jnp.asarray(x))) == pytest.approx(x @ M @ x / 2, rel=1e-11)
    assert float(L.energy(jnp.asarray(X))) == pytest.approx(np.trace(X.T @ M @ X) / 2, rel=1e-11)


def test_edge_laplacian_is_jittable_and_differentiable(rng):
    """`mv` and `energy` under jit, and the gradient of the energy is `L x`."""
    V, F = meshes.disk()
    conn = connectivity(F, V.shape[0])
    L = jax.jit(corner_laplacian)(jnp.asarray(V)[conn.F], conn)
    x = jnp.asarray(rng.normal(size=(V.shape[0], 2)))
    g = jax.jit(jax.grad(lambda L, x: L.energy(x), argnums=1))(L, x)
    np.testing.assert_allclose(
        np.asarray(g), np.asarray(jax.jit(lambda L, x: L.mv(x))(L, x)), rtol=1e-12, atol=1e-12
    )


# ------------------------------------------------------------------------------------------------
# Worked by hand


def test_cotangents_right_isosceles_triangle():
    # Corners (0,0), (1,0), (0,1): angles 90, 45, 45 degrees.
    P = jnp.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    np.testing.assert_allclose(np.asarray(cotangents(P)), [[0.0, 1.0, 1.0]], atol=1e-15)
    # Invariant under rotation, translation and scale; defined for any CCW triangle.
    c, s = np.cos(0.7), np.sin(0.7)
    Q = 3.0 * P @ jnp.array([[c, s], [-s, c]]) + jnp.array([2.0, -5.0])
    np.testing.assert_allclose(np.asarray(cotangents(Q)), [[0.0, 1.0, 1.0]], atol=1e-14)
    # An equilateral triangle: cot 60 = 1/sqrt(3) at every corner.
    E = jnp.array([[[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]]])
    np.testing.assert_allclose(
        np.asarray(cotangents(E)), np.full((1, 3), 1 / np.sqrt(3)), rtol=1e-14
    )


def test_one_triangle_laplacian_by_hand():
    V, F = meshes.one_triangle()
    conn = connectivity(F, 3)
    L = corner_laplacian(jnp.asarray(V)[conn.F], conn)
    # Edge weights cot / 2 of the opposite corner: (1,2) opposite the right angle has weight 0,
    # the legs (0,1) and (0,2) weight 1/2.
    expected = np.array([[1.0, -0.5, -0.5], [-0.5, 0.5, 0.0], [-0.5, 0.0, 0.5]])
    np.testing.assert_allclose(dense(L), expected, atol=1e-15)
    np.testing.assert_allclose(dense(L), igl_laplacian(V, F).toarray(), atol=1e-15)


def test_edge_laplacian_sums_half_edges():
    """`edge_laplacian` sums both half edges' cot / 2 onto their edge."""
    cot = jnp.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    face_edges = jnp.array([[0, 1, 2], [2, 3, 4]])
    edges = jnp.array([[0, 1], [1, 2], [0, 2], [2, 3], [0, 3]])
    L = edge_laplacian(cot, face_edges, edges, 4)
    np.testing.assert_allclose(np.asarray(L.weights), [0.5, 1.0, 1.5 + 2.0, 2.5, 3.0])
