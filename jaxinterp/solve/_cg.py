"""Sparse symmetric positive-definite solves in pure JAX: preconditioned conjugate gradients.

The solve goes through `jax.lax.custom_linear_solve`, so `jax.grad` through it costs one more CG
solve with the same operator (the system is symmetric) instead of a backward pass through the
iterations, and it composes with `jit` and `vmap`. Its outcome (iterations, relative residual,
convergence) is returned; `throw=True` turns non-convergence into a run-time error through
`equinox.error_if` (whose behaviour the environment variable `EQX_ON_ERROR` controls).
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import error_if
from ._interface import AbstractLinearSolver, SolveStats, SPDSystem, vdot
from ._options import check_integer, check_tolerance


class CG(AbstractLinearSolver):
    """The conjugate-gradient solver (Jacobi-preconditioned, in JAX; runs on any device).

    Not `lineax.CG`: this one takes an `SPDSystem` (a matrix-vector product and its diagonal),
    measures the residual in the 2-norm relative to `||b||`, preconditions with the diagonal,
    and returns its `SolveStats` (lineax's takes a lineax operator tagged positive semidefinite,
    measures a max-norm residual and returns a `lineax.Solution`).

    **Arguments:**

    - `rtol`: stop when `||b - A x||_2 <= rtol ||b||_2 + atol`.
    - `atol`: absolute tolerance (default 0).
    - `max_steps`: the iteration cap (default: twice the number of unknowns); reaching it
      without meeting the tolerance is a failure.
    - `throw`: raise (through `equinox.error_if`) when a solve fails; with `False` the failure is
      only reported in the returned statistics.
    """

    rtol: float = 1e-10
    atol: float = 0.0
    max_steps: int | None = eqx.field(static=True, default=None)
    throw: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        check_tolerance("CG", "rtol", self.rtol)
        check_tolerance("CG", "atol", self.atol)
        if self.max_steps is not None:
            check_integer("CG", "max_steps", self.max_steps, 1)

    def solve(
        self, system: SPDSystem, b: Float[Array, "..."], x0: Float[Array, "..."] | None = None
    ) -> tuple[Float[Array, "..."], SolveStats]:
        """Jacobi-preconditioned CG on `system.matvec` (with `system.diagonal` when given),
        warm-started at `x0`; see `cg_solve`."""
        return cg_solve(system.matvec, b, diagonal=system.diagonal, x0=x0, options=self)

    def with_atol_floor(self, atol: float) -> "CG":
        return CG(
            rtol=self.rtol, atol=max(self.atol, atol), max_steps=self.max_steps, throw=self.throw
        )


def pcg(
    matvec: Callable[[Array], Array],
    b: Array,
    x0: Array,
    precondition: Callable[[Array], Array],
    options: CG,
    rtol: Array | None = None,
) -> tuple[Array, SolveStats]:
    """Preconditioned CG from `x0` for a symmetric positive (semi-)definite `matvec` (and `b` in
    its range), `precondition` an SPD approximation of its inverse; `rtol` (an array: computed
    at run time) replaces `options.rtol`. Not differentiable (`cg_solve` and
    `jaxinterp._implicit` wrap it in `jax.lax.custom_linear_solve`)."""
    b_norm = jnp.sqrt(vdot(b, b))
    tol = (options.rtol if rtol is None else rtol) * b_norm + options.atol
    r0 = b - matvec(x0)
    z0 = precondition(r0)
    rz0 = vdot(r0, z0)
    rr0 = vdot(r0, r0)
    max_steps = 2 * b.size if options.max_steps is None else options.max_steps

    def cond(state):
        _, _, _, _, rr, step = state
        return (jnp.sqrt(rr) > tol) & (step < max_steps)

    def body(state):
        x, r, p, rz, _, step = state
        Ap = matvec(p)
        pAp = vdot(p, Ap)
        alpha = jnp.where(pAp > 0, rz / jnp.where(pAp > 0, pAp, 1.0), 0.0)
        x = x + alpha * p
        r = r - alpha * Ap
        z = precondition(r)
        rz_new = vdot(r, z)
        beta = jnp.where(rz > 0, rz_new / jnp.where(rz > 0, rz, 1.0), 0.0)
        p = z + beta * p
        return x, r, p, rz_new, vdot(r, r), step + 1

    state = (x0, r0, z0, rz0, rr0, jnp.array(0))
    x, _, _, _, rr, steps = jax.lax.while_loop(cond, body, state)
    # Recompute the true residual once: the recursive one drifts.
    res = jnp.sqrt(vdot(b - matvec(x), b - matvec(x)))
    converged = (res <= 10 * tol) & jnp.all(jnp.isfinite(x))
    rel = res / jnp.where(b_norm > 0, b_norm, 1.0)
    return x, SolveStats(steps=steps, residual=rel, converged=converged)


def cg_solve(
    matvec: Callable[[Array], Array],
    b: Float[Array, "..."],
    *,
    diagonal: Float[Array, "..."] | None = None,
    x0: Float[Array, "..."] | None = None,
    options: CG = CG(),
) -> tuple[Float[Array, "..."], SolveStats]:
    r"""Solves `A x = b` for a symmetric positive-definite `A` given by `matvec`.

    Jacobi preconditioning with `diagonal` (the diagonal of `A`) when given. Gradients are
    implicit (`jax.lax.custom_linear_solve`): the backward pass solves `A^T y = g` with `A = A^T`.
    `x0` warm-starts the forward solve only (it carries no gradient).

    **Returns:** `(x, stats)`; when `options.throw`, a failed solve raises at run time.
    """
    inv_diag = (
        jnp.ones_like(b)
        if diagonal is None
        else jax.lax.stop_gradient(jnp.where(diagonal > 0, 1 / diagonal, 1.0))
    )
    start = jnp.zeros_like(b) if x0 is None else jax.lax.stop_gradient(x0)

    def solve(mv, rhs):
        return pcg(mv, rhs, start, lambda r: inv_diag * r, options)

    def transpose_solve(mv, rhs):
        return pcg(mv, rhs, jnp.zeros_like(rhs), lambda r: inv_diag * r, options)

    x, stats = jax.lax.custom_linear_solve(
        matvec, b, solve, transpose_solve, symmetric=True, has_aux=True
    )
    if options.throw:
        x = error_if(
            x,
            ~stats.converged,
            "conjugate gradients did not converge within max_steps (or produced a non-finite "
            "value); raise CG(max_steps=...) or loosen rtol, or pass throw=False to get the "
            "status instead",
        )
    return x, stats
