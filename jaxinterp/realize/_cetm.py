r"""Conformal equivalence of triangle meshes (Springborn, Schröder & Pinkall 2008), Alg. 5.

The frame's intrinsic mesh (edge lengths `l` of Alg. 3) is made flat by a discrete conformal
change `l~_ij = exp((u_i + u_j) / 2) l_ij` with `u = 0` on the boundary (Alg. 5, line 4) and
target angle sum `2 pi` (zero curvature) at every interior vertex. The scale factors minimize the
convex energy of Springborn et al. (their Eq. 9, in the variables `u`, `lambda~ = 2 log l~`):

    E(u) = sum_faces [ sum_c ( alpha_c lambda~_c + 2 Л(alpha_c) ) - pi (u_i + u_j + u_k) ]
           + 2 pi sum_{i interior} u_i,

`alpha_c` the corner angles of the face with lengths `l~` and `lambda~_c` its opposite edge,
`Л(x) = -int_0^x log|2 sin s| ds` Lobachevsky's function. Its gradient is
`dE/du_i = 2 pi - (angle sum at i)` and its Hessian the cotan Laplacian of the current lengths
(weights `(cot alpha + cot beta) / 2`), positive semi-definite. The energy stays convex and C^1
past degeneracy when a face whose lengths break the triangle inequality gets the angles
`(pi, 0, 0)` (`jaxinterp.geometry.corner_angles` does that), so a Newton step that overshoots is
caught by the line search, not by a NaN.

**Newton.** From `u = 0`, each step solves `H d = -g` on the interior vertices with
`newton_solver` (the host Cholesky on the CPU; an inexact Newton step by CG elsewhere), then
backtracks `s = 1, 1/2, ...` until Armijo's condition `E(u + s d) <= E(u) + c s g.d` holds (with
an allowance of a few ulps of the energy's magnitude, which is what decides near the optimum). It
stops when the largest interior angle defect is below `atol` (radians): by default `1e-10` in
float64 and `128 eps` (1.5e-5) in float32, whose angle sums (of up to a dozen corner angles
near 1) carry a rounding error of a few `eps` each, a few `1e-6` rad in all
(`ATOL_FLOAT64`, `ATOL_EPS`).

**Gradients.** The loop runs on `stop_gradient` inputs; its result `u*` is refined by one more
exact Newton step, `u = u* - H^{-1} g(u*, l)`. The derivative is the implicit function theorem's
`du = -H(u, l)^{-1} (dg/dl) dl` (`g(u(l), l) = 0`), a `custom_jvp` whose rule is written with `u`
(this function again), `H(u, l)` and `g(u, l)`, all differentiable, so the rule's own derivative is
the second derivative of `u(l)`, including the terms of `H`'s dependence on `u` and `l` that a
Newton step with `u*` and `H` held fixed would drop. One linear solve
(`jax.lax.custom_linear_solve`) per tangent; `jax.grad`, `jax.jvp`, `jax.hessian`, `vmap`.

**Layout.** With flat, compatible lengths `l~` an isometric embedding exists (an immersion of the
disk, or of the mesh with holes); it is the minimizer of the LSCM energy with the cotan Laplacian
of `l~` (its conformal energy is zero there), so `jaxinterp.realize._lscm.lscm` with the
interpolator's two pins lays it out up to a similarity, scaled to the total (Heron) area of the
blended intrinsic mesh and placed by the interpolator's alignment. At t = 0 and t = 1 the blended
mesh is already flat, Newton takes no step, and the frame is the source or the target. Meshes with
holes are supported (`u = 0` on every loop).
"""

import math
from fractions import Fraction
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..blend._lengths import safe_blended_lengths
from ..geometry._connectivity import Connectivity
from ..geometry._intrinsic import (
    angle_sums,
    check_triangle_inequality,
    corner_angles,
    corner_lengths,
    heron_areas,
    intrinsic_laplacian,
)
from ..geometry._laplacian import EdgeLaplacian, solve_pinned
from ..solve._checks import error_if
from ..solve._linear_solve import CG, Cholesky, LinearSolver, tight_solver
from ..solve._memory import MODELS, MemoryModel
from ..solve._options import check_integer, check_optional_tolerance, dtype_tolerance
from ._align import normalize_area
from ._base import AbstractRealization
from ._bff import angle_solver, interior_mask
from ._lscm import lscm

#: Newton's default `atol` in float64, and in lower precision the multiple of `eps` it is raised
#: to: the angle defects of an exactly flat mesh are a few `1e-6` rad in float32.
ATOL_FLOAT64, ATOL_EPS = 1e-10, 128.0


def _bernoulli(n: int) -> list[Fraction]:
    B = [Fraction(1)]
    for m in range(1, n + 1):
        B.append(-sum((math.comb(m + 1, k) * B[k] for k in range(m)), Fraction(0)) / (m + 1))
    return B


_N_TERMS = 24
_B = _bernoulli(2 * _N_TERMS)
# Cl_2(x) = x - x log x + sum_k |B_2k| / (2k (2k+1)!) x^(2k+1),  |x| < 2 pi.
_CLAUSEN_COEF = tuple(
    float(abs(_B[2 * k]) / (2 * k * math.factorial(2 * k + 1))) for k in range(1, _N_TERMS + 1)
)


def clausen2(x: Float[Array, "..."]) -> Float[Array, "..."]:
    r"""Clausen's function `Cl_2(x) = -int_0^x log|2 sin(s/2)| ds` for `x` in `[0, 2 pi]`.

    The Bernoulli series on `[0, pi]` (ratio `(x / 2 pi)^2 <= 1/4`, 24 terms: rounding-level) and
    the antisymmetry `Cl_2(2 pi - x) = -Cl_2(x)` on `[pi, 2 pi]`.
    """
    upper = x > jnp.pi
    y = jnp.where(upper, 2 * jnp.pi - x, x)
    pos = y > 0
    ys = jnp.where(pos, y, 1.0)
    y2 = y * y
    series = jnp.zeros_like(y)
    for c in reversed(_CLAUSEN_COEF):
        series = series * y2 + c
    value = y - jnp.where(pos, y * jnp.log(ys), 0.0) + y * y2 * series
    return jnp.where(upper, -value, value)


def lobachevsky(x: Float[Array, "..."]) -> Float[Array, "..."]:
    r"""Lobachevsky's function `Л(x) = -int_0^x log|2 sin s| ds = Cl_2(2 x) / 2` on `[0, pi]`."""
    return 0.5 * clausen2(2 * x)


def _scaled_lengths(ell: Array, u: Array, conn: Connectivity) -> Array:
    e = conn.edges
    return ell * jnp.exp(0.5 * (u[e[:, 0]] + u[e[:, 1]]))


def cetm_energy(u: Float[Array, " V"], ell: Float[Array, " E"], conn: Connectivity) -> Array:
    """The CETM energy `E(u)` of the module docstring (`u = 0` at boundary vertices)."""
    lengths = corner_lengths(_scaled_lengths(ell, u, conn), conn.face_edges)
    alpha = corner_angles(lengths)
    face = jnp.sum(2 * alpha * jnp.log(lengths) + 2 * lobachevsky(alpha), axis=-1)
    free = interior_mask(conn, ell.dtype)
    return jnp.sum(face) - jnp.pi * jnp.sum(u[conn.F]) + 2 * jnp.pi * jnp.sum(free * u)


def _energy_scale(u: Array, ell: Array, conn: Connectivity) -> Array:
    """The magnitude of the energy's terms (to size the rounding allowance of the line search)."""
    lengths = corner_lengths(_scaled_lengths(ell, u, conn), conn.face_edges)
    return jnp.sum(2 * jnp.pi * jnp.abs(jnp.log(lengths))) + 4 * jnp.pi * jnp.sum(
        jnp.abs(u[conn.F])
    )


def cetm_gradient(u: Float[Array, " V"], ell: Float[Array, " E"], conn: Connectivity) -> Array:
    """`dE/du = 2 pi - angle sum` at interior vertices, 0 at boundary vertices."""
    lengths = corner_lengths(_scaled_lengths(ell, u, conn), conn.face_edges)
    theta = angle_sums(corner_angles(lengths), conn.F, conn.n_vertices)
    return interior_mask(conn, ell.dtype) * (2 * jnp.pi - theta)


def _hessian(u: Array, ell: Array, conn: Connectivity) -> EdgeLaplacian:
    """The Hessian of `E`: the cotan Laplacian of the metric `exp(u) ell` (used on the interior
    block, the boundary rows pinned)."""
    lengths = corner_lengths(_scaled_lengths(ell, u, conn), conn.face_edges)
    return intrinsic_laplacian(lengths, conn)


class _State(eqx.Module):
    u: Array
    g: Array
    energy: Array
    step: Array
    cg_steps: Array
    stalled: Array


def newton(
    ell: Float[Array, " E"],
    conn: Connectivity,
    *,
    atol: float,
    max_steps: int,
    newton_solver: LinearSolver,
    armijo: float = 1e-4,
    max_backtracks: int = 40,
) -> tuple[Array, dict[str, Array]]:
    """Minimizes the CETM energy from `u = 0` by Newton with Armijo backtracking (no gradient)."""
    ell = jax.lax.stop_gradient(ell)
    n = conn.n_vertices
    eps = jnp.finfo(ell.dtype).eps

    def cond(s: _State):
        return (jnp.max(jnp.abs(s.g)) > atol) & (s.step < max_steps) & ~s.stalled

    def body(s: _State):
        H = _hessian(s.u, ell, conn)
        d, st = solve_pinned(H, conn.boundary, -s.g, solver=newton_solver)
        gd = jnp.sum(s.g * d)
        slack = 64 * eps * _energy_scale(s.u, ell, conn)

        def ls_cond(c):
            h, e_new, k = c
            return (e_new > s.energy + armijo * h * gd + slack) & (k < max_backtracks)

        def ls_body(c):
            h, _, k = c
            h = 0.5 * h
            return h, cetm_energy(s.u + h * d, ell, conn), k + 1

        h0 = jnp.ones((), ell.dtype)
        h, e_new, k = jax.lax.while_loop(
            ls_cond, ls_body, (h0, cetm_energy(s.u + d, ell, conn), jnp.array(0))
        )
        ok = (k < max_backtracks) & (gd < 0)
        u = jnp.where(ok, s.u + h * d, s.u)
        return _State(
            u=u,
            g=jnp.where(ok, cetm_gradient(u, ell, conn), s.g),
            energy=jnp.where(ok, e_new, s.energy),
            step=s.step + 1,
            cg_steps=s.cg_steps + st.steps,
            stalled=~ok,
        )

    u0 = jnp.zeros(n, dtype=ell.dtype)
    s0 = _State(
        u=u0,
        g=cetm_gradient(u0, ell, conn),
        energy=cetm_energy(u0, ell, conn),
        step=jnp.array(0),
        cg_steps=jnp.array(0),
        stalled=jnp.array(False),
    )
    s = jax.lax.while_loop(cond, body, s0)
    residual = jnp.max(jnp.abs(s.g))
    return s.u, {
        "iterations": s.step,
        "newton_solver_steps": s.cg_steps,
        "residual": residual,
        "energy": s.energy,
        "converged": residual <= atol,
    }


@eqx.filter_custom_jvp
def _flat_scale_factors(ell, conn, *, newton_options, solver):
    """`u(ell)`: Newton's minimizer refined by one exact Newton step, `u* - H^{-1} g(u*)`, with
    `(u, stats)`; differentiated by the implicit function theorem (`_flat_scale_factors_jvp`)."""
    ell = jax.lax.stop_gradient(ell)
    u_star, stats = newton(ell, conn, **newton_options)
    du, st = solve_pinned(
        _hessian(u_star, ell, conn), conn.boundary, cetm_gradient(u_star, ell, conn), solver=solver
    )
    return u_star - du, dict(stats, cg_steps=stats["newton_solver_steps"] + st.steps)


@_flat_scale_factors.def_jvp
def _flat_scale_factors_jvp(primals, tangents, *, newton_options, solver):
    r"""`du = -H(u, ell)^{-1} (dg/d ell) d ell` at the solution `u = u(ell)` (`g(u(ell), ell) = 0`).

    Every piece is itself differentiable: `u` is this function again (so its derivative is this
    rule again), and the Hessian `H(u, ell)` and `dg/d ell` depend on both, so the derivative of
    the rule is the second derivative of `u(ell)`, Hessian terms included
    (`-H^{-1} (g_ll[dl, dl] + 2 g_ul[du, dl] + g_uu[du, du] + g_l d^2 l)`)."""
    ell, conn = primals
    t_ell, _ = tangents
    u, stats = _flat_scale_factors(ell, conn, newton_options=newton_options, solver=solver)
    if t_ell is None:
        t_ell = jnp.zeros_like(ell)
    H = _hessian(u, ell, conn)
    # The tangent of `-H^{-1} g(u, e)` in `e` alone: the solve's tangent is linear in `d ell`
    # (its run-time checks look at the primal solve only, whose right-hand side is ~0).
    step = lambda e: -solve_pinned(H, conn.boundary, cetm_gradient(u, e, conn), solver=solver)[0]
    _, du = jax.jvp(step, (ell,), (t_ell,))
    return (u, stats), (du, jax.tree.map(lambda _: None, stats))


def cetm_scale_factors(
    ell: Float[Array, " E"],
    conn: Connectivity,
    *,
    atol: float | None = None,
    max_steps: int = 50,
    newton_solver: LinearSolver = CG(rtol=1e-8, throw=False),
    solver: LinearSolver = CG(rtol=1e-12),
    throw: bool = True,
) -> tuple[Float[Array, " V"], dict[str, Array]]:
    """The flattening scale factors `u` (`u = 0` on the boundary) of the edge lengths `ell`, with
    implicit-function-theorem derivatives of every order (module docstring). Returns
    `(u, stats)`. `atol=None`: the default of `ell`'s dtype (`ATOL_FLOAT64`, `ATOL_EPS`)."""
    atol = dtype_tolerance(atol, ell.dtype, float64=ATOL_FLOAT64, eps_multiple=ATOL_EPS)
    newton_options = dict(atol=atol, max_steps=max_steps, newton_solver=newton_solver)
    u, stats = _flat_scale_factors(
        ell, conn, newton_options=newton_options, solver=angle_solver(solver)
    )
    if throw:
        u = error_if(
            u,
            ~stats["converged"],
            "CETM: Newton's method did not flatten the metric (largest angle defect above atol "
            "within max_steps, or the line search failed); raise max_steps or loosen atol",
        )
    return u, stats


def _concrete_float(value) -> float:
    """`float(value)`, or `inf` for an array under a trace (not checked then)."""
    try:
        return float(value)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return math.inf


def _newton_default() -> LinearSolver:
    return Cholesky() if jax.default_backend() == "cpu" else CG(rtol=1e-8, throw=False)


class CETM(AbstractRealization):
    r"""Conformal flattening of the blended edge lengths (Springborn et al. 2008; Sec. 6.2, Alg. 5).

    `u = 0` on the boundary, zero curvature inside; Newton with a line search on the CETM energy,
    then an LSCM layout of the flat metric (see the module docstring). Use with edge-length
    blending (Alg. 3); exact at t = 0 and t = 1.

    **Arguments:**

    - `atol`: stop Newton when every interior angle defect is below it (radians); `None` (the
      default): 1e-10 in float64, `128 eps` (1.5e-5) in float32 (module docstring).
    - `max_steps`: Newton's iteration cap.
    - `newton_solver`: the linear solver of the Newton steps: `jaxinterp.Cholesky` on the CPU,
      else an inexact `CG(rtol=1e-8, throw=False)` (the line search copes).
    - `solver`: the linear solver of the implicit step (the derivative's solve) and of the LSCM
      layout (`jaxinterp.Cholesky` on the CPU, else `CG(rtol=1e-12)`).
    - `throw`: raise (through `equinox.error_if`) when Newton does not converge.

    **Raises:** a run-time error mentioning "triangle inequality" when the blended lengths of
    some face are not a triangle (log blending under strong angle distortion), or when the
    flattened lengths are not (which a converged CETM does not produce in practice).

    Frame statistics: `iterations`, `cg_steps`, `residual` (largest angle defect before the
    final implicit step), `energy`, `converged`, `lscm_cg_steps`,
    `triangle_inequality_violations`.
    """

    names: ClassVar[tuple[str, ...]] = ("cetm",)
    # Its Newton iteration is a `while_loop`, which checkify refuses under `vmap`.
    batch_checks: ClassVar[bool] = False

    blends_edge_lengths: ClassVar[bool] = True
    atol: float | None = None
    max_steps: int = eqx.field(static=True, default=50)
    newton_solver: LinearSolver = eqx.field(default_factory=_newton_default)
    solver: LinearSolver = eqx.field(default_factory=tight_solver)
    throw: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        check_optional_tolerance("CETM", "atol", self.atol)
        check_integer("CETM", "max_steps", self.max_steps, 1)

    def memory_model(self) -> MemoryModel:
        return MODELS["cetm"]

    def supports_float32(self) -> bool:
        # Newton's and the layout's solves on the host (float64 whatever the dtype), and an
        # `atol` above float32's rounding of the angle sums.
        return self.float32_limit() == ""

    def float32_limit(self) -> str:
        if any(not s.on_host for s in self.solvers()):
            return super().float32_limit()
        floor = ATOL_EPS * float(jnp.finfo(jnp.float32).eps)
        if self.atol is not None and _concrete_float(self.atol) < floor:
            return (
                f"atol={self.atol} (radians) is below what Newton reaches in float32, whose angle"
                f" sums carry a rounding error of a few 1e-6: pass atol=None (its float32"
                f" default, 128 eps = {floor:.2g}) or a larger value"
            )
        return ""

    def __call__(self, interp, t):
        conn = interp.conn
        (l_t,), (ell,) = safe_blended_lengths(interp, t, [conn.edges])
        u, stats = cetm_scale_factors(
            ell,
            conn,
            atol=self.atol,
            max_steps=self.max_steps,
            newton_solver=self.newton_solver,
            solver=self.solver,
            throw=self.throw,
        )
        flat = corner_lengths(_scaled_lengths(ell, u, conn), conn.face_edges)
        L = intrinsic_laplacian(flat, conn)
        X, st = lscm(L, conn, conn.pins, interp.V0[conn.pins], x0=interp.V0, solver=self.solver)
        X = normalize_area(X, conn.F, jnp.sum(heron_areas(corner_lengths(ell, conn.face_edges))))
        X, bad = check_triangle_inequality(X, corner_lengths(l_t, conn.face_edges))
        X, bad_flat = check_triangle_inequality(X, flat)
        stats = dict(
            stats,
            lscm_cg_steps=st.steps,
            converged=stats["converged"] & st.converged,
            triangle_inequality_violations=jnp.sum(bad) + jnp.sum(bad_flat),
        )
        return X, stats


__all__ = ["CETM", "cetm_energy", "cetm_gradient", "cetm_scale_factors", "clausen2", "lobachevsky"]
