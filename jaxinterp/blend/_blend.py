r"""Per-face Jacobians and the blending kernels of Alg. 1, 2 and 3.

Every 2x2 map is handled in its complex form. A real linear map `J` of the plane acts on
`z = x + i y` as

    J z = a z + b conj(z),   a = ((J00 + J11) + i (J10 - J01)) / 2,
                             b = ((J00 - J11) + i (J10 + J01)) / 2,

so that its singular values are `s1 = |a| + |b|`, `s2 = |a| - |b|` (`det J = |a|^2 - |b|^2 > 0`),
and for a spectral function `f` acting on the singular values (`J(t) = U f(Sigma) V^T`, Eq. 12-14)

    f(J) z = a/|a| (f(s1) + f(s2))/2 z + b (f(s1) - f(s2))/(s1 - s2) conj(z).

The divided difference `(f(s1) - f(s2)) / (s1 - s2)` has the limit `f'(s)` when the two singular
values meet (identity, rotations, similarities, conformal maps). Each blend evaluates it in a form
without cancellation, and with a series branch behind a double `where` at `|b| -> 0`, so that values
and gradients are finite and accurate everywhere `det J > 0`. No batched SVD is used: its
gradient divides by `s1^2 - s2^2`, so it is NaN at equal singular values.

A symmetric positive-definite 2x2 metric `g` is handled in the same way through its eigenvalues
`mu +- delta`, `mu = tr(g)/2`, `delta = |((g00 - g11) + 2 i g01) / 2|`.
"""

from typing import Any, Literal, TypeAlias

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ..geometry._intrinsic import safe_sqrt
from ..geometry._scale import power_of_two_scale, power_of_two_scale_host

Blend: TypeAlias = Literal["log", "linear", "sqrt"]
BLENDS: tuple[str, ...] = ("log", "linear", "sqrt")

# Below this squared ratio |b|^2/|a|^2 (or delta^2/mu^2) the series branches are used. Their
# truncation error is below x^6 ~ 1e-18; above it the closed forms have no cancellation.
_SERIES_X2 = 1e-6


def check_blend(blend: str) -> Blend:
    """Returns `blend` if it names a blending, else raises `ValueError`."""
    if blend not in BLENDS:
        raise ValueError(f"blend must be one of {BLENDS}, got {blend!r}")
    return blend  # type: ignore[return-value]


def _binomial(t: Array, k: int) -> Array:
    """The generalized binomial coefficient `C(t, k) = t (t-1) ... (t-k+1) / k!`."""
    out = jnp.ones_like(t)
    for j in range(k):
        out = out * (t - j) / (j + 1)
    return out


def _power_blend(m: Array, x2: Array, t: Array) -> tuple[Array, Array]:
    r"""Mean and divided difference of `s -> s**t` at `s = m (1 +- x)`, `x = sqrt(x2) < 1`.

    Returns `p = (s1^t + s2^t)/2` and `g = (s1^t - s2^t)/(s1 - s2)`. Using `s1/s2 = exp(2 atanh x)`,

        g = s2^t expm1(2 t atanh x) / (2 m x),

    free of cancellation; for `x -> 0` the series `g = m^(t-1) sum_k C(t, 2k+1) x^(2k)`.
    """
    small = x2 < _SERIES_X2
    x = safe_sqrt(jnp.where(small, 0.25, x2))  # the closed-form branch never sees x = 0
    mt = m**t
    log_ratio = 2 * jnp.arctanh(x)  # log(s1 / s2)
    s2t = mt * jnp.exp(t * jnp.log1p(-x))
    g_exact = s2t * _expm1_over(t * log_ratio, log_ratio) / (2 * m * x)
    g_series = mt / m * (t + _binomial(t, 3) * x2 + _binomial(t, 5) * x2**2)
    g = jnp.where(small, g_series, g_exact)
    # p is even in x; the safe sqrt gives it the right (zero) derivative in |b| at x = 0.
    xs = safe_sqrt(x2)
    p = 0.5 * mt * (jnp.exp(t * jnp.log1p(xs)) + jnp.exp(t * jnp.log1p(-xs)))
    return p, g


def _expm1_over(y: Array, y_scale: Array) -> Array:
    """`expm1(y)` for `y = t * y_scale`, accurate (with its gradient) also when `t -> 0`."""
    small = jnp.abs(y) < 1e-3
    y_safe = jnp.where(small, 1.0, y)
    exprel = jnp.where(
        small, 1 + y / 2 + y**2 / 6 + y**3 / 24 + y**4 / 120, jnp.expm1(y_safe) / y_safe
    )
    return exprel * y


def _jacobian_spectral(m: Array, d2: Array, t: Array, blend: Blend) -> tuple[Array, Array]:
    """Mean `(f(s1)+f(s2))/2` and divided difference of the singular-value map of Eq. (12)-(14).

    `s1, s2 = m +- d`, `d = sqrt(d2)`.
    """
    if blend == "log":  # Eq. (12): f(s) = s^t
        return _power_blend(m, d2 / m**2, t)
    if blend == "sqrt":  # Eq. (14): f(s) = (1 - t) + t s, exactly affine
        return (1 - t) + t * m, jnp.broadcast_to(t, m.shape)
    # Eq. (13): f(s) = sqrt((1 - t) + t s^2); f1 - f2 = t (s1^2 - s2^2) / (f1 + f2).
    d = safe_sqrt(d2)
    f1 = jnp.sqrt((1 - t) + t * (m + d) ** 2)
    f2 = jnp.sqrt((1 - t) + t * (m - d) ** 2)
    return (f1 + f2) / 2, 2 * t * m / (f1 + f2)


def _metric_spectral(mu: Array, delta2: Array, t: Array, blend: Blend) -> tuple[Array, Array]:
    """Mean and divided difference of the eigenvalue map of Alg. 1 at `lambda = mu +- delta`."""
    if blend == "log":  # lambda^t
        return _power_blend(mu, delta2 / mu**2, t)
    if blend == "linear":  # (1 - t) + t lambda, exactly affine
        return (1 - t) + t * mu, jnp.broadcast_to(t, mu.shape)
    # ((1 - t) + t sqrt(lambda))^2; with r_i = sqrt(lambda_i):
    # h1 - h2 = t (r1 - r2) (2 (1 - t) + t (r1 + r2)), r1 - r2 = (lambda1 - lambda2) / (r1 + r2).
    delta = safe_sqrt(delta2)
    r1 = jnp.sqrt(mu + delta)
    r2 = jnp.sqrt(mu - delta)
    h1 = ((1 - t) + t * r1) ** 2
    h2 = ((1 - t) + t * r2) ** 2
    return (h1 + h2) / 2, t * (2 * (1 - t) + t * (r1 + r2)) / (r1 + r2)


def _as_time(t: ArrayLike, like: Array) -> Array:
    """`t` as an array of the dtype of `like` (so that a float32 `t` meets float64 data)."""
    dtype = like.dtype if jnp.issubdtype(like.dtype, jnp.floating) else jnp.result_type(float)
    return jnp.asarray(t).astype(dtype)


def blend_jacobians(
    J: Float[ArrayLike, "*F 2 2"], t: Float[ArrayLike, ""], blend: Blend = "log"
) -> Float[Array, "*F 2 2"]:
    r"""Blends Jacobians from the identity (t = 0) to `J` (t = 1), Alg. 2.

    With the singular value decomposition `J = U Sigma V^T`:

    - `"log"`, Eq. (12): `J(t) = U Sigma^t V^T`, so the metric is `g^t` (Eq. 3);
    - `"linear"`, Eq. (13): `J(t) = U ((1-t) I + t Sigma^2)^(1/2) V^T`, the metric of Eq. (2);
    - `"sqrt"`, Eq. (14): `J(t) = U ((1-t) I + t Sigma) V^T`, the metric of Eq. (4).

    The decomposition is closed form (see the module docstring): finite gradients with respect to
    `J` and `t` wherever `det J > 0`, including equal singular values. `t` outside [0, 1]
    extrapolates; "linear" and "sqrt" stay valid only while their blended singular values are
    positive.

    **Arguments:**

    - `J`: Jacobians, shape `(..., 2, 2)`, each with positive determinant (not checked here).
    - `t`: the scalar time.
    - `blend`: `"log"`, `"linear"` or `"sqrt"`.

    **Returns:** the blended Jacobians, shape `(..., 2, 2)`.
    """
    blend = check_blend(blend)
    J = jnp.asarray(J)
    t = _as_time(t, J)
    a_re = (J[..., 0, 0] + J[..., 1, 1]) / 2
    a_im = (J[..., 1, 0] - J[..., 0, 1]) / 2
    b_re = (J[..., 0, 0] - J[..., 1, 1]) / 2
    b_im = (J[..., 1, 0] + J[..., 0, 1]) / 2
    a2 = a_re**2 + a_im**2
    m = jnp.sqrt(a2)  # |a| > |b| >= 0 wherever det J > 0
    p, g = _jacobian_spectral(m, b_re**2 + b_im**2, t, blend)
    at_re, at_im = p * a_re / m, p * a_im / m
    bt_re, bt_im = g * b_re, g * b_im
    return jnp.stack(
        [
            jnp.stack([at_re + bt_re, bt_im - at_im], axis=-1),
            jnp.stack([at_im + bt_im, at_re - bt_re], axis=-1),
        ],
        axis=-2,
    )


def blend_metrics(
    g: Float[ArrayLike, "*F 2 2"], t: Float[ArrayLike, ""], blend: Blend = "log"
) -> Float[Array, "*F 2 2"]:
    r"""Blends pullback metrics from the identity (t = 0) to `g` (t = 1), Alg. 1.

    With the spectral decomposition `g = V Lambda V^T`:

    - `"log"`, Eq. (3): `g(t) = V Lambda^t V^T`;
    - `"linear"`, Eq. (2): `g(t) = (1-t) I + t g`;
    - `"sqrt"`, Eq. (4): `g(t) = V ((1-t) I + t Lambda^(1/2))^2 V^T`.

    By Prop. 3.1 and Eq. (7)-(9) the eigenvalues of `g(t)` are the blended eigenvalues. Closed
    form, with finite gradients at equal eigenvalues. Equal to `J(t)^T J(t)` for
    `J(t) = blend_jacobians(J, t, blend)` and `g = J^T J`.

    **Arguments:**

    - `g`: symmetric positive-definite metrics, shape `(..., 2, 2)`.
    - `t`: the scalar time.
    - `blend`: `"log"`, `"linear"` or `"sqrt"`.

    **Returns:** the blended metrics, shape `(..., 2, 2)`.
    """
    blend = check_blend(blend)
    g = jnp.asarray(g)
    t = _as_time(t, g)
    mu = (g[..., 0, 0] + g[..., 1, 1]) / 2
    c_re = (g[..., 0, 0] - g[..., 1, 1]) / 2  # g - mu I = [[c_re, c_im], [c_im, -c_re]]
    c_im = (g[..., 0, 1] + g[..., 1, 0]) / 2
    p, q = _metric_spectral(mu, c_re**2 + c_im**2, t, blend)
    return jnp.stack(
        [
            jnp.stack([p + q * c_re, q * c_im], axis=-1),
            jnp.stack([q * c_im, p - q * c_re], axis=-1),
        ],
        axis=-2,
    )


def blend_edge_lengths(
    l0: Float[ArrayLike, "*E"],
    l1: Float[ArrayLike, "*E"],
    t: Float[ArrayLike, ""],
    blend: Blend = "log",
) -> Float[Array, "*E"]:
    r"""Blends edge lengths from `l0` (t = 0) to `l1` (t = 1), Alg. 3.

    - `"log"`, Eq. (16): `l(t) = l0^(1-t) l1^t`;
    - `"linear"`, Eq. (15): `l(t)^2 = (1-t) l0^2 + t l1^2`;
    - `"sqrt"`, Eq. (17): `l(t) = (1-t) l0 + t l1`.

    Each is symmetric under swapping `l0` and `l1` with `t -> 1 - t`. The blended lengths of a
    face may violate the triangle inequality for `"log"` (Sec. 5.2); they are not checked here.

    **Arguments:**

    - `l0`, `l1`: positive lengths of the same edges in the source and the target.
    - `t`: the scalar time.
    - `blend`: `"log"`, `"linear"` or `"sqrt"`.
    """
    blend = check_blend(blend)
    l0, l1 = jnp.asarray(l0), jnp.asarray(l1)
    t = _as_time(t, l0)
    if blend == "log":
        return jnp.exp((1 - t) * jnp.log(l0) + t * jnp.log(l1))
    if blend == "linear":
        return jnp.sqrt((1 - t) * l0**2 + t * l1**2)
    return (1 - t) * l0 + t * l1


def triangle_edges(P: Float[ArrayLike, "F 3 2"]) -> Float[Array, "F 2 2"]:
    """The edge matrix `[p1 - p0, p2 - p0]` (as columns) of triangles `P`, shape `(F, 2, 2)`."""
    P = jnp.asarray(P)
    return jnp.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]], axis=-1)


def face_edges(V: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"]) -> Float[Array, "F 2 2"]:
    """The edge matrix `[v1 - v0, v2 - v0]` (as columns) of every face, shape `(F, 2, 2)`."""
    return triangle_edges(jnp.asarray(V)[jnp.asarray(F)])


def affine_jacobians(
    E0: Float[Array, "F 2 2"], E1: Float[Array, "F 2 2"], xp: Any = jnp
) -> Float[Array, "F 2 2"]:
    """`E1 E0^{-1}` per face: the linear part of the map taking edge matrices `E0` to `E1`
    (`xp`: `jax.numpy`, or `numpy` for concrete arrays)."""
    det = E0[:, 0, 0] * E0[:, 1, 1] - E0[:, 0, 1] * E0[:, 1, 0]
    adj = xp.stack(
        [
            xp.stack([E0[:, 1, 1], -E0[:, 0, 1]], axis=-1),
            xp.stack([-E0[:, 1, 0], E0[:, 0, 0]], axis=-1),
        ],
        axis=-2,
    )
    return E1 @ (adj / det[:, None, None])


@jax.jit  # one compiled program for a concrete mesh (set-up), inlined under a trace
def face_jacobians(
    V0: Float[ArrayLike, "V 2"], V1: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"]
) -> Float[Array, "F 2 2"]:
    r"""The constant Jacobian of the piecewise-linear map `V0 -> V1` on every face (Sec. 4).

    `J_f = E1_f E0_f^{-1}`, with `E_f = [v1 - v0, v2 - v0]` the edge matrix of face `f`. The
    pullback metric of Eq. (11) is `g_f = J_f^T J_f`. Each face's edge matrices are divided by
    powers of two `a_f`, `b_f` (`power_of_two_scale`) first, `J_f = (E1_f / b_f) (E0_f / a_f)^{-1}
    (b_f / a_f)`: exact, and `det E0_f` (of degree 2 in the coordinates) neither overflows nor
    underflows for any finite input whose Jacobians are representable.

    **Arguments:**

    - `V0`: source vertices, shape `(V, 2)`.
    - `V1`: target vertices, shape `(V, 2)`.
    - `F`: faces, shape `(F, 3)`, non-degenerate in `V0`.

    **Returns:** the Jacobians, shape `(F, 2, 2)`.
    """
    E0, E1 = face_edges(V0, F), face_edges(V1, F)
    a = power_of_two_scale(E0, axis=(-2, -1))
    b = power_of_two_scale(E1, axis=(-2, -1))
    return affine_jacobians(E0 / a, E1 / b) * (b / a)


def face_jacobians_host(V0: np.ndarray, V1: np.ndarray, F: np.ndarray) -> np.ndarray:
    """`face_jacobians(V0, V1, F)` in NumPy, for concrete poses (an interpolator's set-up, with
    no XLA program to compile): the same per-face power-of-two scales and formulas."""
    E0, E1 = (np.stack([X[:, 1] - X[:, 0], X[:, 2] - X[:, 0]], axis=-1) for X in (V0[F], V1[F]))
    a = power_of_two_scale_host(E0, axis=(-2, -1))
    b = power_of_two_scale_host(E1, axis=(-2, -1))
    with np.errstate(divide="ignore", invalid="ignore"):  # a degenerate face, as jax.numpy
        return affine_jacobians(E0 / a, E1 / b, xp=np) * (b / a)


def singular_values(J: Float[ArrayLike, "*F 2 2"]) -> tuple[Float[Array, "*F"], Float[Array, "*F"]]:
    """The singular values `(s1, s2)`, `s1 >= s2`, of 2x2 maps, in closed form.

    `s1 = |a| + |b|`, `s2 = |a| - |b|` in the complex form of the module docstring; `s2` carries
    the sign of `det J` (negative for an orientation-reversing map).
    """
    J = jnp.asarray(J)
    a = jnp.hypot(J[..., 0, 0] + J[..., 1, 1], J[..., 1, 0] - J[..., 0, 1]) / 2
    b2 = ((J[..., 0, 0] - J[..., 1, 1]) ** 2 + (J[..., 1, 0] + J[..., 0, 1]) ** 2) / 4
    b = safe_sqrt(b2)
    return a + b, a - b


__all__ = [
    "blend_edge_lengths",
    "blend_jacobians",
    "blend_metrics",
    "face_jacobians",
    "singular_values",
]
