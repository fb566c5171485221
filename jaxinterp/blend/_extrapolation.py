r"""How far each blend can extrapolate: the range of `t` outside [0, 1] where a frame exists.

*Linear and square-root blending* are defined only while the blended quantity `(1 - t) + t x`
stays positive for every ratio `x` of the frame: `x = s^2` (linear) or `s` (sqrt) for the
singular values `s` of the Jacobians `J_f`, or `x = (l1/l0)^2` or `l1/l0` for the edge-length
realizations (Eq. 15, 17). That holds for `t` in [0, 1] and, beyond, in the open interval
`(t_min, t_max)` with `t_max = 1 / (1 - min x)` (when `min x < 1`) and `t_min = 1 / (1 - max x)`
(when `max x > 1`): `face_bounds(ratios(...))`.

*Logarithmic blending* is defined for every `t` in exact arithmetic: the blended Jacobian of a
face is `J_f(t) = U Sigma^t V^T` (Eq. 12), its singular values `s1^t, s2^t`, its anisotropy
`K_f(t) = K_f^|t|` with `K_f = s1 / s2`. In float64 the soup triangles `J_f(t) (p_c - p_0)`
(Alg. 4) stop being usable long before `t` gets large, for two reasons:

- *Degeneracy.* A soup triangle's area is `det J_f(t) = (s1 s2)^t` times the source's, its longest
  edge at most `max(s1^t, s2^t)` times the source's longest edge `l_f`, so its shape ratio
  `|area| / longest edge^2` is at least `q_f / K_f^|t|`, `q_f = |A_f| / l_f^2` the source's.
  Below `DEGENERATE_RTOL = 1e-12` (the same threshold at which `validate_mesh` calls a face
  degenerate) its cotangent weights lose their precision and the corner Laplacian becomes
  numerically singular. This stays above the threshold while

      -ln(q0_f / DEGENERATE_RTOL) / ln K_f < t < 1 + ln(q1_f / DEGENERATE_RTOL) / ln K_f,

  measured past `t = 1` from the target's triangle (shape ratio `q1_f`), which the soup at
  `t > 1` is mapped from by `U Sigma^(t-1) U^T`.

- *Representability.* The soup's coordinates are those of the source scaled by up to
  `s_i^t`; while every `s_i^t` (and every blended edge-length ratio `(l1/l0)^t` of the
  edge-length realizations `bff`, `cetm`) lies in `[2^-E, 2^E]`, `E = WORKING_EXPONENT`, they
  stay in the working range of `jaxinterp.geometry._scale` (products of up to six coordinates
  within about `1e+-231`) around the nearer end: `-E ln 2 / |ln s_i| < t < 1 + E ln 2 / |ln s_i|`.

The tightest bounds over the faces give the range `(t_min, t_max)` of `Interpolator.t_range()`
for log blending; it contains [0, 1]. It is a sufficient condition, stated so that a concrete
`t` can be checked before anything is solved; the frame's own finiteness is checked after the
solve as well. (For `bff`/`cetm` only the second bound applies: their degeneracy is the triangle
inequality of the blended lengths, checked at run time.)

The functions take an interpolator in working units (`jaxinterp._working`): anything with
`V0`, `V1`, `J`, `conn`, `blend` and `realization.blends_edge_lengths`.
"""

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..geometry._intrinsic import edge_lengths
from ..geometry._mesh import DEGENERATE_RTOL
from ..geometry._scale import WORKING_EXPONENT
from ._blend import singular_values

#: `E ln 2`: the largest `|ln|` of a blended singular value (or edge-length ratio) allowed.
LOG_RANGE = WORKING_EXPONENT * float(np.log(2.0))

LOG_QUANTITY = (
    "the soup triangles are degenerate or not representable in float64 (a face's anisotropy"
    f" K^|t|, K = s1/s2 of its Jacobian, brings |area| / longest edge**2 below"
    f" {DEGENERATE_RTOL:g}, or a blended singular value s^t leaves"
    f" [2^-{WORKING_EXPONENT}, 2^{WORKING_EXPONENT}])"
)
LOG_EDGE_QUANTITY = (
    "the blended edge lengths are not representable in float64 (an edge-length ratio"
    f" (l1/l0)^t leaves [2^-{WORKING_EXPONENT}, 2^{WORKING_EXPONENT}])"
)


def _bound(numerator: float | Array, log_x: Array) -> Array:
    """`numerator / |log_x|`, `inf` where `log_x` is 0."""
    a = jnp.abs(log_x)
    return jnp.where(a > 0, numerator / jnp.where(a > 0, a, 1.0), jnp.inf)


def _shape_ratio(V: Float[Array, "V 2"], F) -> Float[Array, " F"]:
    """`|area| / longest edge^2` of every face."""
    P = V[F]
    e = P[:, [1, 2, 0]] - P
    longest = jnp.max(jnp.sum(e * e, axis=-1), axis=-1)
    return 0.5 * jnp.abs(e[:, 0, 0] * e[:, 1, 1] - e[:, 0, 1] * e[:, 1, 0]) / longest


def log_face_bounds(interp) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    """Per face, `(lo_f, hi_f)`: log blending's soup is usable at `t` when `lo_f < t < hi_f`.

    Measured from the nearer end: before `t = 0` from the source (`-b0_f`), past `t = 1` from
    the target (`1 + b1_f`), both of which are valid meshes, so the range always contains
    [0, 1]: the soup triangle at `t > 1` is the target's triangle under `U Sigma^(t-1) U^T`.
    See the module docstring. `interp` is an `Interpolator` in working units.
    """
    conn = interp.conn
    if interp.realization.blends_edge_lengths:
        ratio = edge_lengths(interp.V1, conn.edges) / edge_lengths(interp.V0, conn.edges)
        b = jnp.min(_bound(LOG_RANGE, jnp.log(ratio))[conn.face_edges], axis=-1)
        return -b, 1 + b
    s1, s2 = singular_values(interp.J)
    log_K = jnp.log(s1) - jnp.log(s2)
    representable = jnp.minimum(_bound(LOG_RANGE, jnp.log(s1)), _bound(LOG_RANGE, jnp.log(s2)))
    b0 = _bound(jnp.log(_shape_ratio(interp.V0, conn.F) / DEGENERATE_RTOL), log_K)
    b1 = _bound(jnp.log(_shape_ratio(interp.V1, conn.F) / DEGENERATE_RTOL), log_K)
    return -jnp.minimum(b0, representable), 1 + jnp.minimum(b1, representable)


#: What must stay positive for linear and sqrt blending, by `(blend, blends_edge_lengths)`.
QUANTITIES = {
    ("linear", False): "the blended squared singular value (1 - t) + t s^2",
    ("sqrt", False): "the blended singular value (1 - t) + t s",
    ("linear", True): "the blended squared edge length (1 - t) l0^2 + t l1^2",
    ("sqrt", True): "the blended edge length (1 - t) l0 + t l1",
}

_EXTRAPOLATION_HINT = (
    " Linear and sqrt blending extrapolate only while it stays positive"
    " (Interpolator.t_range() gives the range); blend='log' extrapolates further"
)
_LOG_HINT = " Interpolator.t_range() gives the range; t in [0, 1] is always inside it"


def quantity(interp) -> str:
    """What fails outside the range, for messages."""
    if interp.blend == "log":
        return LOG_EDGE_QUANTITY if interp.realization.blends_edge_lengths else LOG_QUANTITY
    return QUANTITIES[interp.blend, interp.realization.blends_edge_lengths]


def failure(interp) -> str:
    return quantity(interp) + ("" if interp.blend == "log" else " is <= 0")


def hint(interp) -> str:
    return _LOG_HINT if interp.blend == "log" else _EXTRAPOLATION_HINT


def validity(interp) -> str:
    return "representable" if interp.blend == "log" else "valid"


def bounds(interp) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    """Per face `(lo, hi)`: the frame's blend is valid (log: representable) for `lo < t < hi`."""
    if interp.blend == "log":
        return log_face_bounds(interp)
    return face_bounds(ratios(interp))


def ratios(interp) -> Float[Array, "F k"]:
    """Per face, the ratios `x` whose blend `(1 - t) + t x` must stay positive (linear and sqrt).

    `s1^2, s2^2` (linear) or `s1, s2` (sqrt) of the face's Jacobian for the per-face blends;
    `(l1/l0)^2` or `l1/l0` of the face's three edges for the edge-length realizations (the
    ratios are scale-free; the lengths are taken in working units).
    """
    if interp.realization.blends_edge_lengths:
        conn = interp.conn
        ratio = edge_lengths(interp.V1, conn.edges) / edge_lengths(interp.V0, conn.edges)
        x = ratio[conn.face_edges]
    else:
        x = jnp.stack(singular_values(interp.J), axis=-1)
    return x**2 if interp.blend == "linear" else x


def face_bounds(x: Float[Array, "F k"]) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    """Per face, `(lo, hi)`: `(1 - t) + t x > 0` for all its ratios `x` exactly when `lo < t < hi`.

    `1 + t (x - 1) > 0` means `t < 1 / (1 - x)` for `x < 1` and `t > 1 / (1 - x)` for `x > 1`.
    """
    r = 1 / jnp.where(x == 1, 0.5, 1 - x)
    lo = jnp.max(jnp.where(x > 1, r, -jnp.inf), axis=-1)
    hi = jnp.min(jnp.where(x < 1, r, jnp.inf), axis=-1)
    return lo, hi
