r"""The per-face kernel of pose blending: several poses blended with the bounds of log blending.

Poses `P_0, ..., P_n` of a mesh with faces `F`; one of them, the reference `P_r`, is the
parametric domain. Every face `f` of pose `i` has its Jacobian `J_if` relative to the reference
(`J_rf = I`), with polar decomposition `J_if = R(theta_if) S_if` and pullback metric
`g_if = J_if^T J_if = S_if^2`. For weights `w` (`sum_i w_i = 1`) the three blends give a
stretch `S_w` and a rotation angle per face, and `J_w = R(sum_i w_i theta_i) S_w`:

- `"log"` (the log-Euclidean mean, generalizing Eq. 3 and 12):
  `g_w = exp(sum_i w_i log g_i)`, `S_w = g_w^(1/2)`;
- `"linear"` (Chen et al. 2013, generalizing Eq. 2 and 13): `g_w = sum_i w_i g_i`;
- `"sqrt"` (generalizing Eq. 4 and 14): `S_w = sum_i w_i S_i`.

With `w = (1 - t, t)` and the first pose as reference these are the two-pose blends of Alg. 2,
up to a rotation of each soup triangle, which the soup realizations (LSCM, ARAP, AEAP) ignore.

**Bounds (log blend, convex weights).** With Eq. (1)'s `K = s1 / s2` and `D = s1 s2`,
`log D = tr(log g) / 2` is linear in `log g` and `log K` is the spectral norm of the trace-free
part of `log g`, so

    log D_w = sum_i w_i log D_i   (equality),      log K_w <= sum_i w_i log K_i   (triangle ineq.).

**Complex form** (see `jaxinterp.blend._blend`). With `J z = a z + b conj(z)` and `x = |b| / |a|`,

    log S = l I + B,   l = log(det J) / 2,   B z = beta conj(z),
    beta = (atanh(x) / x) b conj(a) / |a|^2,   log K = 2 |beta|,   log D = 2 l,

and `exp(l I + B) z = e^l (cosh|beta| z + sinh|beta| / |beta| beta conj(z))`. The log blend is
the weighted sum of `(l, beta, theta)`; `atanh(x)/x`, `cosh(sqrt y)` and `sinh(sqrt y)/sqrt y`
are evaluated as functions of `x^2`, `y = |beta|^2` (series below a threshold), so values and
gradients are finite at similarities.

**Angles.** The rotation of pose `i` as a whole is `Theta_i = phi(P_i)`, the weighted best-fit
rotation angle relative to the reference (`jaxinterp.realize._align.rotation_angle`), in `(-pi, pi]`
(`Theta_r = 0`). Each face's angle is unwrapped to the representative nearest its pose's angle:
`theta_if = Theta_i + wrap(arg a_if - Theta_i)`, `wrap` into `[-pi, pi]`. The same rule, for
every pose, relative to the same reference: consistent across poses and faces, and for two
poses the total rotation `theta` of the `Centroid` rule.
"""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..geometry._intrinsic import safe_sqrt
from ._blend import Blend, check_blend

#: Below this squared argument the series branches are used (truncation error below 1e-24).
_SERIES = 1e-6


def _atanh_over(x2: Array) -> Array:
    """`atanh(x) / x` at `x = sqrt(x2)`, `0 <= x2 < 1`."""
    small = x2 < _SERIES
    x = jnp.sqrt(jnp.where(small, 0.25, x2))
    return jnp.where(small, 1 + x2 / 3 + x2**2 / 5 + x2**3 / 7, jnp.arctanh(x) / x)


def _cosh_sinhc(y: Array) -> tuple[Array, Array]:
    """`(cosh m, sinh(m) / m)` at `m = sqrt(y)`, `y >= 0`."""
    small = y < _SERIES
    m = jnp.sqrt(jnp.where(small, 0.25, y))
    c = jnp.where(small, 1 + y / 2 + y**2 / 24 + y**3 / 720, jnp.cosh(m))
    s = jnp.where(small, 1 + y / 6 + y**2 / 120 + y**3 / 5040, jnp.sinh(m) / m)
    return c, s


def _complex_form(J: Array) -> tuple[Array, Array, Array, Array]:
    """`(a_re, a_im, b_re, b_im)` of `J z = a z + b conj(z)`."""
    return (
        (J[..., 0, 0] + J[..., 1, 1]) / 2,
        (J[..., 1, 0] - J[..., 0, 1]) / 2,
        (J[..., 0, 0] - J[..., 1, 1]) / 2,
        (J[..., 1, 0] + J[..., 0, 1]) / 2,
    )


def _from_complex(a_re, a_im, b_re, b_im) -> Array:
    return jnp.stack(
        [
            jnp.stack([a_re + b_re, b_im - a_im], axis=-1),
            jnp.stack([a_im + b_im, a_re - b_re], axis=-1),
        ],
        axis=-2,
    )


def _wrap(x: Array) -> Array:
    return x - 2 * jnp.pi * jnp.round(x / (2 * jnp.pi))


def pose_angles(
    J: Float[ArrayLike, "P F 2 2"], Theta: Float[ArrayLike, " P"]
) -> Float[Array, "P F"]:
    """The unwrapped rotation angles `theta_if = Theta_i + wrap(arg a_if - Theta_i)` of the
    Jacobians `J` `(P, F, 2, 2)` of every pose, `Theta` `(P,)` the poses' global angles (see the
    module docstring)."""
    J, Theta = jnp.asarray(J), jnp.asarray(Theta)
    a_re, a_im, _, _ = _complex_form(J)
    raw = jnp.arctan2(a_im, a_re)
    return Theta[:, None] + _wrap(raw - Theta[:, None])


def blend_pose_jacobians(
    J: Float[ArrayLike, "P F 2 2"],
    w: Float[ArrayLike, " P"],
    theta: Float[ArrayLike, "P F"],
    blend: Blend = "log",
) -> Float[Array, "F 2 2"]:
    r"""The blended Jacobians `J_w = R(sum_i w_i theta_i) S_w` of every face (module docstring).

    **Arguments:**

    - `J`: the Jacobians `(P, F, 2, 2)` of the poses relative to the reference (`det > 0`).
    - `w`: the weights `(P,)`, summing to 1 (not checked here).
    - `theta`: the unwrapped rotation angles `(P, F)` (`pose_angles`).
    - `blend`: `"log"`, `"linear"` or `"sqrt"`.

    **Returns:** `(F, 2, 2)`. Linear and sqrt blends with weights outside the simplex are
    defined only where `S_w` stays positive definite (`blend_margin`); not checked here.
    """
    blend = check_blend(blend)
    J, w, theta = jnp.asarray(J), jnp.asarray(w), jnp.asarray(theta)
    a_re, a_im, b_re, b_im = _complex_form(J)
    a2 = a_re**2 + a_im**2
    am = jnp.sqrt(a2)
    # The stretch S z = p z + s conj(z): p = |a|, s = b conj(a) / |a|.
    s_re = (b_re * a_re + b_im * a_im) / am
    s_im = (b_im * a_re - b_re * a_im) / am
    wsum = lambda x: jnp.tensordot(w, x, axes=1)
    if blend == "log":
        x2 = (b_re**2 + b_im**2) / a2
        half_log_det = 0.5 * (jnp.log(a2) + jnp.log1p(-x2))
        k = _atanh_over(x2) / am
        l_w, be_re, be_im = wsum(half_log_det), wsum(k * s_re), wsum(k * s_im)
        c, sc = _cosh_sinhc(be_re**2 + be_im**2)
        e = jnp.exp(l_w)
        p, q_re, q_im = e * c, e * sc * be_re, e * sc * be_im
    elif blend == "sqrt":
        p, q_re, q_im = wsum(am), wsum(s_re), wsum(s_im)
    else:  # the metric g = S^2: g z = (p^2 + |s|^2) z + 2 p s conj(z); its square root
        P, Q_re, Q_im = wsum(a2 + s_re**2 + s_im**2), wsum(2 * am * s_re), wsum(2 * am * s_im)
        r = safe_sqrt(P**2 - Q_re**2 - Q_im**2)
        n = jnp.sqrt(2 * (P + r))
        p, q_re, q_im = (P + r) / n, Q_re / n, Q_im / n
    th = wsum(theta)
    c, s = jnp.cos(th), jnp.sin(th)
    return _from_complex(c * p, s * p, c * q_re - s * q_im, s * q_re + c * q_im)


def blend_margin(
    J: Float[ArrayLike, "P F 2 2"], w: Float[ArrayLike, " P"], blend: Blend
) -> Float[Array, " F"]:
    """Per face, a quantity positive exactly where the blend is defined at `w`: the smaller
    eigenvalue of the blended metric (`"linear"`) or stretch (`"sqrt"`); 1 for `"log"`."""
    J, w = jnp.asarray(J), jnp.asarray(w)
    if blend == "log":
        return jnp.ones(J.shape[1], dtype=J.dtype)
    if blend == "sqrt":  # S_w z = p z + q conj(z), eigenvalues p +- |q|
        a_re, a_im, b_re, b_im = _complex_form(J)
        am = jnp.hypot(a_re, a_im)
        p = jnp.tensordot(w, am, 1)
        q_re = jnp.tensordot(w, (b_re * a_re + b_im * a_im) / am, 1)
        q_im = jnp.tensordot(w, (b_im * a_re - b_re * a_im) / am, 1)
        return p - jnp.hypot(q_re, q_im)
    g = jnp.swapaxes(J, -1, -2) @ J
    gw = jnp.tensordot(w, g, 1)
    mu = (gw[:, 0, 0] + gw[:, 1, 1]) / 2
    return mu - jnp.hypot((gw[:, 0, 0] - gw[:, 1, 1]) / 2, gw[:, 0, 1])


__all__ = ["blend_margin", "blend_pose_jacobians", "pose_angles"]
