r"""ARAP interpolation of Alexa et al. 2000 / Baxter et al. 2008, the paper's baseline (Sec. 7.2).

Each face's Jacobian is split by the polar decomposition `J_f = R(theta_f) S_f` (in complex form
`R = a / |a|`, `S = R^T J` symmetric positive definite), and interpolated as

    J_f(t) = R(t theta_f) S_f(t),    S_f(t) = (1 - t) I + t S_f   (blend="sqrt", the classic form),

with the stretch blended by the interpolator's `blend` in general (`"log"`: `S^t`, `"linear"`:
`((1-t) I + t S^2)^(1/2)`, through `jaxinterp.blend_jacobians`, which for a symmetric `S` blends its
eigenvalues). The angles `theta_f` are made consistent between neighbouring faces (Baxter's
rotation fix): along a spanning tree of the faces, each angle is its parent's plus the principal
difference, so rotations beyond pi do not wrap. The frame is the area-weighted least-squares
(Poisson) realization `min sum_f A_f |grad x - J_f(t)|^2` on the source mesh, placed by the
interpolator's alignment rule.

For several poses (`jaxinterp.PoseBlend`): `pose_angles` and `blend_poses`, the same polar
blend with the weights `w` in place of `(1 - t, t)`.
"""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..blend._blend import Blend, blend_jacobians
from ..blend._pose_kernel import blend_pose_jacobians
from ..geometry._laplacian import (
    cotangents,
    edge_laplacian,
    poisson_rhs,
    poisson_solve,
    solve_pinned,
)
from ..solve._linear_solve import LinearSolver, default_solver
from ..solve._memory import MODELS, MemoryModel
from ._base import AbstractRealization
from ._padded import cotangents_of_faces, pinned_with_held


def _wrap(x: Array) -> Array:
    return x - 2 * jnp.pi * jnp.round(x / (2 * jnp.pi))


def consistent_angles(raw: Float[Array, " F"], parent: Int[Array, " F"]) -> Float[Array, " F"]:
    """Unwraps face angles along the face tree: `theta_f = theta_parent + wrap(raw_f - raw_parent)`.

    Computed by pointer jumping (prefix sums along the tree in `log2(depth)` vectorized steps).
    """
    n = raw.shape[0]
    raw_ext = jnp.concatenate([raw, jnp.zeros(1, dtype=raw.dtype)])
    anc = jnp.concatenate([parent, jnp.array([n], dtype=parent.dtype)])
    is_root = anc[:n] == n
    delta = jnp.where(is_root, raw, _wrap(raw - raw_ext[anc[:n]]))
    value = jnp.concatenate([delta, jnp.zeros(1, dtype=raw.dtype)])
    for _ in range(max(1, int(n).bit_length())):
        value = value + value[anc]
        anc = anc[anc]
    return value[:n]


def polar_blend(
    J: Float[Array, "F 2 2"], theta: Float[Array, " F"], t: Array, blend: Blend
) -> Float[Array, "F 2 2"]:
    """`R(t theta) blend(S, t)` with `J = R(theta) S` its polar decomposition."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    Rt_T = jnp.stack([jnp.stack([c, s], -1), jnp.stack([-s, c], -1)], -2)
    S = Rt_T @ J
    S = (S + jnp.swapaxes(S, -1, -2)) / 2
    ct, st = jnp.cos(t * theta), jnp.sin(t * theta)
    R = jnp.stack([jnp.stack([ct, -st], -1), jnp.stack([st, ct], -1)], -2)
    return R @ blend_jacobians(S, t, blend)


class Baxter(AbstractRealization):
    """Baxter et al. 2008's ARAP interpolation (see the module docstring).

    **Arguments:** `solver`, the linear solver of the Poisson solve (as for `jaxinterp.LSCM`).
    """

    names: ClassVar[tuple[str, ...]] = ("baxter",)
    pads: ClassVar[bool] = True

    solver: LinearSolver = eqx.field(default_factory=default_solver)

    def memory_model(self) -> MemoryModel:
        return MODELS["baxter"]

    def supports_float32(self) -> bool:
        # One direct solve, factored and solved in float64 on the host whatever the dtype.
        return self.solver.on_host

    def __call__(self, interp, t):
        conn = interp.conn
        J = interp.J
        raw = jnp.arctan2(J[:, 1, 0] - J[:, 0, 1], J[:, 0, 0] + J[:, 1, 1])
        theta = consistent_angles(raw, conn.face_parent)
        Jt = polar_blend(J, theta, t, interp.blend)
        P0 = interp.V0[conn.F]
        P0 = P0 - P0[:, :1]
        cot = cotangents_of_faces(P0, conn.F)  # 0 on padded faces
        L = edge_laplacian(cot, conn.face_edges, conn.edges, conn.n_vertices)
        b = poisson_rhs(Jt, P0, cot, conn.F, conn.n_vertices)
        # `L x = b` with `pins[0]` held at 0 (the translation gauge) and any padded vertex held.
        pinned = pinned_with_held(conn.pins, 1)
        x0 = interp.V0 - interp.V0[conn.pins[0]]
        X, stats = solve_pinned(L, pinned, b, x0=x0, solver=self.solver)
        return X, {"cg_steps": stats.steps, "converged": stats.converged}


def pose_angles(
    J: Float[Array, "P F 2 2"], Theta: Float[Array, " P"], parent: Int[Array, " F"]
) -> Float[Array, "P F"]:
    r"""Baxter's rotation fix for several poses: the angles `theta_if` `(P, F)` of `J_if`.

    Each pose's angles start from the pose blend's rule (`jaxinterp.blend._pose_kernel`),
    `Theta_i + wrap(arg a_if - Theta_i)`, `Theta_i` `(P,)` the poses' global angles, and are then
    unwrapped along the face tree (`consistent_angles`): the root face keeps the pose blend's
    angle, every other face its parent's plus the principal difference. `consistent_angles`
    reads the roots' angles and only principal differences elsewhere, so the pose blend's rule
    fixes the multiple of `2 pi` of each pose's field, and rotations beyond `pi` between faces
    do not wrap. The reference pose (`J = I`, `Theta = 0`) gets zero angles.
    """
    raw = jnp.arctan2(J[..., 1, 0] - J[..., 0, 1], J[..., 0, 0] + J[..., 1, 1])
    start = Theta[:, None] + _wrap(raw - Theta[:, None])
    return jax.vmap(consistent_angles, in_axes=(0, None))(start, parent)


def blend_poses(
    baxter: Baxter,
    conn,
    V0: Float[Array, "V 2"],
    J: Float[Array, "P F 2 2"],
    w: Float[Array, " P"],
    Theta: Float[Array, " P"],
    blend: Blend,
) -> tuple[Float[Array, "V 2"], dict[str, Array]]:
    r"""Baxter's method for several poses: `(X, stats)` of the weights `w` `(P,)`.

    `J` `(P, F, 2, 2)` are the poses' Jacobians relative to the reference `V0` (`J = I` for the
    reference), `J_i = R(theta_i) S_i` per face with the angles of `pose_angles`. The blended
    Jacobian is `J_w = R(sum_i w_i theta_i) S_w`, `S_w` the stretch blend of
    `jaxinterp.blend._pose_kernel.blend_pose_jacobians` (`"sqrt"`: `sum_i w_i S_i`, Baxter's
    linear blend; `"log"`: `exp(sum_i w_i log S_i)`; `"linear"`: `(sum_i w_i S_i^2)^(1/2)`),
    which with two poses and `w = (1 - t, t)` is `polar_blend`'s `R(t theta) blend(S, t)`. `X`
    is the Poisson realization on `V0`, as in `Baxter.__call__`, before the rigid motion.
    """
    theta = pose_angles(J, Theta, conn.face_parent)
    Jw = blend_pose_jacobians(J, w, theta, blend)
    P0 = V0[conn.F]
    P0 = P0 - P0[:, :1]
    cot = cotangents(P0)
    L = edge_laplacian(cot, conn.face_edges, conn.edges, conn.n_vertices)
    b = poisson_rhs(Jw, P0, cot, conn.F, conn.n_vertices)
    X, stats = poisson_solve(L, b, conn.pins[0], V0, baxter.solver)
    return X, {"cg_steps": stats.steps, "converged": stats.converged}
