r"""Pose-space inverse kinematics: the pose weights whose frame puts handles on their targets.

In the manner of MeshIK (Sumner et al. 2005), but through the bounded-distortion pose blend of
`jaxinterp.PoseBlend`: given handle vertices `h` and their targets `y`, find the weights `w`
(`sum_i w_i = 1`) and a rigid motion `(alpha, tau)` minimizing

    E(w, alpha, tau) = 1/2 sum_k |R(alpha) (X_w[h_k] - c_w) + c_w + tau - y_k|^2
                       + 1/2 lambda |w - w_reg|^2,

`X_w` the realized frame of `w` and `c_w` its centroid (`sum_i w_i c(P_i)`), by Gauss-Newton or
Levenberg-Marquardt (`optimistix.least_squares`). The unknowns are `u = w_1.., w_n` (all but
the first weight, `w_0 = 1 - sum u`), `alpha` and `tau`; the weights are free (not held in the
simplex: log blending is defined for every `w`, and `lambda > 0` keeps them near `w_reg`).

The Jacobian of the residual is taken in forward mode through the frame, whose realizations
differentiate their solves implicitly (LSCM's linear solve, Local/Global's stationary point), so
no solver iteration is unrolled, and on the realization's own linear solver (`jaxinterp.Cholesky`
on the CPU by default). The residual carries its own derivative rule: its value and Jacobian
matrix are computed together and a tangent is that matrix times it. optimistix fills its initial
state with zeros, the Jacobian operator included, and applies that placeholder once; a plain
linearization of the frame would keep the frame's matrices and intermediates in that operator,
and with them zeroed Local/Global's implicit derivative hands the host solve an all-zero matrix
and a non-finite right-hand side, which the solve reports as a failure. A zeroed Jacobian matrix
only gives a zero product. The outcome is reported by the result's status and handle errors; a
frame that fails at a trial step raises as it does outside `pose_ik` (pass the realization with
`throw=False` to keep going).

The frame's own rigid motion (the `Centroid` rule generalized) comes first; `(alpha, tau)` is
the extra one the user's drag asks for (`rigid=False` drops it).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float, Int

from ..realize._align import _rotate, area_centroid
from ._pose_blend import PoseBlend, _frames

SOLVERS = ("gauss-newton", "levenberg-marquardt")


class PoseIK(eqx.Module):
    """The result of `pose_ik`.

    **Fields:** `weights` `(P,)`; `rotation` (radians) and `translation` `(2,)` of the extra
    rigid motion; `vertices` `(V, 2)`, the frame with it applied; `handle_error` `(H,)`, the
    distance of each handle to its target; `steps` (solver steps); `result`, the
    `optimistix.RESULTS` of the solve (`optimistix.RESULTS.successful` when it converged).
    """

    weights: Float[Array, " P"]
    rotation: Float[Array, ""]
    translation: Float[Array, " 2"]
    vertices: Float[Array, "V 2"]
    handle_error: Float[Array, " H"]
    steps: Array
    result: optx.RESULTS


def _weights_of(u: Array) -> Array:
    return jnp.concatenate([1 - jnp.sum(u, keepdims=True), u])


def _placed(pb: PoseBlend, y: dict, w: Array, rigid: bool) -> Array:
    X = _frames(pb, w).vertices
    if not rigid:
        return X
    c = area_centroid(X, pb.conn.F)
    return _rotate(X - c, y["alpha"]) + c + y["tau"]


def _raw_residual(y: dict, args) -> Array:
    pb, handles, targets, lam, w_reg, rigid = args
    w = _weights_of(y["u"])
    r = (_placed(pb, y, w, rigid)[handles] - targets).reshape(-1)
    return jnp.concatenate([r, jnp.sqrt(lam) * (w - w_reg)])


def _with_jacobian(y: dict, args) -> tuple[Array, dict]:
    """The residual and its Jacobian (a pytree like `y`), in forward mode through the frame."""
    J, r = jax.jacfwd(lambda y: (lambda r: (r, r))(_raw_residual(y, args)), has_aux=True)(y)
    return r, J


@eqx.filter_custom_jvp
def _residual(y: dict, args) -> Array:
    """The residual; its derivative rule computes the value with the Jacobian matrix and
    multiplies the tangent by that matrix (module docstring)."""
    return _raw_residual(y, args)


@_residual.def_jvp
def _residual_jvp(primals, tangents):
    y, args = primals
    dy = tangents[0]
    r, J = _with_jacobian(y, args)
    if dy is None:
        return r, None
    terms = jax.tree.map(
        lambda Jk, dk: Jk.reshape(r.shape[0], -1) @ dk.reshape(-1) if dk is not None else 0.0,
        J,
        dy,
        is_leaf=lambda x: x is None,
    )
    return r, sum(jax.tree.leaves(terms), jnp.zeros_like(r))


@eqx.filter_jit
def _solve(pb, y0, handles, targets, lam, w_reg, solver, max_steps: int, rigid: bool):
    args = (pb, handles, targets, lam, w_reg, rigid)
    sol: optx.Solution = optx.least_squares(
        _residual, solver, y0, args, max_steps=max_steps, throw=False, options={"jac": "fwd"}
    )
    y = sol.value
    w = _weights_of(y["u"])
    X = _placed(pb, y, w, rigid)
    err = jnp.linalg.norm(X[handles] - targets, axis=-1)
    return PoseIK(w, y["alpha"], y["tau"], X, err, sol.stats["num_steps"], sol.result)


def pose_ik(
    blend: PoseBlend,
    handles: Int[ArrayLike, " H"],
    targets: Float[ArrayLike, "H 2"],
    *,
    w0: Float[ArrayLike, " P"] | None = None,
    regularization: float = 0.0,
    w_reg: Float[ArrayLike, " P"] | None = None,
    rigid: bool = True,
    solver: str | optx.AbstractLeastSquaresSolver = "levenberg-marquardt",
    rtol: float = 1e-10,
    atol: float = 1e-12,
    max_steps: int = 100,
) -> PoseIK:
    r"""The weights (and extra rigid motion) whose frame of `blend` puts `handles` on `targets`.

    See the module docstring for the objective.

    **Arguments:**

    - `blend`: a `jaxinterp.PoseBlend` (its blend and realization give the frames).
    - `handles`: `(H,)` vertex indices; `targets`: `(H, 2)` their target positions.
    - `w0`: the starting weights `(P,)` (default: all on the reference pose).
    - `regularization`: `lambda >= 0`, the weight of `|w - w_reg|^2`; `w_reg` defaults to `w0`.
    - `rigid`: also solve for a rotation and translation of the frame (default True).
    - `solver`: `"gauss-newton"`, `"levenberg-marquardt"` (default) or an optimistix
      least-squares solver; `rtol`, `atol`, `max_steps`: its options. Gauss-Newton takes
      the full step: start it near the answer, or use `regularization > 0`.

    **Returns:** a `PoseIK`. A solve that does not converge within `max_steps` is reported in
    its `result` (not raised); the `handle_error` says how near the handles came.

    **Raises:** `ValueError` for handles out of range or repeated, targets of the wrong shape
    or not finite, weights of the wrong shape or not summing to 1, a negative regularization
    or an unknown solver.
    """
    n, nv = blend.n_poses, blend.conn.n_vertices
    h = np.asarray(handles)
    if h.ndim != 1 or h.size == 0 or not np.issubdtype(h.dtype, np.integer):
        raise ValueError(f"handles must be a non-empty 1-D array of vertex indices, got {h!r}")
    bad = np.flatnonzero((h < 0) | (h >= nv))
    if bad.size:
        raise ValueError(f"handles {h[bad][:5].tolist()} are outside [0, {nv})")
    if np.unique(h).size != h.size:
        raise ValueError("handles must not repeat a vertex")
    y = np.asarray(targets, dtype=float)
    if y.shape != (h.size, 2) or not np.all(np.isfinite(y)):
        raise ValueError(f"targets must be finite, of shape ({h.size}, 2); got {y.shape}")
    w0 = np.eye(n)[blend.reference] if w0 is None else np.asarray(w0, dtype=float)
    w_reg = w0 if w_reg is None else np.asarray(w_reg, dtype=float)
    for name, w in (("w0", w0), ("w_reg", w_reg)):
        if w.shape != (n,) or not np.all(np.isfinite(w)) or abs(w.sum() - 1) > 1e-9:
            raise ValueError(f"{name} must be {n} finite weights summing to 1, got {w.tolist()}")
    if not regularization >= 0:
        raise ValueError(f"regularization must be >= 0, got {regularization!r}")
    if isinstance(solver, str):
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS} or an optimistix solver")
        cls = optx.GaussNewton if solver == "gauss-newton" else optx.LevenbergMarquardt
        solver = cls(rtol=rtol, atol=atol)
    zero = jnp.zeros((), dtype=float)
    y0 = {"u": jnp.asarray(w0[1:]), "alpha": zero, "tau": jnp.zeros(2)}
    return _solve(
        blend,
        y0,
        jnp.asarray(h),
        jnp.asarray(y),
        jnp.asarray(float(regularization)),
        jnp.asarray(w_reg),
        solver,
        int(max_steps),
        bool(rigid),
    )


__all__ = ["SOLVERS", "PoseIK", "pose_ik"]
