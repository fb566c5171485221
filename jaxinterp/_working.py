r"""Working units: a frame is solved centred and scaled by a power of two, then moved back.

Every realization and alignment rule is equivariant under translations of the two poses (the
frame of `(V0 + a, V1 + b)` is that of `(V0, V1)` moved by `(1 - t) a + t b`) and under a common
scale, so the frame is `s X + (1 - t) c0 + t c1`, with `X` the frame of `(V0 - c0) / s` and
`(V1 - c1) / s`: `c0`, `c1` the centres of the two poses' bounding boxes and `s` the power of two
`working_scale` of the centred poses (`jaxinterp.geometry._scale`: 1 for coordinates of
magnitude `2^-64 .. 2^64`).

The division is exact and the subtraction exact for poses far from the origin (Sterbenz), so
nothing is lost; but areas, energies and the alignment's sums (of degree up to 4 in the
coordinates) can no longer overflow or underflow for any finite input, and a mesh of size 20 at
`1e10` keeps the digits of its shape. The constants `s`, `c0`, `c1` have zero derivative by the
equivariance, so they are taken off the differentiable path.
"""

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .geometry._scale import working_scale


def _centre(V: Float[Array, "V 2"]) -> Float[Array, " 2"]:
    """The midpoint of `V`'s bounding box (a constant for `jax.grad`)."""
    V = jax.lax.stop_gradient(V)
    return (jnp.min(V, axis=0) + jnp.max(V, axis=0)) / 2


def working(interp: Any) -> tuple[Any, Array, Array, Array]:
    """`interp` (a module with poses `V0`, `V1`) in working units, and `(s, c0, c1)`."""
    c0, c1 = _centre(interp.V0), _centre(interp.V1)
    U0, U1 = interp.V0 - c0, interp.V1 - c1
    s = working_scale(U0, U1)
    work = eqx.tree_at(lambda i: (i.V0, i.V1), interp, (U0 / s, U1 / s))
    return work, s, c0, c1
