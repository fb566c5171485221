r"""Fixed-point solvers for `optimistix.fixed_point`: plain iteration and safeguarded Anderson.

Both stop when the step is small relative to the iterate's size,

    ||f(y) - y||_inf <= atol + rtol ||y||_inf,

a criterion that, unlike an element-wise one, does not stall on coordinates that are near zero.
`rtol=None` (the default) is the tolerance the iterate's dtype can reach: `1e-8` in float64,
`8 eps` (9.5e-7) in float32, whose steps do not fall below a few roundings of the iterate
(`jaxinterp.solve._options.dtype_tolerance`).
`Anderson` (type II, Walker & Ni 2011) extrapolates from the last `memory` residuals; with an
`objective`, it keeps a step only when it does not raise the objective above that of the plain
step, so a monotone iteration (such as Local/Global, whose energy never rises) stays monotone.
Differentiation is not the solvers' concern: `solve_fixed_point` takes the adjoint. By default
Local/Global (`jaxinterp.realize.LocalGlobal`; `LocalGlobal(adjoint=...)` overrides it for ARAP)
does not differentiate the iteration at all: ARAP's derivative is conjugate gradients on the
Hessian of its energy (`jaxinterp.solve._implicit`), and AEAP refuses derivatives (its fixed
points are not isolated).
"""

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int, PyTree, Scalar

from ._options import dtype_tolerance

#: The default `rtol` in float64, and in lower precision the multiple of `eps` it is raised to.
RTOL_FLOAT64, RTOL_EPS = 1e-8, 8.0


def _flat(y: Array) -> Array:
    return y.reshape(-1)


class _PlainState(eqx.Module):
    error: Scalar


class FixedPointIteration(optx.AbstractFixedPointSolver):
    """Plain iteration `y <- f(y)` with the size-relative stopping rule of the module docstring
    (`rtol=None`: the dtype's default, see there)."""

    rtol: float | None = None  # type: ignore[assignment]
    atol: float = 0.0
    norm: Callable[[PyTree], Scalar] = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        return _PlainState(jnp.array(jnp.inf))

    def step(self, fn, y, args, options, state, tags):
        fy, aux = fn(y, args)
        rtol = dtype_tolerance(self.rtol, fy.dtype, float64=RTOL_FLOAT64, eps_multiple=RTOL_EPS)
        scale = self.atol + rtol * jnp.max(jnp.abs(fy))
        return fy, _PlainState(jnp.max(jnp.abs(fy - y)) / scale), aux

    def terminate(self, fn, y, args, options, state, tags):
        return state.error < 1, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


class _AndersonState(eqx.Module):
    dG: Float[Array, "m n"]  # differences of residuals g = f(y) - y
    dF: Float[Array, "m n"]  # differences of images f(y)
    g_prev: Float[Array, " n"]
    f_prev: Float[Array, " n"]
    count: Int[Array, ""]
    error: Scalar
    accepted: Int[Array, ""]


class Anderson(optx.AbstractFixedPointSolver):
    r"""Anderson acceleration (type II) of a fixed-point iteration, optionally safeguarded.

    **Arguments:**

    - `rtol`, `atol`: the stopping rule `||f(y) - y||_inf <= atol + rtol ||y||_inf` (`rtol`
      `None`: `1e-8` in float64, `8 eps` in lower precision; see the module docstring).
    - `memory`: the number of past residuals used.
    - `regularization`: Tikhonov regularization of the small least-squares problem (whose
      columns are normalized).
    - `objective`: optional `objective(y, args) -> scalar`; an extrapolated step whose objective
      is above that of the plain step `f(y)` is replaced by the plain step.
    """

    rtol: float | None = None  # type: ignore[assignment]
    atol: float = 0.0
    norm: Callable[[PyTree], Scalar] = optx.max_norm
    memory: int = eqx.field(static=True, default=5)
    regularization: float = 1e-10
    objective: Callable[[Array, Any], Scalar] | None = eqx.field(static=True, default=None)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        n = y.size
        zeros = jnp.zeros((self.memory, n), dtype=y.dtype)
        return _AndersonState(
            dG=zeros,
            dF=zeros,
            g_prev=jnp.zeros(n, dtype=y.dtype),
            f_prev=jnp.zeros(n, dtype=y.dtype),
            count=jnp.array(0),
            error=jnp.array(jnp.inf, dtype=y.dtype),
            accepted=jnp.array(0),
        )

    def step(self, fn, y, args, options, state, tags):
        fy, aux = fn(y, args)
        f = _flat(fy)
        g = f - _flat(y)
        rtol = dtype_tolerance(self.rtol, f.dtype, float64=RTOL_FLOAT64, eps_multiple=RTOL_EPS)
        scale = self.atol + rtol * jnp.max(jnp.abs(f))
        error = jnp.max(jnp.abs(g)) / scale
        slot = state.count % self.memory
        has_prev = state.count > 0
        dG = jnp.where(has_prev, state.dG.at[slot].set(g - state.g_prev), state.dG)
        dF = jnp.where(has_prev, state.dF.at[slot].set(f - state.f_prev), state.dF)
        n_hist = jnp.minimum(state.count, self.memory)
        # Each history pair is scaled by the norm of its residual difference, so the small
        # least-squares problem stays well conditioned as the residuals vanish; every division
        # and the solve are guarded (double `where`), which keeps the unrolled derivative finite.
        norms2 = jnp.sum(dG**2, axis=1)
        ok = (jnp.arange(self.memory) < n_hist) & (norms2 > 0)
        scale = jnp.sqrt(jnp.where(ok, norms2, 1.0))
        dG_v = jnp.where(ok[:, None], dG / scale[:, None], 0.0)
        dF_v = jnp.where(ok[:, None], dF / scale[:, None], 0.0)
        A = dG_v @ dG_v.T + jnp.diag(jnp.where(ok, self.regularization, 1.0))
        gamma = jnp.where(ok, jnp.linalg.solve(A, dG_v @ g), 0.0)
        candidate = (f - gamma @ dF_v).reshape(y.shape)
        if self.objective is None:
            take = jnp.array(True)
        else:
            take = self.objective(candidate, args) <= self.objective(fy, args)
        take = take & jnp.all(jnp.isfinite(candidate))
        new_y = jnp.where(take, candidate, fy)
        new_state = _AndersonState(
            dG=dG,
            dF=dF,
            g_prev=g,
            f_prev=f,
            count=state.count + 1,
            error=error,
            accepted=state.accepted + take.astype(int),
        )
        return new_y, new_state, aux

    def terminate(self, fn, y, args, options, state, tags):
        return state.error < 1, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {"accelerated_steps": state.accepted}


def solve_fixed_point(
    fn: Callable[[Array, PyTree], Array],
    y0: Array,
    args: PyTree,
    *,
    solver: optx.AbstractFixedPointSolver,
    max_steps: int,
    adjoint: optx.AbstractAdjoint,
) -> tuple[Array, Int[Array, ""], Bool[Array, ""]]:
    """Runs `optimistix.fixed_point` without throwing; returns `(y, steps, converged)`."""
    sol: optx.Solution = optx.fixed_point(
        fn, solver, y0, args=args, max_steps=max_steps, adjoint=adjoint, throw=False
    )
    converged = jnp.asarray(sol.result == optx.RESULTS.successful)
    return sol.value, sol.stats["num_steps"], converged
