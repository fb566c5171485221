r"""Injective descent: a distortion energy of the singular values of a piecewise-linear map, and
projected Newton with a flip-preventing line search (NumPy/SciPy, off the differentiable path).

The energy `E(X) = sum_f A_f sum_i D(s_{f,i})` mixes ARAP (Liu et al. 2008) and the symmetric
Dirichlet energy (Smith & Schaefer 2015); its Hessian is projected per face onto the positive
semi-definite matrices by the analytic eigensystem of the 2x2 Jacobian (Smith, De Goes & Kim
2019). `descend` runs projected Newton from a flip-free map and keeps every iterate flip-free:
each step is cut to `STEP_FRACTION` of `max_step`, the largest step before some face collapses.

Two users: the injective fallback of `jaxinterp.flatten` (`_injective`) and the flip-free
continuation of `jaxinterp.deform.arap`.
"""

import dataclasses
from typing import Any, Protocol

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

__all__ = [
    "ARMIJO",
    "STEP_FRACTION",
    "Descent",
    "DistortionEnergy",
    "Energy",
    "descend",
    "max_step",
]


class Energy(Protocol):
    """What `descend` minimizes: `DistortionEnergy`, or an energy built on it (the boundary
    barrier of `jaxinterp.inputs._injective`). `value` returns the energy and a cache that
    `gradient` `(n, 2)` and `hessian` `(2n, 2n)` take."""

    F: np.ndarray
    n: int
    total_area: float
    arap: float
    sd: float

    def value(self, X: np.ndarray) -> tuple[float, Any]: ...

    def gradient(self, cache: Any) -> np.ndarray: ...

    def hessian(self, cache: Any, regularization: float = 0.0) -> scipy.sparse.csr_matrix: ...


def _reference_gradients(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The gradients `(F, 3, 2)` of the three barycentric (hat) functions of each rest triangle
    `P[f]` (counter-clockwise, `(F, 3, 2)`) and the areas `(F,)`: the Jacobian of a map sending
    corner `k` to `x_k` is `J = sum_k x_k g_k^T`."""
    opposite = np.roll(P, -2, axis=1) - np.roll(P, -1, axis=1)  # corner k: p_{k+2} - p_{k+1}
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    g = np.stack([-opposite[..., 1], opposite[..., 0]], axis=-1) / (2 * area[:, None, None])
    return g, area


def _rotations(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def _signed_svd(J: np.ndarray):
    """Closed-form signed SVD of 2x2 matrices `J = U diag(s1, s2) V^T`: `U`, `V` rotations,
    `s1 >= |s2|`, `s2 < 0` exactly where `det J < 0`. Returns `(s1, s2, U, V)`."""
    a, b, c, d = J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1]
    e, f, g, h = (a + d) / 2, (a - d) / 2, (c + b) / 2, (c - b) / 2
    q, r = np.hypot(e, h), np.hypot(f, g)
    a1, a2 = np.arctan2(g, f), np.arctan2(h, e)
    s1 = q + r
    with np.errstate(divide="ignore", invalid="ignore"):
        s2 = np.where(s1 > 0, (a * d - b * c) / s1, 0.0)  # det J / s1: no cancellation in q - r
    return s1, s2, _rotations((a2 + a1) / 2), _rotations((a1 - a2) / 2)


class DistortionEnergy:
    r"""`E(X) = sum_f A_f sum_{i=1,2} D(s_{f,i})`, the singular values `s` of the Jacobian of the
    map from the rest triangles `P` to `X`, with

        D(s) = arap (s - 1)^2 + sd (s^2 + s^-2 - 2)   (+inf where a face is flipped or collapsed):

    `arap = 1, sd = 0` is ARAP (Liu et al. 2008), `arap = 0, sd = 1` the symmetric Dirichlet
    energy (Smith & Schaefer 2015), shifted so that an isometry has `E = 0`; any `sd > 0` makes it
    a barrier (infinite where a face collapses). Degrees of freedom are interleaved: vertex `v`'s
    `x, y` are `2 v, 2 v + 1`. The Hessian is projected per face onto the positive semi-definite
    matrices by the analytic eigensystem of the four modes (two scalings, twist and flip; Smith,
    De Goes & Kim 2019): only the twist eigenvalue can be negative, and it is clamped to 0."""

    def __init__(self, P: np.ndarray, F: np.ndarray, n: int, arap: float, sd: float):
        self.F, self.n, self.arap, self.sd = F, n, float(arap), float(sd)
        self.g, self.area = _reference_gradients(P)
        self.total_area = float(self.area.sum())
        dof = (2 * F[:, :, None] + np.arange(2)).reshape(len(F), 6)  # (k, i) -> 2 F[f, k] + i
        rows = np.repeat(dof[:, :, None], 6, axis=2).ravel()
        cols = np.repeat(dof[:, None, :], 6, axis=1).ravel()
        # the sorted unique keys row * 2n + col are the CSR pattern of the Hessian
        key, self._slot = np.unique(rows.astype(np.int64) * (2 * n) + cols, return_inverse=True)
        self._indices = (key % (2 * n)).astype(np.int32)
        self._indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(key // (2 * n), minlength=2 * n))]
        )
        # the rest cotan stiffness kron(L_f, I_2), for the regularization
        Lf = self.area[:, None, None] * (self.g @ np.swapaxes(self.g, 1, 2))
        self._stiffness = (Lf[:, :, None, :, None] * np.eye(2)[None, None, :, None, :]).reshape(
            len(F), 6, 6
        )

    def _D(self, s):
        return self.arap * (s - 1) ** 2 + self.sd * (s * s + 1 / (s * s) - 2)

    def jacobians(self, X: np.ndarray) -> np.ndarray:
        return np.swapaxes(X[self.F], 1, 2) @ self.g

    def value(self, X: np.ndarray):
        """`(E, svd)`: the energy (`inf` if a face is flipped or collapsed) and the SVD cache."""
        svd = _signed_svd(self.jacobians(X))
        s1, s2 = svd[0], svd[1]
        if not np.all(s2 > 0):
            return np.inf, svd
        return float(np.sum(self.area * (self._D(s1) + self._D(s2)))), svd

    def gradient(self, svd) -> np.ndarray:
        s1, s2, U, V = svd
        a, b = self.arap, self.sd
        d1 = lambda s: 2 * a * (s - 1) + b * (2 * s - 2 / s**3)
        dJ = (U * np.stack([d1(s1), d1(s2)], 1)[:, None, :]) @ np.swapaxes(V, 1, 2)
        G = self.area[:, None, None] * (self.g @ np.swapaxes(dJ, 1, 2))  # (F, 3, 2)
        return np.stack(
            [np.bincount(self.F.ravel(), G[..., c].ravel(), minlength=self.n) for c in range(2)],
            axis=1,
        )

    def hessian(self, svd, regularization: float = 0.0) -> scipy.sparse.csr_matrix:
        """The projected Hessian `(2n, 2n)` (CSR) plus `regularization` times `kron(L, I_2)`."""
        s1, s2, U, V = svd
        a, b = self.arap, self.sd
        d2 = lambda s: 2 * a + b * (2 + 6 / s**4)
        twist = (2 * a * (s1 + s2 - 2) + 2 * b * (s1 + s2) - 2 * b * (s1**-3 + s2**-3)) / (s1 + s2)
        flip = 2 * a + 2 * b + 2 * b * (s1 * s1 + s1 * s2 + s2 * s2) / (s1 * s2) ** 3
        lam = np.stack([d2(s1), d2(s2), np.maximum(twist, 0.0), flip], axis=1)
        # the modes q_m = U M_m V^T applied to each g_k: with u_i, v_i the columns of U, V and
        # a_ik = v_i . g_k, q_1 g_k = a_1k u_1, q_2 g_k = a_2k u_2, and the twist and flip
        # (a_1k u_2 -+ a_2k u_1) / sqrt(2)
        a1 = self.g @ V[:, :, :1]  # (F, 3, 1)
        a2 = self.g @ V[:, :, 1:]
        u1, u2 = U[:, None, :, 0], U[:, None, :, 1]  # (F, 1, 2)
        r = np.sqrt(0.5)
        v = np.stack(
            [a1 * u1, a2 * u2, r * (a1 * u2 - a2 * u1), r * (a1 * u2 + a2 * u1)], axis=1
        ).reshape(len(self.F), 4, 6)  # v[f, m, (k, i)] = (q_m g_k)_i
        H = np.swapaxes(v * (lam * self.area[:, None])[:, :, None], 1, 2) @ v
        if regularization:
            H = H + regularization * self._stiffness
        data = np.bincount(self._slot, H.ravel(), minlength=len(self._indices))
        shape = (2 * self.n, 2 * self.n)
        return scipy.sparse.csr_matrix((data, self._indices, self._indptr), shape=shape)


def max_step(X: np.ndarray, D: np.ndarray, F: np.ndarray) -> tuple[float, int]:
    """The largest `t > 0` such that every face of `X + tau D` keeps a positive signed area for
    `tau` in `[0, t)` (`inf` when no face collapses along the ray), and the face that collapses
    first (`-1` for none): the smallest positive root of each face's area, a quadratic in `t`."""
    e1, e2 = X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]
    f1, f2 = D[F[:, 1]] - D[F[:, 0]], D[F[:, 2]] - D[F[:, 0]]
    cross = lambda u, v: u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    c = cross(e1, e2)  # twice the area, > 0
    b = cross(e1, f2) + cross(f1, e2)
    a = cross(f1, f2)
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.abs(a) <= 1e-14 * (np.abs(b) + np.abs(c))
        t_linear = np.where(b < 0, -c / b, np.inf)
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (b + np.where(b >= 0, sq, -sq))  # the stable pair of roots q / a, c / q
        r1, r2 = q / a, c / q
        r1 = np.where((disc >= 0) & (r1 > 0), r1, np.inf)
        r2 = np.where((disc >= 0) & (r2 > 0), r2, np.inf)
        t = np.where(linear, t_linear, np.minimum(r1, r2))
    t = np.where(np.isnan(t), np.inf, t)
    face = int(np.argmin(t))
    if not np.isfinite(t[face]):
        return np.inf, -1
    return float(t[face]), face


#: The flip-preventing line search's fraction of the largest feasible step (Smith & Schaefer 2015).
STEP_FRACTION = 0.8
#: The Armijo constant of the backtracking line search.
ARMIJO = 1e-4


def _factorize(H: scipy.sparse.csc_matrix):
    try:
        return scipy.sparse.linalg.splu(
            H, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
        )
    except RuntimeError:  # exactly singular without pivoting: let SuperLU pivot
        return scipy.sparse.linalg.splu(H)


@dataclasses.dataclass
class Descent:
    """The state after `descend`: the last iterate and the Newton system factored there."""

    X: np.ndarray
    energy: float
    svd: tuple
    lu: scipy.sparse.linalg.SuperLU  # the factor of H_ff at X
    H_fh: scipy.sparse.csc_matrix  # the free-fixed block of the Hessian at X
    iterations: int
    converged: bool


def descend(
    energy: Energy,
    X: np.ndarray,
    free: np.ndarray,
    fixed: np.ndarray,
    *,
    max_iter: int,
    rtol: float,
    feasible=None,
    regularization: float = 1e-8,
) -> Descent:
    """Projected Newton on `energy` over the degrees of freedom `free` (the `fixed` ones stay),
    from the flip-free `X`, with the flip-preventing line search: each step is at most
    `STEP_FRACTION` of the largest step before a face collapses, then halved until the energy
    decreases enough (Armijo) and `feasible(X)` holds. Every iterate is flip-free. Stops when the
    Newton decrement `g^T H^{-1} g` is at most `rtol * E` (plus a round-off floor), when the line
    search stalls, or after `max_iter` steps; the returned factor is at the returned `X`."""
    E, svd = energy.value(X)
    floor = 1e-14 * energy.total_area
    it = 0
    while True:
        grad = energy.gradient(svd).ravel()
        H = energy.hessian(svd, regularization * (energy.arap + energy.sd))
        H_f = H[free]
        lu = _factorize(H_f[:, free].tocsc())
        H_fh = H_f[:, fixed].tocsc()
        d = np.zeros(grad.shape)
        d[free] = -lu.solve(grad[free])
        slope = float(grad @ d)
        if not np.isfinite(slope) or -slope <= rtol * E + floor:
            return Descent(X, E, svd, lu, H_fh, it, True)
        if it >= max_iter:
            return Descent(X, E, svd, lu, H_fh, it, False)
        D = d.reshape(X.shape)
        alpha = min(1.0, STEP_FRACTION * max_step(X, D, energy.F)[0])
        while alpha > 1e-12:
            Y = X + alpha * D
            E_Y, svd_Y = energy.value(Y)
            if E_Y <= E + ARMIJO * alpha * slope and (feasible is None or feasible(Y)):
                break
            alpha *= 0.5
        else:  # the line search stalled: no decrease along the Newton direction
            return Descent(X, E, svd, lu, H_fh, it, True)
        X, E, svd = Y, E_Y, svd_Y
        it += 1
