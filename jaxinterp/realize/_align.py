r"""The global similarity of a frame: area normalization (Sec. 6.1.2), rigid motion (Alg. 4 l. 12).

A realization fixes a frame only up to a rigid motion (LSCM, BFF and CETM also up to scale). The
default rule, `Centroid()`, makes t = 0 and t = 1 land exactly on the source and the target:

- translation: the frame's area-weighted centroid `c(X) = sum_f A_f(X) g_f(X) / sum_f A_f(X)`
  (`g_f` the face's centroid) moves linearly, `c(X_t) = (1 - t) c(V0) + t c(V1)`;
- rotation: with `phi(X) = arg sum_i w_i conj(V0_i - c(V0)) (X_i - c(X))` the best-fit
  (weighted Procrustes) rotation angle of `X` relative to the source, `w_i` the source's lumped
  vertex areas, the frame is turned so that `phi(X_t) = t theta`, `theta = phi(V1)` in (-pi, pi].

`Anchors(vertex, edge)` is the alternative of Chen et al. 2013: one vertex moves linearly from its
source to its target position and one edge's direction turns by `t` times its total (principal)
angle. Both rules are part of the differentiable computation.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..geometry._scale import power_of_two_scale
from ..geometry._soup import triangle_areas


def _rotate(X: Array, angle: Array) -> Array:
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * X[:, 0] - s * X[:, 1], s * X[:, 0] + c * X[:, 1]], axis=1)


def _centroid_and_area(X: Float[Array, "V 2"], F: Int[Array, "F 3"]) -> tuple[Array, Array, Array]:
    """`(c(X), A(X / s), s)`, in one pass: the area-weighted centroid, the total signed area of
    `X / s`, and `s`, a power of two (`power_of_two_scale`).

    Computed on `X / s` and the centroid scaled back: exact, and free of overflow for any finite
    `X` (the weighted sum is of degree 3 in the coordinates). Written on coordinate arrays, with
    the per-face terms kept apart from the sums (an optimization barrier), because XLA's CPU code
    for gathers fused into reductions is slow, most of all under `vmap` (docs/performance.md).
    """
    s = power_of_two_scale(X).reshape(())
    x, y = X[:, 0][F] / s, X[:, 1][F] / s
    ux, uy, vx, vy = x[:, 1] - x[:, 0], y[:, 1] - y[:, 0], x[:, 2] - x[:, 0], y[:, 2] - y[:, 0]
    A, gx, gy = jax.lax.optimization_barrier((0.5 * (ux * vy - uy * vx), x.sum(1), y.sum(1)))
    total = jnp.sum(A)
    c = jnp.stack([jnp.sum(A * gx), jnp.sum(A * gy)]) / (3 * total)
    return s * c, total, s


def area_centroid(X: Float[Array, "V 2"], F: Int[Array, "F 3"]) -> Float[Array, " 2"]:
    """The area-weighted centroid of the mesh `(X, F)` (its faces' signed areas as weights)."""
    return _centroid_and_area(X, F)[0]


def lumped_areas(X: Float[Array, "V 2"], F: Int[Array, "F 3"]) -> Float[Array, " V"]:
    """A third of the area of every face incident to each vertex (the lumped mass)."""
    A = triangle_areas(X[F]) / 3
    return jnp.zeros(X.shape[0], dtype=X.dtype).at[F.ravel()].add(jnp.repeat(A, 3))


def rotation_angle(
    X: Float[Array, "V 2"], V0: Float[Array, "V 2"], F: Int[Array, "F 3"], w: Float[Array, " V"]
) -> Float[Array, ""]:
    r"""`phi(X)`: the angle of the weighted best-fit rotation of `X` relative to `V0`.

    `phi = arg sum_i w_i conj(P_i) Q_i` with `P = V0 - c(V0)`, `Q = X - c(X)`. The sum is of
    degree 4 in the coordinates (the weights are areas), so `P`, `Q` and `w` are first divided by
    powers of two (`power_of_two_scale`): the angle is unchanged (exactly), and no product
    overflows or underflows for any finite input.
    """
    return _centred_angle(X - area_centroid(X, F), V0 - area_centroid(V0, F), w)


def _centred_angle(
    Q: Float[Array, "V 2"], P: Float[Array, "V 2"], w: Float[Array, " V"]
) -> Float[Array, ""]:
    """`arg sum_i w_i conj(P_i) Q_i` of the centred shapes `Q` (the frame) and `P` (the
    source): `rotation_angle` once the centroids are taken off."""
    P, Q, w = P / power_of_two_scale(P), Q / power_of_two_scale(Q), w / power_of_two_scale(w)
    re = jnp.sum(w * (P[:, 0] * Q[:, 0] + P[:, 1] * Q[:, 1]))
    im = jnp.sum(w * (P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]))
    return jnp.arctan2(im, re)


class AbstractAlignment(eqx.Module):
    """A rule placing a frame's shape rigidly between the source and the target."""

    def __call__(
        self,
        X: Float[Array, "V 2"],
        V0: Float[Array, "V 2"],
        V1: Float[Array, "V 2"],
        F: Int[Array, "F 3"],
        t: Float[Array, ""],
    ) -> Float[Array, "V 2"]:
        raise NotImplementedError


class Centroid(AbstractAlignment):
    """The default rule: centroid moves linearly, best-fit rotation turns by `t theta`."""

    def __call__(self, X, V0, V1, F, t):
        w = lumped_areas(V0, F)
        c0, c1, c = area_centroid(V0, F), area_centroid(V1, F), area_centroid(X, F)
        theta = _centred_angle(V1 - c1, V0 - c0, w)
        phi = _centred_angle(X - c, V0 - c0, w)
        return _rotate(X - c, t * theta - phi) + ((1 - t) * c0 + t * c1)


def _plain_index(i):
    """A NumPy integer as a Python `int` (a static field must be hashable and not an array)."""
    return int(i) if isinstance(i, np.integer) else i


def _plain_edge(edge):
    return tuple(_plain_index(i) for i in edge) if isinstance(edge, tuple | list) else edge


class Anchors(AbstractAlignment):
    """Chen et al. 2013's rule: `vertex` moves linearly; the direction of `edge = (i, j)` turns by
    `t` times its total angle from source to target (the principal value, in (-pi, pi])."""

    vertex: int = eqx.field(static=True, converter=_plain_index)
    edge: tuple[int, int] = eqx.field(static=True, converter=_plain_edge)

    def __check_init__(self):
        ok = lambda i: isinstance(i, int | np.integer) and not isinstance(i, bool)
        edge = self.edge
        if not ok(self.vertex) or not (
            isinstance(edge, tuple | list) and len(edge) == 2 and all(ok(i) for i in edge)
        ):
            raise ValueError(
                f"Anchors needs an integer vertex index and an edge of two integer vertex"
                f" indices, got vertex={self.vertex!r}, edge={edge!r}"
            )

    def __call__(self, X, V0, V1, F, t):
        i, j = self.edge
        direction = lambda Y: jnp.arctan2(Y[j, 1] - Y[i, 1], Y[j, 0] - Y[i, 0])
        a0 = direction(V0)
        d = direction(V1) - a0
        turn = jnp.arctan2(jnp.sin(d), jnp.cos(d))
        angle = a0 + t * turn - direction(X)
        p = (1 - t) * V0[self.vertex] + t * V1[self.vertex]
        return _rotate(X - X[self.vertex], angle) + p


def normalize_area(
    X: Float[Array, "V 2"], F: Int[Array, "F 3"], area: Float[Array, ""]
) -> Float[Array, "V 2"]:
    r"""`c + sigma (X - c)`: `X` scaled about its centroid `c = c(X)` to the total signed area
    `area` (Sec. 6.1.2), `sigma = sqrt(area / A(X))`.

    When the centroid lies far from the origin compared with the scaled shape,
    `|c| > 2^16 max |sigma (X - c)|` (a shape shrunk by many orders of magnitude, e.g. a target
    far smaller than its source, would lose more than 16 bits against `c`, and at last vanish
    in rounding), the centroid is moved to the origin instead: `sigma (X - c)`. A realization's
    translation is free (the alignment rule places the frame), and every ordinary frame keeps
    `c + sigma (X - c)` bit for bit.
    """
    c, area_X, s = _centroid_and_area(X, F)
    scale = jnp.sqrt(area / area_X) / s
    shape = scale * (X - c)
    keep = jax.lax.stop_gradient(jnp.max(jnp.abs(c)) <= 2.0**16 * jnp.max(jnp.abs(shape)))
    return jnp.where(keep, c + shape, shape)
