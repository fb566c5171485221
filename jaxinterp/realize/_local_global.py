r"""Local/Global ARAP and AEAP realization of a triangle soup (Sec. 6.1.3, Alg. 4 lines 10-11).

The Local/Global parameterization of Liu et al. 2008 with the paper's three modifications: the
soup `M_soup` of the blended triangles replaces the flattened 3D mesh, LSCM with `Delta_cor` gives
the initial embedding, and `Delta_cor` with the soup's angles is the global step's operator.

- Local step: per face, the Jacobian `J_f` of the map soup -> current embedding is projected:
  ARAP, Eq. (18): both singular values set to 1, the closest rotation `a / |a|` (complex form);
  AEAP, Eq. (20): both divided by `sqrt(s1 s2)`, i.e. `T_f = J_f / sqrt(det J_f)`.
- Global step: `Delta_cor x = b`, `b_i = sum_f sum_{edges (i,j) of f} w_fij T_f (p_i - p_j)`,
  the minimizer of `sum_f sum_c (cot_fc / 2) |x_i - x_j - T_f (p_i - p_j)|^2`.
- Energies: ARAP Eq. (19) `sum_f A_f ((s1 - 1)^2 + (s2 - 1)^2)`; AEAP Eq. (21)
  `sum_f A_f (s1/s2 + s2/s1) (sqrt(s1 s2) - 1)^2`, `A_f` the soup triangle's area.

The iteration is a fixed point `x = G(x)` solved by `optimistix.fixed_point`. `G` commutes with
rigid motions, so its fixed points would come in families along which `I - dG/dx` is singular:
the gauge is fixed inside `G` by removing the weighted mean and turning the best-fit rotation
relative to the initial embedding to zero after every global step. The global step's CG is
warm-started from the current iterate with a tolerance far below the outer one: a looser inner
solve returns its warm start unchanged and stalls the outer iteration.

Derivatives (ARAP). The global step minimizes `E(x, T) = sum_f A_f ||J_f(x) - T_f||^2` (the
cotangent form above is that sum), so the ARAP energy is `E(x) = min_T E(x, T)` and, by the
envelope theorem, its gradient is `2 (Delta_cor x - b(T(x)))`: the Local/Global fixed point is
a stationary point of Eq. (19), and `I - dG/dx = Delta_cor^-1 H` with `H` the (symmetric)
Hessian of Eq. (19). `jax.grad` and `jax.jvp` solve `H mu = rhs` by conjugate gradients
preconditioned with the frame's `Delta_cor` solve (`jaxinterp.solve._implicit`), matrix-free
(never a dense `2V x 2V` Jacobian and its LU), instead of a backward pass through the iterations.

Derivatives (AEAP): none. Eq. (21) vanishes exactly on the area-preserving embeddings
(`det J_f = 1` on every face), and every one of them is a fixed point (the local step returns
`T_f = J_f(x)`, whose divergence is `Delta_cor x`). A disk mesh has `2V - 3` shape coordinates
against `F = 2V - B - 2` area constraints, so the fixed points form a manifold of dimension
`B - 1`. The frame is the member of that family the Anderson iteration reaches from the LSCM
start, with no implicit derivative; fixing the free directions would select another frame than
the forward computes. `jax.grad`, `jax.jvp`, `jax.hessian` of an AEAP frame raise `ValueError`
when traced, naming AEAP, rather than return a derivative that finite differences contradict.

Padded meshes (`jaxinterp.realize._padded`). The soup Jacobians are the identity on padded
faces (safe edge matrices in place of points, which have no inverse), whose cotangent weights
and areas are 0; the padded vertices are held at 0 by every global step and by the gauge. The
iterate's padded entries are then exact zeros from the start, and so are their residuals
`G(x) - x`: Anderson's inner products, its objective, the stopping norm, the free set and
null space of the implicit derivative and its CG are those of the real mesh, up to the
rounding of longer reductions.
"""

from typing import ClassVar, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float

from ..blend._blend import affine_jacobians, singular_values, triangle_edges
from ..geometry._connectivity import Connectivity
from ..geometry._laplacian import (
    EdgeLaplacian,
    edge_laplacian,
    poisson_rhs,
    solve_pinned,
)
from ..geometry._soup import triangle_areas
from ..solve._checks import error_if
from ..solve._fixed_point import Anderson, FixedPointIteration, solve_fixed_point
from ..solve._implicit import StationaryProblem, stationary_point
from ..solve._linear_solve import LinearSolver, tight_solver
from ..solve._memory import MODELS, MemoryModel
from ..solve._options import check_integer, check_optional_tolerance, dtype_tolerance
from ._align import normalize_area
from ._base import AbstractRealization
from ._lscm import lscm
from ._padded import cotangents_of_faces, pinned_with_held, real_faces, real_vertices


def soup_jacobians(X: Float[Array, "V 2"], P: Float[Array, "F 3 2"], F) -> Float[Array, "F 2 2"]:
    """Jacobians of the per-face maps from the soup triangles `P` to the embedding `X`; the
    identity on padded faces, whose triangles are points: both edge matrices are replaced by the
    identity there before the division by the soup triangle's determinant, so that no `0 / 0`
    reaches the local step, the energy or a derivative (as in `cotangents_of_faces`)."""
    real = real_faces(F)[:, None, None]
    eye = jnp.eye(2, dtype=P.dtype)
    E0 = jnp.where(real, triangle_edges(P), eye)
    E1 = jnp.where(real, triangle_edges(X[F]), eye)
    return affine_jacobians(E0, E1)


def local_step(J: Float[Array, "F 2 2"], mode: str) -> Float[Array, "F 2 2"]:
    """The projected Jacobians of Eq. (18) (`"arap"`) or Eq. (20) (`"aeap"`)."""
    if mode == "arap":
        a_re = (J[:, 0, 0] + J[:, 1, 1]) / 2
        a_im = (J[:, 1, 0] - J[:, 0, 1]) / 2
        r = jnp.hypot(a_re, a_im)
        c, s = a_re / r, a_im / r
        return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)
    det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    return J / jnp.sqrt(jnp.abs(det))[:, None, None]


def local_global_energy(
    X: Float[Array, "V 2"], P: Float[Array, "F 3 2"], F, mode: str
) -> Float[Array, ""]:
    """The energy of Eq. (19) (ARAP) or Eq. (21) (AEAP) of the embedding `X` of the soup `P`."""
    s1, s2 = singular_values(soup_jacobians(X, P, F))
    A = triangle_areas(P)
    if mode == "arap":
        return jnp.sum(A * ((s1 - 1) ** 2 + (s2 - 1) ** 2))
    return jnp.sum(A * (s1 / s2 + s2 / s1) * (jnp.sqrt(jnp.abs(s1 * s2)) - 1) ** 2)


def _fix_gauge(X: Array, ref: Array, w: Array) -> Array:
    """Removes the `w`-weighted mean and the best-fit rotation relative to `ref` (centered)."""
    X = X - jnp.sum(w[:, None] * X, axis=0) / jnp.sum(w)
    re = jnp.sum(w * (ref[:, 0] * X[:, 0] + ref[:, 1] * X[:, 1]))
    im = jnp.sum(w * (ref[:, 0] * X[:, 1] - ref[:, 1] * X[:, 0]))
    r = jnp.hypot(re, im)
    c, s = re / r, -im / r
    return jnp.stack([c * X[:, 0] - s * X[:, 1], s * X[:, 0] + c * X[:, 1]], axis=1)


def _rotation_about(X: Array, pin: Array) -> Array:
    """The infinitesimal rotation of `X` about vertex `pin`."""
    D = X - X[pin]
    return jnp.stack([-D[:, 1], D[:, 0]], axis=1)


def _gauge(X: Array, args: "_Args") -> Array:
    """`_fix_gauge`, with the padded vertices (weight 0 in it) held at 0."""
    return jnp.where(args.real[:, None], _fix_gauge(X, args.ref, args.w), 0.0)


def _free(args: "_Args") -> Array:
    """1 on the coordinates the implicit derivative solves for, 0 on the pinned vertex and the
    padded ones (on which the Hessian of Eq. 19 is zero)."""
    free = jnp.ones_like(args.ref).at[args.conn.pins[0]].set(0.0)
    return jnp.where(args.real[:, None], free, 0.0)


def _null_space(X: Array, args: "_Args") -> Array:
    """The rotation about the pinned vertex, 0 on the padded vertices: `(1, V, 2)`."""
    return jnp.where(args.real[:, None], _rotation_about(X, args.conn.pins[0]), 0.0)[None]


#: The default `rtol` and `adjoint_rtol` in float64, and in lower precision the multiples of `eps`
#: they are raised to (`LocalGlobal.tolerances`): the iteration's steps reach a few roundings of
#: the frame; the Hessian's products lose about `eps / (1 - contraction)` (hundreds of `eps` on
#: real meshes), which bounds the relative residual the derivative's CG reaches.
RTOL_FLOAT64, RTOL_EPS, ADJOINT_EPS = 1e-9, 8.0, 4096.0

#: Why AEAP cannot serve float32 (`LocalGlobal.float32_limit`), as measured.
AEAP_FLOAT32_LIMIT = (
    "AEAP's fixed points are not isolated (see jaxinterp.realize._local_global), so its frame is"
    " the member of a family the iteration reaches, and float32's rounding changes the path:"
    " on a 300-face figure and the coarse horse its frames were 2e-4 to 6e-4 of the"
    " bounding-box diagonal off the float64 frames (the bar is 1e-4) at every tolerance float32"
    " reaches, accelerated or not (float64 itself moves by 5e-4 between rtol 1e-6 and 1e-9)"
)

#: Why ARAP cannot serve float32 (`LocalGlobal.float32_limit`), as measured.
ARAP_FLOAT32_LIMIT = (
    "along its soft modes the iteration contracts so slowly that the frame is hundreds of times"
    " its last step off the fixed point: on the coarse horse, float32 frames stopped at rtol ="
    " 8 eps (9.5e-7, about what float32 reaches) were 1.7e-4 of the bounding-box diagonal off"
    " the float64 frames (the bar is 1e-4), and after one Newton step on the stationarity,"
    " which brings them to 5e-5, the implicit derivative's conjugate gradients no longer reach"
    " even 4.9e-4 (the Hessian's products lose eps / (1 - contraction))"
)

AEAP_NOT_DIFFERENTIABLE = (
    "realize='aeap' (Local/Global AEAP) has no derivative: its energy (Eq. 21) vanishes on "
    "every area-preserving embedding of the soup, and those form a family of dimension B - 1 "
    "beyond the rigid motions (B: the number of boundary vertices) on which every point is a "
    "fixed point of the iteration, so the frame is the member the iteration happens to reach "
    "from its LSCM start, not a function of t, V0 and V1 with a derivative. Differentiate "
    "through realize='arap' (an implicit derivative on its isolated fixed point) or 'lscm', "
    "or pass AEAP inputs without a derivative (jax.lax.stop_gradient of t, V0 and V1)"
)


@eqx.filter_custom_jvp
def _refuse_derivatives(X0: Array, args: "_Args", *, solve) -> tuple[Array, tuple[Array, Array]]:
    """`solve(X0, args)`, whose derivative (forward or reverse mode, any order) raises
    `ValueError(AEAP_NOT_DIFFERENTIABLE)` when it is traced (see the module docstring)."""
    return solve(X0, args)


@_refuse_derivatives.def_jvp
def _refuse_derivatives_jvp(primals, tangents, *, solve):
    raise ValueError(AEAP_NOT_DIFFERENTIABLE)


def _iterate_implicit(realization: "LocalGlobal", X0: Array, args: "_Args"):
    """`realization._iterate` with the implicit adjoint, as a pytree (`equinox.Partial`), so that
    the realization's arrays (its solver's handle) are arguments, not constants, of the
    derivative rules that call it."""
    return realization._iterate(X0, args, optx.ImplicitAdjoint())


class _Args(eqx.Module):
    P: Array
    cot: Array
    L: EdgeLaplacian
    ref: Array
    w: Array
    conn: Connectivity
    real: Array  # (V,) bool: False on the padded vertices (`real_vertices`)


class LocalGlobal(AbstractRealization):
    r"""Local/Global ARAP or AEAP realization of the blended soup (Sec. 6.1.3).

    **Arguments:**

    - `mode`: `"arap"` (Eq. 18-19) or `"aeap"` (Eq. 20-21).
    - `rtol`: stop when an iteration moves no vertex by more than `rtol` times the frame's size
      (its largest coordinate about its centroid). Local/Global converges slowly along soft
      modes, so the frame's error can be far larger than the last step: the float64 default
      1e-9 keeps finite differences of frames consistent with the implicit gradient on real
      meshes (1e-7 is too loose for that). `None` (the default): 1e-9 in float64, `8 eps`
      (9.5e-7) in float32, where a step does not fall below a few roundings of the frame
      (`tolerances`).
    - `max_steps`: the iteration cap. Not converging within it is reported in the frame's
      statistics (`"converged"`), and raised at run time when `throw`.
    - `accelerate`: Anderson acceleration (safeguarded, so the energy still never rises) when
      True, plain Local/Global iteration when False; see `benchmarks/` for the comparison.
    - `memory`: Anderson's history length.
    - `solver`: the linear solver of the LSCM start and the global steps (`jaxinterp.Cholesky`,
      the CPU default, factors `Delta_cor` once per frame; with `jaxinterp.CG` keep its `rtol`
      well below `rtol`: the default off the CPU is `CG(rtol=1e-12)`).
    - `adjoint_rtol`, `adjoint_max_steps`: the conjugate gradients of ARAP's implicit
      derivative (on the Hessian of Eq. 19, preconditioned with the frame's `Delta_cor` solve:
      see the module docstring). Each step costs one global-step solve, and their number grows
      with the square root of the forward iteration's slowness. CG stops at the relative
      residual `max(adjoint_rtol, 10 eps)`, `eps` the relative stationarity residual the frame
      reached (`adjoint_tolerance`; the frame's `"adjoint_rtol"` statistic): a derivative is no
      more accurate than its fixed point. Not reaching it within `adjoint_max_steps` raises
      (when `throw`). `adjoint_rtol=None` (the default): 1e-9 in float64, `4096 eps` (4.9e-4)
      in float32, where the Hessian's products lose about `eps / (1 - contraction)`.
    - `adjoint`: an `optimistix` adjoint replacing ARAP's default (`None`: the Hessian rule
      above; AEAP takes none, having no derivative: see the module docstring), e.g.
      `optimistix.RecursiveCheckpointAdjoint()` to differentiate ARAP's unrolled iterations
      (for checking; much more expensive), or
      `optimistix.ImplicitAdjoint(lineax.GMRES(...))` for a Krylov solve on `I - dG/dx`.
    - `throw`: raise (through `equinox.error_if`) when the iteration does not converge.

    Frame statistics: `"iterations"`, `"energy"` (Eq. 19 or 21 at the result),
    `"initial_energy"` (at the LSCM start), `"converged"`, `"lscm_cg_steps"`, and for ARAP
    `"adjoint_rtol"` (the tolerance a derivative's CG will use).
    """

    names: ClassVar[tuple[str, ...]] = ("arap", "aeap")
    realizes_soup: ClassVar[bool] = True
    # Padded meshes give the unpadded frames and derivatives (see the module docstring).
    pads: ClassVar[bool] = True

    @classmethod
    def from_name(cls, name: str) -> "LocalGlobal":
        return cls(mode="aeap" if name == "aeap" else "arap")

    mode: Literal["arap", "aeap"] = eqx.field(static=True, default="arap")
    rtol: float | None = None
    max_steps: int = eqx.field(static=True, default=1000)
    accelerate: bool = eqx.field(static=True, default=True)
    memory: int = eqx.field(static=True, default=5)
    solver: LinearSolver = eqx.field(default_factory=tight_solver)
    adjoint_rtol: float | None = None
    adjoint_max_steps: int = eqx.field(static=True, default=5000)
    adjoint: optx.AbstractAdjoint | None = None
    throw: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        if self.mode not in ("arap", "aeap"):
            raise ValueError(f"mode must be 'arap' or 'aeap', got {self.mode!r}")
        check_optional_tolerance("LocalGlobal", "rtol", self.rtol)
        check_optional_tolerance("LocalGlobal", "adjoint_rtol", self.adjoint_rtol)
        check_integer("LocalGlobal", "max_steps", self.max_steps, 1)
        check_integer("LocalGlobal", "adjoint_max_steps", self.adjoint_max_steps, 1)
        check_integer("LocalGlobal", "memory", self.memory, 1)
        if self.mode == "aeap" and self.adjoint is not None:
            raise ValueError(
                "adjoint: LocalGlobal(mode='aeap') has no derivative to compute (its fixed "
                "points are not isolated: see jaxinterp._local_global), so it takes no adjoint"
            )

    def memory_model(self) -> MemoryModel:
        return MODELS[self.mode]

    def supports_float32(self) -> bool:
        # Neither mode meets the float32 bar (`float32_limit`, measured).
        return False

    def float32_limit(self) -> str:
        if any(not s.on_host for s in self.solvers()):
            return super().float32_limit()
        return AEAP_FLOAT32_LIMIT if self.mode == "aeap" else ARAP_FLOAT32_LIMIT

    def tolerances(self, dtype=float) -> tuple[float, float]:
        """`(rtol, adjoint_rtol)` for frames of `dtype`: the options, or where `None` their
        defaults, `max(1e-9, 8 eps)` and `max(1e-9, 4096 eps)` (1e-9 in float64; 9.5e-7 and
        4.9e-4 in float32)."""
        rtol = dtype_tolerance(self.rtol, dtype, float64=RTOL_FLOAT64, eps_multiple=RTOL_EPS)
        adjoint = dtype_tolerance(
            self.adjoint_rtol, dtype, float64=RTOL_FLOAT64, eps_multiple=ADJOINT_EPS
        )
        return rtol, adjoint

    def fixed_point_solver(self, dtype=float) -> optx.AbstractFixedPointSolver:
        """The outer iteration for frames of `dtype`: `Anderson` (accelerated) or plain
        `FixedPointIteration`, stopping at `tolerances(dtype)[0]`."""
        rtol = self.tolerances(dtype)[0]
        if not self.accelerate:
            return FixedPointIteration(rtol=rtol)
        objective = lambda X, args: local_global_energy(X, args.P, args.conn.F, self.mode)
        return Anderson(rtol=rtol, memory=self.memory, objective=objective)

    def _rhs(self, X: Array, args: _Args) -> Array:
        """The global step's right-hand side `b(T(X))`: the local step, then its divergence."""
        conn = args.conn
        T = local_step(soup_jacobians(X, args.P, conn.F), self.mode)
        return poisson_rhs(T, args.P, args.cot, conn.F, conn.n_vertices)

    def step(self, X: Array, args: _Args) -> Array:
        """One Local/Global iteration `G(X)`, gauge fixed: `Delta_cor Y = b(T(X))` with
        `pins[0]` (the translation gauge) and the padded vertices held at 0."""
        pin, held = args.conn.pins[0], pinned_with_held(args.conn.pins, 1)
        b = self._rhs(X, args)
        Y, _ = solve_pinned(args.L, held, b, x0=X - X[pin], solver=self.solver)
        return _gauge(Y, args)

    def initial(self, interp, t) -> tuple[Array, _Args, dict[str, Array]]:
        """The LSCM start (gauge fixed) and the iteration's fixed arguments."""
        conn = interp.conn
        P = interp.soup(t)
        cot = cotangents_of_faces(P, conn.F)  # 0 on padded faces
        L = edge_laplacian(cot, conn.face_edges, conn.edges, conn.n_vertices)
        X0, stats = lscm(L, conn, conn.pins, interp.V0[conn.pins], x0=interp.V0, solver=self.solver)
        X0 = normalize_area(X0, conn.F, jnp.sum(triangle_areas(P)))
        w = (
            jnp.zeros(conn.n_vertices, dtype=P.dtype)
            .at[conn.F.ravel()]
            .add(jnp.repeat(triangle_areas(P) / 3, 3))
        )
        real = real_vertices(conn.pins, conn.n_vertices)
        ref = jnp.where(real[:, None], X0 - jnp.sum(w[:, None] * X0, axis=0) / jnp.sum(w), 0.0)
        args = _Args(P=P, cot=cot, L=L, ref=ref, w=w, conn=conn, real=real)
        return ref, args, {"lscm_cg_steps": stats.steps}

    def _iterate(
        self, X0: Array, args: _Args, adjoint: optx.AbstractAdjoint
    ) -> tuple[Array, tuple[Array, Array]]:
        """The fixed-point iteration from `X0`: `(X, (steps, converged))`."""
        X, steps, converged = solve_fixed_point(
            self.step,
            X0,
            args,
            solver=self.fixed_point_solver(X0.dtype),
            max_steps=self.max_steps,
            adjoint=adjoint,
        )
        return X, (steps, converged)

    def residual(self, X: Array, args: _Args) -> Array:
        """`Delta_cor X - b(T(X))`, half the gradient of Eq. (19)."""
        return args.L.mv(X) - self._rhs(X, args)

    def adjoint_tolerance(self, X: Array, args: _Args) -> Array:
        """The relative residual the implicit derivative's CG stops at:
        `max(adjoint_rtol, 10 eps)`, `eps = ||r(X)|| / ||Delta_cor X||` the relative residual of
        the frame's own stationarity (`r` = `residual`, the pinned vertex left out): the
        derivative is that of a point only `eps`-stationary, and CG asked for less than about
        `eps` stagnates until `adjoint_max_steps`."""
        free = _free(args)
        r = jnp.linalg.norm(free * self.residual(X, args))
        scale = jnp.linalg.norm(free * args.L.mv(X))
        eps = r / jnp.where(scale > 0, scale, 1.0)
        adjoint_rtol = self.tolerances(X.dtype)[1]
        return jnp.maximum(adjoint_rtol, 10 * jnp.where(jnp.isfinite(eps), eps, 0.0))

    def _precondition(self, r: Array, args: _Args) -> Array:
        """`Delta_cor^-1 r` with the pinned vertex (and the padded ones) held at 0 (the global
        step's solve)."""
        return solve_pinned(args.L, pinned_with_held(args.conn.pins, 1), r, solver=self.solver)[0]

    def _solve(self, X0: Array, args: _Args) -> tuple[Array, tuple[Array, Array]]:
        if self.mode == "aeap":
            # Not differentiated: any derivative is refused (see `_refuse_derivatives`).
            solve = eqx.Partial(_iterate_implicit, self)
            return _refuse_derivatives(X0, args, solve=solve)
        if self.adjoint is not None:
            return self._iterate(X0, args, self.adjoint)
        problem = StationaryProblem(
            # Not differentiated: the implicit rule of `stationary_point` replaces it.
            solve=eqx.Partial(_iterate_implicit, self),
            residual=self.residual,
            gauge=_gauge,
            precondition=self._precondition,
            free=_free,
            null_space=_null_space,
            tolerance=self.adjoint_tolerance,
            rtol=self.tolerances(X0.dtype)[1],
            max_steps=self.adjoint_max_steps,
            throw=self.throw,
        )
        return stationary_point(jax.lax.stop_gradient(X0), args, problem=problem)

    def __call__(self, interp, t):
        X0, args, stats = self.initial(interp, t)
        X, (steps, converged) = self._solve(X0, args)
        rtol = self.tolerances(X.dtype)[0]
        if self.throw:
            X = error_if(
                X,
                ~converged,
                f"Local/Global {self.mode.upper()} did not converge within max_steps="
                f"{self.max_steps} (rtol={rtol:.3g}); raise max_steps, loosen rtol, or pass "
                "throw=False to read the status from the frame's stats",
            )
        energy = local_global_energy(X, args.P, args.conn.F, self.mode)
        initial_energy = local_global_energy(X0, args.P, args.conn.F, self.mode)
        if self.mode == "arap":
            X_ = jax.lax.stop_gradient(X)
            stats["adjoint_rtol"] = self.adjoint_tolerance(X_, jax.lax.stop_gradient(args))
        return X, {
            **stats,
            "iterations": steps,
            "energy": energy,
            "initial_energy": initial_energy,
            "converged": converged,
        }
