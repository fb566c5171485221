r"""Blended edge lengths (Sec. 5.2, Alg. 3, Eq. 15-17) and the curvature of the intrinsic mesh
they make (Fig. 3).

- `blended_lengths(interp, t)`: `blend_edge_lengths(l0, l1, t)` of every edge (or of given
  vertex pairs); `safe_blended_lengths` the same with the source's lengths in place of a frame
  that breaks the triangle inequality, so that nothing downstream is NaN while the check raises;
- `curvature(V0, V1, F, t, blend)`: Fig. 3's discrete Gaussian curvature `2 pi - sum of angles`
  at interior vertices, **in radians** (the paper plots degrees: multiply by `180 / pi`);
- `triangle_inequality_violations(V0, V1, F, t, blend)`: an eager helper listing failing faces.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ..geometry._intrinsic import (
    TRIANGLE_RTOL,
    angle_sums,
    check_triangle_inequality,
    corner_angles,
    corner_lengths,
    edge_lengths,
    face_lengths,
    triangle_inequality,
)
from ..geometry._topology import mesh_topology
from ._blend import Blend, blend_edge_lengths, check_blend


def blended_lengths(interp, t: Float[ArrayLike, ""], pairs: Int[Array, "P 2"] | None = None):
    """The blended length (Alg. 3, Eq. 15-17) of every edge of `interp` at time `t`.

    `blend_edge_lengths(l0, l1, t, interp.blend)` of the source and target lengths. `pairs`
    `(P, 2)` gives other vertex pairs instead of the edges (e.g. the boundary segments). An
    `interp` with a `blended_lengths(t, pairs)` method blends its own lengths (the frames of
    `jaxinterp.PoseBlend`, which blend several poses).
    """
    pairs = interp.conn.edges if pairs is None else pairs
    own = getattr(interp, "blended_lengths", None)
    if own is not None:
        return own(t, pairs)
    l0 = edge_lengths(interp.V0, pairs)
    l1 = edge_lengths(interp.V1, pairs)
    return blend_edge_lengths(l0, l1, t, interp.blend)


def safe_blended_lengths(interp, t, pairs_list):
    """`(blended, safe)`: the blended lengths of each array of vertex pairs, and the same with the
    source's lengths in their place when some face fails the triangle inequality (so nothing
    downstream is NaN; the frame then raises through `check_triangle_inequality`)."""
    conn = interp.conn
    blended = [blended_lengths(interp, t, p) for p in pairs_list]
    bad = triangle_inequality(corner_lengths(blended[0], conn.face_edges))
    any_bad = jnp.any(bad)
    safe = [
        jnp.where(any_bad, edge_lengths(interp.V0, p), lb)
        for p, lb in zip(pairs_list, blended, strict=True)
    ]
    return blended, safe


def _interior_mask(F: np.ndarray, n: int) -> np.ndarray:
    topo = mesh_topology(F, n)
    return ~np.asarray(topo.is_boundary_vertex)


def _blended_face_lengths(V0, V1, F, t, blend) -> Array:
    return blend_edge_lengths(face_lengths(V0, F), face_lengths(V1, F), t, check_blend(blend))


@functools.partial(jax.jit, static_argnames=("blend", "rtol"))
def _violations_kernel(V0, V1, F, t, blend, rtol):
    return triangle_inequality(_blended_face_lengths(V0, V1, F, t, blend), rtol)


@functools.partial(jax.jit, static_argnames=("blend", "check"))
def _curvature_kernel(V0, V1, F, interior, t, blend, check):
    lengths = _blended_face_lengths(V0, V1, F, t, blend)
    bad = triangle_inequality(lengths)
    if check:
        lengths, _ = check_triangle_inequality(lengths, lengths)
    theta = angle_sums(corner_angles(lengths), F, V0.shape[0])
    K = jnp.where(interior, 2 * jnp.pi - theta, 0.0)
    n_int = jnp.maximum(jnp.sum(interior.astype(K.dtype)), 1.0)
    return K, jnp.sum(jnp.abs(K)) / n_int, bad


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def triangle_inequality_violations(
    V0: Float[ArrayLike, "V 2"],
    V1: Float[ArrayLike, "V 2"],
    F: Int[ArrayLike, "F 3"],
    t: float,
    blend: Blend = "log",
    rtol: float = TRIANGLE_RTOL,
) -> np.ndarray:
    """The indices of the faces whose blended edge lengths (Alg. 3) at `t` fail the triangle
    inequality (see `triangle_inequality`), as a NumPy array (empty when the frame is valid).

    An eager helper (concrete inputs) for checking a pair before realizing it with `"bff"` or
    `"cetm"`. Face indices refer to the rows of `F` (re-orienting faces does not change them).
    """
    V0, V1 = jnp.asarray(V0, float), jnp.asarray(V1, float)
    F = jnp.asarray(np.asarray(F, dtype=np.int32))
    bad = _violations_kernel(V0, V1, F, jnp.asarray(t, float), check_blend(blend), float(rtol))
    return np.flatnonzero(np.asarray(bad))


def curvature(
    V0: Float[ArrayLike, "V 2"],
    V1: Float[ArrayLike, "V 2"],
    F: Int[ArrayLike, "F 3"],
    t: Float[ArrayLike, ""],
    blend: Blend = "log",
) -> tuple[Float[Array, " V"], Float[Array, ""]]:
    r"""The discrete Gaussian curvature of the intrinsic mesh blended by edge lengths (Fig. 3).

    With the blended lengths of Alg. 3 at `t`, the curvature of an interior vertex is its angle
    defect `K_i = 2 pi - sum of its corner angles`, **in radians** (Fig. 3 plots degrees:
    `K * 180 / pi`). Boundary vertices get 0.

    **Arguments:** source and target vertices `(V, 2)`, faces `(F, 3)` (concrete, consistently
    oriented either way), the time `t`, and the blend `"log"`, `"linear"` or `"sqrt"`.

    **Returns:** `(K, mean_abs)`: `K` `(V,)`, and the mean of `|K_i|` over the interior vertices
    (the "average curvature" of Fig. 3; 0 when there are none). Jit-compiled per mesh size;
    differentiable in `V0`, `V1`, `t`.

    **Raises:** `ValueError` (when the inputs are concrete) if the blended lengths break the
    triangle inequality on some face, naming their number and the first faces; with traced
    inputs the same check is a run-time `equinox` error.
    """
    blend = check_blend(blend)
    F = np.asarray(F, dtype=np.int32)
    V0, V1 = jnp.asarray(V0, float), jnp.asarray(V1, float)
    interior = jnp.asarray(_interior_mask(F, V0.shape[0]))
    t_arr = jnp.asarray(t, float)
    concrete = _concrete(V0, V1, t_arr)
    K, mean_abs, bad = _curvature_kernel(
        V0, V1, jnp.asarray(F), interior, t_arr, blend, not concrete
    )
    if concrete:
        bad = np.flatnonzero(np.asarray(bad))
        if bad.size:
            t_value = float(np.asarray(t))
            raise ValueError(
                f"the blended edge lengths ({blend} blending, t={t_value}) break the triangle "
                f"inequality on {bad.size} face(s): {bad[:10].tolist()}"
                f"{' ...' if bad.size > 10 else ''}"
            )
    return K, mean_abs


__all__ = [
    "blended_lengths",
    "curvature",
    "safe_blended_lengths",
    "triangle_inequality_violations",
]
