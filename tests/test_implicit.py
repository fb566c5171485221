"""The implicit rule of `jaxinterp.solve._implicit` on a problem with a closed form.

`E(x; theta) = |x - c(theta)|^2_A / 2` for an SPD `A`, invariant under nothing (no null space),
and the same energy made translation-invariant in 2D (a Laplacian `A`, one vertex held fixed, the
gauge removing the mean): its minimizer and derivatives are known, so the rule's `jax.grad`,
`jax.jvp`, `jit` and `vmap` are checked against them, and the preconditioned CG against a dense
solve.
"""

import jax
import jax.numpy as jnp
import numpy as np

from jaxinterp.solve._implicit import StationaryProblem, stationary_point
from jaxinterp.solve._linear_solve import CG, pcg


def _spd(n: int, seed: int) -> np.ndarray:
    B = np.random.default_rng(seed).standard_normal((n, n))
    return B @ B.T + n * np.eye(n)


def test_preconditioned_cg_matches_a_dense_solve():
    A = jnp.asarray(_spd(30, 0))
    b = jnp.asarray(np.random.default_rng(1).standard_normal(30))
    inv_diag = 1 / jnp.diag(A)
    x0 = jnp.zeros(30)
    x, stats = pcg(lambda v: A @ v, b, x0, lambda r: inv_diag * r, CG(rtol=1e-12, max_steps=200))
    assert bool(stats.converged) and 0 < int(stats.steps) <= 60
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9)
    _, stats = pcg(lambda v: A @ v, b, x0, lambda r: r, CG(rtol=1e-12, max_steps=2))
    assert not bool(stats.converged)


def _translation_problem(n: int):
    """Vertices `x` `(n, 2)` on a path; `E = sum_edges |x_i - x_j - d_ij(theta)|^2 / 2` with
    `d = theta` `(n - 1, 2)`: the minimizer is the prefix sum of `theta`, translated so that its
    mean is 0 (the gauge), and every translation leaves `E` unchanged."""
    free = jnp.ones((n, 2)).at[0].set(0.0)

    def residual(x, theta):
        e = x[1:] - x[:-1] - theta  # the edge residuals
        return jnp.zeros_like(x).at[1:].add(e).at[:-1].add(-e)

    def solve(x0, theta):
        x = jnp.concatenate([jnp.zeros((1, 2)), jnp.cumsum(theta, axis=0)])
        return x - jnp.mean(x, axis=0), jnp.array(1)

    def precondition(r, theta):
        # The exact inverse on the free block (path Laplacian with x_0 = 0): a dense solve.
        Lp = 2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
        Lp[-1, -1] = 1
        return free * jnp.concatenate(
            [jnp.zeros((1, 2)), jnp.linalg.solve(jnp.asarray(Lp[1:, 1:]), r[1:])]
        )

    return StationaryProblem(
        solve=solve,
        residual=residual,
        gauge=lambda x, theta: x - jnp.mean(x, axis=0),
        precondition=precondition,
        free=lambda theta: free,
        null_space=lambda x, theta: jnp.zeros((0, n, 2)),
        rtol=1e-12,
    )


def test_translation_invariant_minimizer_derivatives():
    n = 7
    problem = _translation_problem(n)
    rng = np.random.default_rng(2)
    theta = jnp.asarray(rng.standard_normal((n - 1, 2)))
    W = jnp.asarray(rng.standard_normal((n, 2)))
    x0 = jnp.zeros((n, 2))

    def loss(theta):
        x, _ = stationary_point(x0, theta, problem=problem)
        return jnp.sum(W * x)

    def closed(theta):
        x = jnp.concatenate([jnp.zeros((1, 2)), jnp.cumsum(theta, axis=0)])
        return jnp.sum(W * (x - jnp.mean(x, axis=0)))

    g = jax.jit(jax.grad(loss))(theta)
    np.testing.assert_allclose(g, jax.grad(closed)(theta), rtol=1e-10, atol=1e-12)
    d = jnp.asarray(rng.standard_normal(theta.shape))
    _, jv = jax.jvp(loss, (theta,), (d,))
    np.testing.assert_allclose(jv, jnp.sum(g * d), rtol=1e-10)
    thetas = jnp.stack([theta, 2 * theta, -theta])
    gb = jax.vmap(jax.grad(loss))(thetas)
    np.testing.assert_allclose(gb, jax.vmap(jax.grad(closed))(thetas), rtol=1e-10, atol=1e-12)
