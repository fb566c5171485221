"""ARAP handle deformation (`jaxinterp.deform.arap`)."""

import warnings

import numpy as np
import pytest
from conftest import data_path
from meshes import bbox_diagonal, grid, rotate, signed_areas

import jaxinterp as ji
from jaxinterp.deform import arap
from jaxinterp.deform._arap import _cotan_laplacian, _local


def _strip(nx=13, ny=4, length=3.0):
    from meshes import _grid

    return _grid(np.linspace(0.0, length, nx), np.linspace(0.0, 0.75, ny))


def _bend(V):
    """Handles: the left column stays, the right column turns by 60 degrees about the
    strip's centre-left."""
    left = np.flatnonzero(V[:, 0] == V[:, 0].min())
    right = np.flatnonzero(V[:, 0] == V[:, 0].max())
    handles = np.concatenate([left, right])
    c = np.array([V[:, 0].max() / 2, V[:, 1].mean()])
    targets = np.concatenate([V[left], rotate(V[right] - c, np.pi / 3) + c])
    return handles, targets


def _energy(V, F, X):
    import jax.numpy as jnp

    _, cot = _cotan_laplacian(V, F)
    _, e = _local(jnp.asarray(X), jnp.asarray(V[F]), jnp.asarray(F), jnp.asarray(cot))
    return float(e)


def _one_step_moves(V, F, X, handles):
    """How far one more Local/Global step moves the result (0 at the fixed point)."""
    import jax.numpy as jnp
    import scipy.sparse.linalg

    L, cot = _cotan_laplacian(V, F)
    b, _ = _local(jnp.asarray(X), jnp.asarray(V[F]), jnp.asarray(F), jnp.asarray(cot))
    b = np.asarray(b)
    free = np.setdiff1d(np.arange(len(V)), handles)
    Y = X.copy()
    rhs = b[free] - L[free][:, handles] @ X[handles]
    Y[free] = scipy.sparse.linalg.spsolve(L[free][:, free].tocsc(), rhs)
    return float(np.abs(Y - X).max())


# --------------------------------------------------------------------------------------------------
# exact cases


def test_rest_handles_give_the_rest_mesh():
    V, F = grid(7)
    h = np.array([0, 6, 48])
    np.testing.assert_allclose(arap(V, F, h, V[h]), V, atol=1e-12)


def test_rigid_targets_give_a_rigid_motion():
    V, F = _strip()
    h = np.array([0, 5, 30, len(V) - 1])
    R = lambda X: rotate(X, 1.1) + np.array([2.0, -0.5])
    X = arap(V, F, h, R(V[h]), rtol=1e-12)
    assert np.abs(X - R(V)).max() <= 1e-9 * bbox_diagonal(V)


def test_bend_lands_on_targets_and_is_a_fixed_point():
    V, F = _strip()
    h, T = _bend(V)
    X = arap(V, F, h, T, rtol=1e-11)
    np.testing.assert_allclose(X[h], T, atol=1e-10, rtol=0)
    assert np.all(signed_areas(X, F) > 0)
    assert _one_step_moves(V, F, X, h) <= 1e-9 * bbox_diagonal(V)
    # Anderson acceleration changes the path, not the minimizer
    X_plain = arap(V, F, h, T, rtol=1e-11, memory=0, max_steps=20000)
    assert np.abs(X_plain - X).max() <= 1e-8 * bbox_diagonal(V)
    # lower energy than the biharmonic start, and than a perturbation of the result
    from jaxinterp.deform._arap import _biharmonic

    start = _biharmonic(V, F, _cotan_laplacian(V, F)[0], h, T)
    e = _energy(V, F, X)
    assert e < _energy(V, F, start)
    free = np.setdiff1d(np.arange(len(V)), h)
    rng = np.random.default_rng(0)
    for _ in range(3):
        Y = X.copy()
        Y[free] += 1e-4 * rng.normal(size=(free.size, 2))
        assert e < _energy(V, F, Y)


def test_matches_libigl_arap():
    """libigl's ARAP with per-triangle rotations (`ARAP_ENERGY_TYPE_ELEMENTS`) and the same
    start converges to the same deformation."""
    igl = pytest.importorskip("igl")
    from jaxinterp.deform._arap import _biharmonic

    V, F = _strip()
    h, T = _bend(V)
    X = arap(V, F, h, T, rtol=1e-12)
    data = igl.ARAPData()
    data.energy = igl.ARAP_ENERGY_TYPE_ELEMENTS
    data.max_iter = 2000
    igl.arap_precomputation(V, F.astype(np.int64), 2, h.astype(np.int32), data)
    U = igl.arap_solve(T, data, _biharmonic(V, F, _cotan_laplacian(V, F)[0], h, T))
    assert np.abs(U - X).max() <= 1e-7 * bbox_diagonal(V)


def test_injective_on_flip_free_targets():
    """Where Local/Global is flip-free the continuation gives a nearby flip-free deformation
    (the barrier changes the energy a little), exactly on the handles; rest targets give the
    rest mesh."""
    V, F = _strip()
    h, T = _bend(V)
    X = arap(V, F, h, T, rtol=1e-11)
    Y = _no_warning(arap, V, F, h, T, method="injective")
    np.testing.assert_array_equal(Y[h], T)
    assert np.all(signed_areas(Y, F) > 0)
    assert np.abs(Y - X).max() <= 0.02 * bbox_diagonal(V)
    assert _energy(V, F, X) <= _energy(V, F, Y) <= 1.05 * _energy(V, F, X)
    np.testing.assert_allclose(arap(V, F, h, V[h], method="injective"), V, atol=1e-14)
    # a rigid motion of the handles: the continuation follows it exactly
    R = lambda X: rotate(X, 0.7) + np.array([1.0, -0.5])
    Z = arap(V, F, h, R(V[h]), method="injective")
    assert np.abs(Z - R(V)).max() <= 1e-8 * bbox_diagonal(V)


def test_single_handle_translates():
    V, F = grid(5)
    X = arap(V, F, [12], [[3.0, 4.0]])
    np.testing.assert_allclose(X, V + (np.array([3.0, 4.0]) - V[12]), atol=1e-10)


# --------------------------------------------------------------------------------------------------
# real meshes


def _constraints(name):
    C = np.loadtxt(data_path("planar", f"{name}_constraints.txt"), comments="#", ndmin=2)
    return C[:, 0].astype(np.int64), C[:, -2:]


def _no_warning(f, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return f(*args, **kwargs)


def test_gecko_constraints_are_flip_free():
    mesh = ji.load_mesh(data_path("planar", "gecko.obj"))
    h, T = _constraints("gecko")  # `index x y`: 60 positional constraints
    assert len(h) == 60
    X = _no_warning(arap, mesh.vertices, mesh.faces, h, T)  # plain ARAP: no fallback
    np.testing.assert_allclose(X[h], T, atol=1e-10, rtol=0)
    assert not np.any(np.asarray(ji.flipped_faces(X, mesh.faces)))
    d = bbox_diagonal(mesh.vertices)
    assert _one_step_moves(mesh.vertices, mesh.faces, X, h) <= 1e-7 * d
    # "auto" keeps the Local/Global result when it is flip-free
    np.testing.assert_array_equal(arap(mesh.vertices, mesh.faces, h, T, method="local-global"), X)


def _check_flip_free(mesh, h, T, X):
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    np.testing.assert_allclose(X[h], T, atol=1e-12, rtol=0)  # the handles exactly on target
    ratio = signed_areas(X, F) / signed_areas(V, F)
    assert ratio.min() > 0.05, ratio.min()  # no flipped face, none nearly collapsed
    return ratio


def test_pants_constraints_fold_under_local_global():
    """The flip-free-parametrization handles pull single vertices hard: the ARAP minimizer
    flips the two triangles at two handles (libigl's ARAP flips the same ones), and
    `method="local-global"` refuses it with the count."""
    mesh = ji.load_mesh(data_path("planar", "pants.obj"))
    h, T = _constraints("pants")  # `index rest_x rest_y target_x target_y`
    C = np.loadtxt(data_path("planar", "pants_constraints.txt"), ndmin=2)
    np.testing.assert_allclose(mesh.vertices[h], C[:, 1:3], atol=1e-6)  # snapped rest positions
    with pytest.raises(ValueError, match=r"fold the mesh: 2 face\(s\) flipped"):
        arap(mesh.vertices, mesh.faces, h, T, method="local-global")


def test_pants_constraints_flip_free_by_the_fallback():
    """`method="auto"` warns with the Local/Global flip count and returns the flip-free
    continuation: handles on target, no face below ~1/4 of its rest area, ARAP energy within
    ~5% of the (folded) ARAP minimizer's, and a stationary point of ARAP + barrier."""
    from jaxinterp.inputs._descent import DistortionEnergy

    mesh = ji.load_mesh(data_path("planar", "pants.obj"))
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    h, T = _constraints("pants")
    with pytest.warns(UserWarning, match=r"ARAP minimizer flips 2 face\(s\).*flip-free"):
        X = arap(V, F, h, T)
    ratio = _check_flip_free(mesh, h, T, X)
    assert ratio.min() > 0.2
    arap_energy = DistortionEnergy(V[F], F, len(V), arap=1.0, sd=0.0)
    e_min = 0.0119371  # the Local/Global minimizer's ARAP energy (with 2 flipped faces)
    assert e_min < arap_energy.value(X)[0] < 1.06 * e_min
    energy = DistortionEnergy(V[F], F, len(V), arap=1.0, sd=1e-2)
    E, svd = energy.value(X)
    G = energy.gradient(svd)
    G[h] = 0
    assert np.abs(G).max() <= 1e-4 * np.abs(energy.gradient(energy.value(X * 1.01)[1])).max()
    # method="injective" is the same computation, without the Local/Global try or the warning
    np.testing.assert_array_equal(_no_warning(arap, V, F, h, T, method="injective"), X)


@pytest.mark.slow
@pytest.mark.parametrize("name, flips", [("arm", 2), ("worm", 3)])
def test_large_constraint_sets_flip_free_by_the_fallback(name, flips):
    """~8 s each: Local/Global folds (libigl's ARAP too), the fallback does not."""
    mesh = ji.load_mesh(data_path("planar", f"{name}.obj"))
    h, T = _constraints(name)
    with pytest.raises(ValueError, match=rf"fold the mesh: {flips} face\(s\) flipped"):
        arap(mesh.vertices, mesh.faces, h, T, method="local-global")
    X = _no_warning(arap, mesh.vertices, mesh.faces, h, T, method="injective")
    assert _check_flip_free(mesh, h, T, X).min() > 0.15


# --------------------------------------------------------------------------------------------------
# refusals


@pytest.mark.parametrize(
    "handles, targets, match",
    [
        ([0, 99], np.zeros((2, 2)), "out of range"),
        ([-1, 3], np.zeros((2, 2)), "out of range"),
        ([0, 3, 0], np.zeros((3, 2)), "duplicate"),
        ([0, 3], np.zeros((3, 2)), "shape"),
        ([0, 3], np.zeros((2, 3)), "shape"),
        ([[0, 3]], np.zeros((2, 2)), "1-D"),
        ([], np.zeros((0, 2)), "empty"),
        ([0.5, 3], np.zeros((2, 2)), "integer"),
        (["a", "b"], np.zeros((2, 2)), "integer"),
        ([0, 3], [[0.0, np.nan], [1.0, 1.0]], "NaN"),
    ],
)
def test_refuses_bad_handles(handles, targets, match):
    V, F = grid(5)
    with pytest.raises(ValueError, match=match):
        arap(V, F, handles, targets)


def test_refuses_folding_targets():
    V, F = grid(7)
    boundary = np.flatnonzero((V.min(axis=1) == 0) | (V.max(axis=1) == 1))
    centre = 24  # (0.5, 0.5)
    # the boundary of the square held and its centre pulled out of it: a flip-free map would
    # keep every point inside the square
    h = np.append(boundary, centre)
    T = np.vstack([V[boundary], [[1.3, 0.5]]])
    with pytest.raises(ValueError, match=r"fold the mesh: \d+ face\(s\) flipped"):
        arap(V, F, h, T, method="local-global")
    # the fallback gets stuck where the pulled vertex reaches the held boundary, x = 1: 5/8 of
    # the way from 0.5 to 1.3
    with pytest.warns(UserWarning, match="flip-free continuation"):
        with pytest.raises(ValueError, match=r"got stuck 62\.5\d*% of the way") as info:
            arap(V, F, h, T)
    assert "collapses first" in str(info.value)


def test_non_convergence_and_bad_options():
    V, F = _strip()
    h, T = _bend(V)
    with pytest.raises(RuntimeError, match="did not converge"):
        arap(V, F, h, T, max_steps=2)
    with pytest.raises(ValueError, match="max_steps"):
        arap(V, F, h, T, max_steps=0)
    with pytest.raises(ValueError, match="rtol"):
        arap(V, F, h, T, rtol=-1.0)
    with pytest.raises(ValueError, match="initial"):
        arap(V, F, h, T, initial=np.zeros((3, 2)))
    with pytest.raises(ValueError):
        arap(V[:, :1], F, h, T)  # invalid mesh
    with pytest.raises(ValueError, match="unknown method"):
        arap(V, F, h, T, method="slim")
    with pytest.raises(ValueError, match="barrier"):
        arap(V, F, h, T, barrier=0.0)
