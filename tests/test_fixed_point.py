"""The fixed-point solvers `jaxinterp.FixedPointIteration` and `jaxinterp.Anderson` (the outer
loop of Local/Global), through `optimistix.fixed_point`, on problems whose fixed point is known
in closed form: an affine contraction `y = A y + b` (`y* = (I - A)^-1 b`), and `y = cos y`
(the Dottie number). Both reach it to their size-relative tolerance and agree with each other;
Anderson (type II) is exact on an affine map within a few more steps than the dimension; its
safeguard keeps an extrapolated step only where the objective does not rise above the plain
step's, so an objective that prefers the plain step makes it the plain iteration, step for step.
"""

import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxinterp as ji

DOTTIE = 0.7390851332151607  # the root of cos y = y


def _affine():
    """`(A, b, y*)`: a symmetric contraction of 4 dimensions, spectral radius 0.9."""
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    A = Q @ np.diag([0.9, 0.5, -0.7, 0.2]) @ Q.T
    b = rng.normal(size=4)
    return A, b, np.linalg.solve(np.eye(4) - A, b)


def _solve(fn, solver, y0, max_steps=2000):
    sol = optx.fixed_point(fn, solver, jnp.asarray(y0), max_steps=max_steps)
    return np.asarray(sol.value), int(sol.stats["num_steps"])


SOLVERS = {
    "plain": ji.FixedPointIteration(rtol=1e-12),
    "anderson": ji.Anderson(rtol=1e-12),
}


@pytest.mark.parametrize("name", SOLVERS)
def test_affine_contraction_reaches_its_fixed_point(name):
    A, b, y_star = _affine()
    y, steps = _solve(
        lambda y, args: jnp.asarray(A) @ y + jnp.asarray(b), SOLVERS[name], np.zeros(4)
    )
    # the stopping rule |f(y) - y| <= rtol |f(y)| leaves at most rtol |y| / (1 - 0.9) of error
    np.testing.assert_allclose(y, y_star, rtol=0, atol=1e-10 * np.abs(y_star).max())
    if name == "anderson":  # exact on an affine map once its memory spans the space
        assert steps <= 12
    else:  # the plain iteration contracts by 0.9 a step: about 260 steps to 1e-12
        assert steps > 100


def test_cosine_reaches_the_dottie_number_by_both_solvers():
    y0 = np.array([0.0, 1.0, -2.0, 3.0])
    y_plain, _ = _solve(lambda y, args: jnp.cos(y), SOLVERS["plain"], y0)
    y_anderson, _ = _solve(lambda y, args: jnp.cos(y), SOLVERS["anderson"], y0)
    np.testing.assert_allclose(y_plain, DOTTIE, rtol=1e-10)
    np.testing.assert_allclose(y_anderson, DOTTIE, rtol=1e-10)
    np.testing.assert_allclose(y_anderson, y_plain, rtol=0, atol=1e-10)


def test_the_safeguard_keeps_only_steps_the_objective_allows():
    # On y = 0.9 y + 1 (y* = 10) every extrapolated step is exactly y*: the objective
    # (y - y*)^2 keeps them (a few steps), -(y - y*)^2 refuses each one, which leaves the plain
    # iteration: the same iterates and the same number of steps.
    fn = lambda y, args: 0.9 * y + 1.0
    near = ji.Anderson(rtol=1e-12, objective=lambda y, args: jnp.sum((y - 10.0) ** 2))
    far = ji.Anderson(rtol=1e-12, objective=lambda y, args: -jnp.sum((y - 10.0) ** 2))
    y_near, steps_near = _solve(fn, near, np.zeros(1))
    y_far, steps_far = _solve(fn, far, np.zeros(1))
    y_plain, steps_plain = _solve(fn, SOLVERS["plain"], np.zeros(1))
    np.testing.assert_allclose(y_near, [10.0], rtol=1e-14)
    assert steps_near <= 6
    np.testing.assert_array_equal(y_far, y_plain)
    assert steps_far == steps_plain > 100
