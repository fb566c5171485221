"""One interface for the linear solvers of the realizations: `solver.solve(system, b, x0)`.

A realization's linear systems are symmetric positive definite (pinned Laplacians, the pinned
LSCM Hessian). `SPDSystem` describes one as the solvers need it: the matrix-vector product and
its diagonal for an iterative solver (`jaxinterp.CG`), and, when the system is a pinned sparse
matrix, its terms (`PinnedMatrix`) for a direct factorization (`jaxinterp.Cholesky`). Each
solver is an `AbstractLinearSolver` and returns `(x, SolveStats)`, differentiable through
`jax.lax.custom_linear_solve` (the backward pass is one more solve with the same operator).

These are not `lineax` solvers: lineax's `AbstractLinearSolver` works on a `lineax` operator
(an explicit matrix or a function) with its own `init/compute` protocol and `lineax.CG`'s own
tolerances, while a `Cholesky` here needs the sparse structure of the pinned matrix, which no
lineax operator carries.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int


class SolveStats(eqx.Module):
    """The outcome of one linear solve: `steps`, relative `residual` and `converged`."""

    steps: Int[Array, ""]
    residual: Float[Array, ""]
    converged: Bool[Array, ""]


class PinnedMatrix(eqx.Module):
    """The terms of a pinned sparse SPD matrix, for a solver that assembles it.

    Without `lscm`: the edge Laplacian of `edges` `(E, 2)` with `weights` `(E,)` (off-diagonal
    `-w`, diagonal the sums) on `n` unknowns, applied to each column of the right-hand side.
    With `lscm`: the LSCM Hessian `[[L, -C], [C, L]]` on the interleaved unknowns `(x_0, y_0,
    x_1, ...)` of the `n` vertices, `C` the boundary term of the outer loop `boundary` `(B,)`
    with its next and previous vertices. The rows and columns of the `pins` `(P,)` are replaced
    by the identity in both cases.
    """

    edges: Int[Array, "E 2"]
    weights: Float[Array, " E"]
    pins: Int[Array, " P"]
    n: int = eqx.field(static=True)
    lscm: bool = eqx.field(static=True, default=False)
    boundary: Int[Array, " B"] | None = None
    boundary_next: Int[Array, " B"] | None = None
    boundary_prev: Int[Array, " B"] | None = None


class SPDSystem(eqx.Module):
    """A symmetric positive-definite system `A x = b`: `matvec` applies `A`; `diagonal` (the
    shape of `b`, optional) is its diagonal, for Jacobi preconditioning; `matrix` (optional) its
    sparse terms, for direct solvers."""

    matvec: Callable[[Array], Array]
    diagonal: Float[Array, "..."] | None = None
    matrix: PinnedMatrix | None = None


class AbstractLinearSolver(eqx.Module):
    """A solver of `SPDSystem`s: `solve(system, b, x0) -> (x, SolveStats)`.

    `on_host` says whether the solve runs on the host behind an FFI custom call (in float64
    whatever the dtype; not shardable over several CPU devices, whose callbacks deadlock).
    """

    on_host: ClassVar[bool] = False

    @abc.abstractmethod
    def solve(
        self, system: SPDSystem, b: Float[Array, "..."], x0: Float[Array, "..."] | None = None
    ) -> tuple[Float[Array, "..."], SolveStats]:
        """`x` with `A x = b` (`x0`: a warm start, used by iterative solvers), and its outcome;
        a failed solve raises at run time (`equinox.error_if`) unless the solver says not to."""

    def with_atol_floor(self, atol: float) -> AbstractLinearSolver:
        """This solver with an absolute tolerance of at least `atol` (for right-hand sides that
        vanish up to rounding); a direct solver has none and is returned as it is."""
        return self


def vdot(x: Array, y: Array) -> Array:
    return jnp.sum(x * y)
