r"""Conformal and area distortion of a map, and the distortion error of a frame (Sec. 3.3, 4)."""

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ..geometry._scale import power_of_two_scale
from ..geometry._soup import triangle_areas
from ..solve._checks import error_if
from ._blend import face_jacobians, singular_values


def _check_measured(
    V: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"], name: str, n_vertices: int | None = None
) -> tuple[Array, Array]:
    """`(V, F)` as arrays once checked: `V` `(n, 2)` with `n_vertices` rows (when given), `F`
    `(m, 3)` integer indices in `[0, n)` and `V` finite. Concrete inputs raise `ValueError`
    naming the argument, the value and the range; a traced `V` with NaN or Inf raises at run
    time (`equinox.error_if`). A frame is never scored from garbage: a NaN frame would measure
    as no error and no flip, an index out of range would be clamped by JAX's gather."""
    V, F = jnp.asarray(V), jnp.asarray(F)
    if V.ndim != 2 or V.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n_vertices, 2), got {V.shape}")
    if n_vertices is not None and V.shape[0] != n_vertices:
        raise ValueError(
            f"{name} has {V.shape[0]} vertices but V0 has {n_vertices}: a frame must have the"
            " source's vertices, row for row"
        )
    if F.ndim != 2 or F.shape[1] != 3 or not jnp.issubdtype(F.dtype, jnp.integer):
        raise ValueError(f"F must be an (n_faces, 3) integer array, got {F.dtype} {F.shape}")
    if not isinstance(F, jax.core.Tracer) and F.size:
        Fn = np.asarray(F)
        bad = np.flatnonzero(np.any((Fn < 0) | (Fn >= V.shape[0]), axis=1))
        if bad.size:
            raise ValueError(
                f"F: {bad.size} faces have vertex indices out of range [0, {V.shape[0]}):"
                f" faces {bad[:5].tolist()}"
            )
    if isinstance(V, jax.core.Tracer):
        V = error_if(V, ~jnp.all(jnp.isfinite(V)), f"{name} has NaN or Inf vertices")
    else:
        bad = np.flatnonzero(~np.all(np.isfinite(np.asarray(V)), axis=1))
        if bad.size:
            raise ValueError(
                f"{name}: {bad.size} vertices have NaN or Inf coordinates: vertices"
                f" {bad[:5].tolist()} (a failed frame cannot be measured)"
            )
    return jnp.asarray(V), F


def distortion(
    V0: Float[ArrayLike, "V 2"], Vt: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"]
) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    r"""Per-face conformal and area distortion of the map `V0 -> Vt`, Eq. (1) and (11).

    With `lambda_1 >= lambda_2` the eigenvalues of the face's metric `g_f = J_f^T J_f`, i.e. the
    squared singular values `s1 >= s2` of its Jacobian:

        K_f = sqrt(lambda_1 / lambda_2) = s1 / s2,    D_f = sqrt(lambda_1 lambda_2) = s1 s2.

    Both are 1 for a rigid motion; `K_f = 1` for a similarity; `D_f` is the ratio of face areas.
    A face flipped by the map (det J < 0) still has positive singular values, so its `K` and `D`
    are finite; count flips with `jaxinterp.flipped_faces`. Differentiable; where `s1 = s2`,
    where `K` has a kink, the gradient returned is the zero subgradient.

    **Arguments:**

    - `V0`: reference vertices, shape `(V, 2)`.
    - `Vt`: deformed vertices, shape `(V, 2)`.
    - `F`: faces, shape `(F, 3)`.

    **Returns:** `(K, D)`, each of shape `(F,)`.

    **Raises:** `ValueError` when `Vt` does not have `V0`'s shape, `F` has indices out of range,
    or (concrete) `V0` or `Vt` has NaN or Inf entries; a traced NaN raises at run time.
    """
    V0, F = _check_measured(V0, F, "V0")
    Vt, _ = _check_measured(Vt, F, "Vt", V0.shape[0])
    s1, s2 = singular_values(face_jacobians(V0, Vt, F))
    s2 = jnp.abs(s2)
    return s1 / s2, s1 * s2


def _dist_to_interval(x: Array, a: Array, b: Array) -> Array:
    """`Dist(x, [a, b])` of Eq. (5)-(6): zero inside, signed distance to the nearest end outside."""
    lo = jnp.minimum(a, b)
    hi = jnp.maximum(a, b)
    return jnp.where(x < lo, x - lo, jnp.where(x > hi, x - hi, jnp.zeros_like(x)))


def distortion_error(
    V0: Float[ArrayLike, "V 2"],
    V1: Float[ArrayLike, "V 2"],
    Vt: Float[ArrayLike, "V 2"],
    F: Int[ArrayLike, "F 3"],
) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    r"""Per-face distortion error of a frame `Vt` between source `V0` and target `V1`, Eq. (5)-(6).

        K_err = Dist(ln K_t, [0, ln K_phi]),    D_err = Dist(ln D_t, [0, ln D_phi]),

    where `K_t, D_t` are the distortions of `V0 -> Vt` and `K_phi, D_phi` those of `V0 -> V1`
    (`jaxinterp.distortion`), and `Dist(x, [a, b])` is 0 inside the interval, `x - min(a, b)` below
    it and `x - max(a, b)` above it (so the errors are signed; take `abs` for magnitudes). Both
    are symmetric under expansion and contraction, being in log scale. Differentiable.

    **Returns:** `(K_err, D_err)`, each of shape `(F,)`.

    **Raises:** as `jaxinterp.distortion` (for `V1` and `Vt`).
    """
    V0, F = _check_measured(V0, F, "V0")
    V1, _ = _check_measured(V1, F, "V1", V0.shape[0])
    Vt, _ = _check_measured(Vt, F, "Vt", V0.shape[0])
    K_phi, D_phi = distortion(V0, V1, F)
    K_t, D_t = distortion(V0, Vt, F)
    zero = jnp.zeros_like(K_t)
    K_err = _dist_to_interval(jnp.log(K_t), zero, jnp.log(K_phi))
    D_err = _dist_to_interval(jnp.log(D_t), zero, jnp.log(D_phi))
    return K_err, D_err


def flipped_faces(V: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"]) -> Array:
    """Mask `(F,)` of the faces whose signed area in `V` is not positive (flipped or collapsed).

    The sign is taken of each triangle divided by a power of two (`power_of_two_scale`), so that
    the area neither underflows to zero nor overflows for any finite `V`.

    **Raises:** `ValueError` for indices of `F` out of range or (concrete) NaN or Inf in `V`;
    a traced NaN raises at run time.
    """
    V, F = _check_measured(V, F, "V")
    P = V[F]
    return triangle_areas(P / power_of_two_scale(P, axis=(-2, -1))) <= 0
