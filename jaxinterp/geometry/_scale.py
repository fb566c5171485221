r"""Power-of-two scales that keep products of coordinates inside the floating-point range.

Every step of the interpolation is equivariant under a uniform scale `s > 0` of the inputs (the
frame of `(s V0, s V1)` is `s` times the frame of `(V0, V1)`), but its intermediate quantities are
not: areas scale as `s^2`, the best-fit rotation's sums as `s^4`, energies as `s^2`. In float64
these overflow or underflow for `s` beyond about `1e+-75`. Dividing by a power of two `2^k`
first, and multiplying the result back, is exact in floating point (only the exponents change), so
it leaves every value in the ordinary range bit for bit and extends the range to every finite
input.

The scales are constants for differentiation (`jax.lax.stop_gradient`): since the computation
is scale-equivariant, `f(V) = s g(V / s)` holds for every fixed `s`, and the derivative with `s`
held fixed is the derivative of `f`.
"""

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

#: Inputs whose largest coordinate magnitude lies in `[2^-WORKING_EXPONENT, 2^WORKING_EXPONENT)`
#: (about `[5.4e-20, 1.8e19]`) are used as they are; the products of up to six coordinates formed
#: along the pipeline then stay within about `1e+-115`, far from overflow and underflow.
WORKING_EXPONENT = 64


def power_of_two_scale(
    x: Float[ArrayLike, "..."], axis: int | tuple[int, ...] | None = None
) -> Float[Array, "..."]:
    r"""The power of two `2^(e - 1)`, `max|x| = m 2^e` with `m` in `[1/2, 1)`, over `axis`.

    `x / power_of_two_scale(x)` has its largest magnitude in `[1, 2)`; the division is exact.
    Where `max|x|` is zero or not finite the scale is 1. Constant for `jax.grad`.

    **Arguments:**

    - `x`: an array.
    - `axis`: the axes reduced (default all); they are kept with size 1, so that the result
      broadcasts against `x`.
    """
    x = jnp.asarray(x)
    m = jax.lax.stop_gradient(jnp.max(jnp.abs(x), axis=axis, keepdims=True))
    # 2^floor(log2 m) from the bits: the exponent field of `m` with a zero mantissa. A
    # subnormal `m` is first lifted into the normal range by an exact power of two. (`jnp.frexp`
    # and `jnp.ldexp` give the same values with about four times the operations in a program.)
    info = jnp.finfo(m.dtype)
    uint = {2: jnp.uint16, 4: jnp.uint32, 8: jnp.uint64}[m.dtype.itemsize]
    lift = 2.0 ** (info.nmant + 2)
    subnormal = m < info.smallest_normal
    bits = jax.lax.bitcast_convert_type(jnp.where(subnormal, m * lift, m), uint)
    shift = jnp.asarray(info.nmant, uint)
    power = jax.lax.bitcast_convert_type((bits >> shift) << shift, m.dtype)
    power = jnp.where(subnormal, power * (1 / lift), power)
    ok = (m > 0) & jnp.isfinite(m)
    return jnp.where(ok, power, jnp.ones_like(power))


def working_scale(V0: Float[ArrayLike, "V 2"], V1: Float[ArrayLike, "V 2"]) -> Float[Array, ""]:
    r"""The power of two `s` by which the interpolator divides `V0` and `V1` before solving.

    `s = 1` when the largest coordinate magnitude `m = max(|V0|, |V1|)` lies in
    `[2^-64, 2^64)` (every ordinary mesh: nothing changes); otherwise `s = 2^(e - 1)` with
    `m = m' 2^e`, `m'` in `[1/2, 1)`, so that the working coordinates `V / s` have magnitudes
    below 2. The frame is the working frame times `s`. Constant for `jax.grad`.
    """
    m = jax.lax.stop_gradient(jnp.maximum(jnp.max(jnp.abs(V0)), jnp.max(jnp.abs(V1))))
    s = power_of_two_scale(m)[()]
    lo, hi = 2.0**-WORKING_EXPONENT, 2.0**WORKING_EXPONENT
    return jnp.where((m >= lo) & (m < hi), jnp.ones_like(s), s)


def unit_scaled(V: np.ndarray) -> np.ndarray:
    """`V / 2^k`, with `2^k` the power of two that brings its largest magnitude into `[1, 2)`
    (NumPy, for the static mesh checks; `V` itself when it is empty, zero or not finite).

    Exact (only exponents change), so the signs of areas, the degeneracy test (a ratio of
    areas to squared lengths) and angles are unchanged, but no product of two coordinates
    overflows or underflows for any finite `V`.
    """
    m = float(np.max(np.abs(V))) if V.size else 0.0
    if not (m > 0 and np.isfinite(m)):
        return V
    return V / float(power_of_two_scale_host(m))


def power_of_two_scale_host(x: np.ndarray | float, axis: int | tuple[int, ...] | None = None):
    """`power_of_two_scale(x, axis)` in NumPy (set-up on concrete arrays, no XLA program): the
    same values, in `x`'s floating dtype."""
    m = np.max(np.abs(np.asarray(x)), axis=axis, keepdims=True)
    ok = (m > 0) & np.isfinite(m)
    e = np.frexp(np.where(ok, m, 1.0))[1]
    return np.where(ok, np.ldexp(np.ones_like(m), e - 1), np.ones_like(m))
