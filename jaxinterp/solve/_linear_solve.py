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
from jaxtyping import Array, Bool, Float, Int

from ._options import check_integer, check_tolerance


class CG(eqx.Module):
    """Options of the conjugate-gradient solver.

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


class SolveStats(eqx.Module):
    """The outcome of one linear solve: `steps`, relative `residual` and `converged`."""

    steps: Int[Array, ""]
    residual: Float[Array, ""]
    converged: Bool[Array, ""]


def _vdot(x: Array, y: Array) -> Array:
    return jnp.sum(x * y)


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
    b_norm = jnp.sqrt(_vdot(b, b))
    tol = (options.rtol if rtol is None else rtol) * b_norm + options.atol
    r0 = b - matvec(x0)
    z0 = precondition(r0)
    rz0 = _vdot(r0, z0)
    rr0 = _vdot(r0, r0)
    max_steps = 2 * b.size if options.max_steps is None else options.max_steps

    def cond(state):
        _, _, _, _, rr, step = state
        return (jnp.sqrt(rr) > tol) & (step < max_steps)

    def body(state):
        x, r, p, rz, _, step = state
        Ap = matvec(p)
        pAp = _vdot(p, Ap)
        alpha = jnp.where(pAp > 0, rz / jnp.where(pAp > 0, pAp, 1.0), 0.0)
        x = x + alpha * p
        r = r - alpha * Ap
        z = precondition(r)
        rz_new = _vdot(r, z)
        beta = jnp.where(rz > 0, rz_new / jnp.where(rz > 0, rz, 1.0), 0.0)
        p = z + beta * p
        return x, r, p, rz_new, _vdot(r, r), step + 1

    state = (x0, r0, z0, rz0, rr0, jnp.array(0))
    x, _, _, _, rr, steps = jax.lax.while_loop(cond, body, state)
    # Recompute the true residual once: the recursive one drifts.
    res = jnp.sqrt(_vdot(b - matvec(x), b - matvec(x)))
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
        x = eqx.error_if(
            x,
            ~stats.converged,
            "conjugate gradients did not converge within max_steps (or produced a non-finite "
            "value); raise CG(max_steps=...) or loosen rtol, or pass throw=False to get the "
            "status instead",
        )
    return x, stats


BACKENDS = ("auto", "qdldl", "cholespy", "scipy", "cholmod")


class Cholesky(eqx.Module):
    """Options of the host sparse direct solver (the fast CPU path).

    The matrix is assembled on the host and factored (behind `jax.pure_callback`) by QDLDL (an
    LDL^T factorization after an AMD ordering) unless another backend is chosen. Every frame of
    one mesh has the same sparsity pattern: its ordering and symbolic analysis are done once, and
    a new frame's matrix is refactored numerically into an existing factorization. Numeric
    factorizations are cached by the matrix's values, so the iterations of a Local/Global frame,
    and the backward solve of `jax.grad`, reuse one factorization. The frames of a batched call
    are factored in parallel threads. Gradients stay implicit (`jax.lax.custom_linear_solve`;
    the system is symmetric). Works under `jit` and `vmap`; not on accelerators without a host
    round trip, so `CG` is the default there. See the README's "Linear solvers" for the
    measurements behind the default.

    **Arguments:**

    - `backend`: `"auto"` (QDLDL, else cholespy, else SciPy, whichever is installed first),
      `"qdldl"`, `"cholespy"` (CHOLMOD's simplicial Cholesky with nested-dissection ordering,
      refactored from scratch for every matrix), `"scipy"` (SuperLU told the matrix is
      symmetric: MMD ordering of `A + A^T`, diagonal pivots; from scratch for every matrix) or
      `"cholmod"` (CHOLMOD's supernodal Cholesky through CVXOPT, which is not installed with
      jaxinterp: `pip install cvxopt`, GPL-licensed; the fastest from about 30k faces up).
    - `cache_size`, `cache_bytes`: at most how many factorizations to keep, and roughly how much
      memory they may take (least recently used first out; the frames of the latest call of each
      system are kept regardless). Each system keeps at most `max(8, 2 T)` factorizations (T:
      the most frames one call has solved), refactoring the oldest one for a new matrix.
    """

    backend: str = eqx.field(static=True, default="auto")
    cache_size: int = eqx.field(static=True, default=256)
    cache_bytes: float = eqx.field(static=True, default=2e9)

    def __check_init__(self):
        check_integer("Cholesky", "cache_size", self.cache_size, 1)
        check_tolerance("Cholesky", "cache_bytes", self.cache_bytes)
        if self.backend not in BACKENDS:
            names = ", ".join(repr(b) for b in BACKENDS[:-1])
            raise ValueError(f"backend must be {names} or {BACKENDS[-1]!r}, got {self.backend!r}")


LinearSolver = CG | Cholesky


def default_solver(rtol: float = 1e-10) -> LinearSolver:
    """`Cholesky()` on the CPU backend, `CG(rtol)` elsewhere (see the README's measurements)."""
    return Cholesky() if jax.default_backend() == "cpu" else CG(rtol=rtol)


def tight_solver() -> LinearSolver:
    """The default for solves nested in an outer iteration: `CG(rtol=1e-12)` off the CPU."""
    return default_solver(rtol=1e-12)


def _direct_residual_bound(dtype) -> float:
    """The relative residual above which a direct solve counts as failed: `1e-6` in float64; in
    lower precision the residual of the correctly rounded solution itself is about `eps` times the
    condition number, so `sqrt(eps)` (3.5e-4 in float32). A failed factorization gives a residual
    of order one or a non-finite one."""
    eps = float(jnp.finfo(dtype).eps)
    return max(1e-6, eps**0.5)


def spd_solve(
    matvec: Callable[[Array], Array],
    b: Float[Array, "..."],
    *,
    diagonal: Float[Array, "..."] | None,
    x0: Float[Array, "..."] | None,
    options: LinearSolver,
    host: Callable[[Array, "Cholesky"], Array],
) -> tuple[Float[Array, "..."], SolveStats]:
    """Solves `A x = b` (SPD `A = matvec`) with CG or, for `Cholesky`, `host(b, options)`.

    Both are differentiable through `jax.lax.custom_linear_solve`. With `Cholesky` the relative
    residual is checked after the solve, so a failed factorization is reported like a CG failure.
    """
    if isinstance(options, CG):
        return cg_solve(matvec, b, diagonal=diagonal, x0=x0, options=options)
    chol = options
    x = jax.lax.custom_linear_solve(matvec, b, lambda mv, rhs: host(rhs, chol), symmetric=True)
    r = b - matvec(x)
    b_norm = jnp.sqrt(_vdot(b, b))
    rel = jnp.sqrt(_vdot(r, r)) / jnp.where(b_norm > 0, b_norm, 1.0)
    converged = jnp.isfinite(rel) & (rel < _direct_residual_bound(b.dtype))
    x = eqx.error_if(
        x, ~converged, "the sparse direct solve failed (the matrix is singular or not finite)"
    )
    return x, SolveStats(steps=jnp.array(1), residual=rel, converged=converged)
