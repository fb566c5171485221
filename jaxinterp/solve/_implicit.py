r"""Implicit differentiation of a stationary point of an energy, through its Hessian.

Let `x*(theta)` minimize an energy `E(x; theta)` that is invariant under a group of motions of
`x` (for Local/Global ARAP: the rigid motions), with the gauge fixed by an idempotent projection
`x* = Pi_theta(x*)` that is constant along the group's orbits. With the residual
`r(x, theta) = grad_x E` (zero at `x*`) and its Hessian `H = d r / dx` (symmetric, singular only
along the orbits), the implicit function theorem gives

    dx* = d_theta Pi . d theta + d_x Pi . mu,        H mu = -d_theta r . d theta,

where any solution `mu` will do, because `d_x Pi` annihilates the orbit directions. The
right-hand side is orthogonal to them (`r` is, for every `theta`), so the singular system is
consistent, and conjugate gradients solve it. The preconditioner is a cheap approximation of
`H^-1`: for Local/Global, the global step's own solve `Delta_cor^-1`, under which `H` has the
spectrum of `I - dG/dx`, `G` the Local/Global iteration, in `(0, 1]`. CG then needs about the
square root of the iterations a Krylov method on `I - dG/dx` without the symmetry needs.

The rule is a `custom_jvp`, linear in the tangents and transposable (the solve goes through
`jax.lax.custom_linear_solve` with `symmetric=True`), so it serves `jax.jvp` and `jax.grad`.
It is written with `x*` from `stationary_point` itself and with `H`, `r` and `Pi` at `(x*,
theta)`, all differentiable, so its own derivative is the second derivative of `x*(theta)`
(`jax.hessian`, `jax.jacfwd` of a gradient), by the same rule, with no solve differentiated.

CG stops at `tolerance(x*, args)` when the problem has one: the relative residual the forward
reached bounds what the derivative can mean, and CG asked for more stagnates there.
"""

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, PyTree

from ._checks import error_if
from ._linear_solve import CG, pcg


class StationaryProblem(eqx.Module):
    """The pieces of a stationary point `x*` for `stationary_point`.

    - `solve(x0, args) -> (x, aux)`: the forward solve (not differentiated).
    - `residual(x, args)`: the gradient of the energy, zero at the solution, with symmetric
      Jacobian `H` on the free coordinates.
    - `gauge(x, args)`: the gauge projection (`gauge(x*) = x*`).
    - `precondition(r, args)`: a symmetric positive-definite approximation of `H^-1 r` on the
      free coordinates, zero on the fixed ones.
    - `free(args)`: 1 on the free coordinates, 0 on those held fixed (shaped like `x`); the
      system is `H` on the free block and the identity on the fixed one.
    - `null_space(x, args)`: `(k, *x.shape)`, a basis of the null space of `H` on the free
      coordinates (the orbit directions the fixed coordinates leave). CG runs orthogonally to
      it: its right-hand side is orthogonal in exact arithmetic, but a preconditioner mixes in
      null components, along which rounding makes CG blow up.
    - `tolerance(x, args)`: optional, the relative residual CG stops at, given the forward's
      result (replacing `rtol`): a derivative cannot be more accurate than the stationary point
      it is taken at, and CG asked for more stagnates there until `max_steps`.

    The callables are pytrees where they hold arrays (bound methods of an `equinox.Module`,
    `equinox.Partial`): their arrays are then arguments of the derivative rule, not constants
    closed over from another trace.
    """

    solve: Callable[[Array, Any], tuple[Array, Any]]
    residual: Callable[[Array, Any], Array]
    gauge: Callable[[Array, Any], Array]
    precondition: Callable[[Array, Any], Array]
    free: Callable[[Any], Array]
    null_space: Callable[[Array, Any], Array]
    tolerance: Callable[[Array, Any], Array] | None = None
    rtol: float = eqx.field(static=True, default=1e-9)
    max_steps: int = eqx.field(static=True, default=5000)
    throw: bool = eqx.field(static=True, default=True)


def _materialize(primals: PyTree, tangents: PyTree) -> PyTree:
    """Zeros for the floating leaves of `primals` whose tangent is `None`."""

    def leaf(p, t):
        if t is None and eqx.is_inexact_array(p):
            return jnp.zeros_like(p)
        return t

    return jtu.tree_map(leaf, primals, tangents, is_leaf=lambda x: x is None)


@eqx.filter_custom_jvp
def stationary_point(x0: Array, args: PyTree, *, problem: StationaryProblem) -> tuple[Array, Any]:
    """`problem.solve(x0, args)`, differentiated by the rule of the module docstring (not
    through the solve; `x0` gets no derivative)."""
    return problem.solve(x0, args)


@stationary_point.def_jvp
def _stationary_point_jvp(primals, tangents, *, problem: StationaryProblem):
    x0, args = primals
    _, t_args = tangents
    # `x` from this function again: under a second derivative, its tangent is this rule again.
    x, aux = stationary_point(x0, args, problem=problem)
    t_args = _materialize(args, t_args)
    free = problem.free(args)
    _, d_residual = eqx.filter_jvp(lambda a: problem.residual(x, a), (args,), (t_args,))

    def hessian_mv(v):
        Hv = eqx.filter_jvp(lambda y: problem.residual(y, args), (x,), (free * v,))[1]
        return free * Hv + (1 - free) * v

    N = problem.null_space(x, args)
    if N.shape[0]:
        Q, _ = jnp.linalg.qr((free * N).reshape(N.shape[0], -1).T)  # orthonormal, (n, k)
        project = lambda v: v - (Q @ (Q.T @ v.ravel())).reshape(v.shape)
    else:
        project = lambda v: v

    rtol = problem.rtol if problem.tolerance is None else problem.tolerance(x, args)
    rtol = jax.lax.stop_gradient(rtol)

    def solve(matvec, rhs):
        options = CG(max_steps=problem.max_steps)
        precondition = lambda r: project(free * problem.precondition(r, args) + (1 - free) * r)
        mu, stats = pcg(matvec, project(rhs), jnp.zeros_like(rhs), precondition, options, rtol)
        # At the step cap, only a residual within the tolerance itself counts (`pcg` allows 10x
        # for the drift of its recursive residual, meant for a solve that stopped on its own).
        converged = stats.converged & ((stats.steps < problem.max_steps) | (stats.residual <= rtol))
        if problem.throw:
            mu = error_if(
                mu,
                ~converged,
                f"the implicit derivative's conjugate gradients (on the energy's Hessian) did "
                f"not reach their tolerance (the frame's adjoint_rtol statistic) within "
                f"adjoint_max_steps={problem.max_steps}: the frame may not be a strict local "
                f"minimum; raise adjoint_max_steps or LocalGlobal's adjoint_rtol",
            )
        return mu

    mu = jax.lax.custom_linear_solve(hessian_mv, -free * d_residual, solve, symmetric=True)
    _, dx = eqx.filter_jvp(problem.gauge, (x, args), (mu, t_args))
    t_aux = jtu.tree_map(lambda _: None, aux)
    return (x, aux), (dx, t_aux)
