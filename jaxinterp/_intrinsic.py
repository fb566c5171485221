r"""The intrinsic mesh of a frame blended by edge lengths (Sec. 5.2, Alg. 3, Fig. 3).

Edge-length blending (Eq. 15-17) gives every edge of the shared connectivity one length at time
`t`, so the frame is an *intrinsic* triangle mesh: compatible across faces (unlike the soup of
Alg. 1/2), but not necessarily flat, and, for logarithmic blending, not even a valid metric, since
`l0^(1-t) l1^t` may break the triangle inequality (Sec. 5.2; Fig. 3's Tutte example).

This module holds the intrinsic geometry shared by the BFF and CETM realizations (Alg. 5):

- `edge_lengths(V, edges)`, `blended_lengths(interp, t)`, `corner_lengths(l, face_edges)`;
- `corner_angles(lengths)`: the angles from the lengths alone, by the half-angle formula in an
  `atan2` form that is accurate for needles and extends continuously past degeneracy (an angle
  opposite a too-long edge is `pi`, the other two `0`, as in Springborn et al. 2008);
- `heron_areas`, `intrinsic_laplacian` (cotan weights from lengths, `-igl.cotmatrix_intrinsic`);
- `triangle_inequality(lengths)`: the faces whose lengths fail (or nearly fail) it;
- `curvature(V0, V1, F, t, blend)`: Fig. 3's discrete Gaussian curvature `2 pi - sum of angles`
  at interior vertices, **in radians** (the paper plots degrees: multiply by `180 / pi`);
- `triangle_inequality_violations(V0, V1, F, t, blend)`: an eager helper listing failing faces.

Inside a realization (traced), a failing face is reported by `check_triangle_inequality` through
`equinox.error_if`: the frame raises at run time with a message containing "triangle
inequality", the first failing face and their number; no NaN mesh is ever returned.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._blend import Blend, blend_edge_lengths, check_blend
from ._face_errors import error_if_faces
from ._laplacian import EdgeLaplacian

# A face "fails" when, for some corner, s - l_c <= TRIANGLE_RTOL * s (s the half perimeter):
# degenerate or nearly so (its cotangents would be huge or undefined).
TRIANGLE_RTOL = 1e-10


def edge_lengths(V: Float[ArrayLike, "V 2"], edges: Int[ArrayLike, "E 2"]) -> Float[Array, " E"]:
    """The lengths `|V_i - V_j|` of the edges `(i, j)`."""
    V, edges = jnp.asarray(V), jnp.asarray(edges)
    d = V[edges[:, 0]] - V[edges[:, 1]]
    return jnp.sqrt(jnp.sum(d**2, axis=-1))


def blended_lengths(interp, t: Float[ArrayLike, ""], pairs: Int[Array, "P 2"] | None = None):
    """The blended length (Alg. 3, Eq. 15-17) of every edge of `interp` at time `t`.

    `blend_edge_lengths(l0, l1, t, interp.blend)` of the source and target lengths. `pairs`
    `(P, 2)` gives other vertex pairs instead of the edges (e.g. the boundary segments).
    """
    pairs = interp.conn.edges if pairs is None else pairs
    l0 = edge_lengths(interp.V0, pairs)
    l1 = edge_lengths(interp.V1, pairs)
    return blend_edge_lengths(l0, l1, t, interp.blend)


def corner_lengths(ell: Float[Array, " E"], face_edges: Int[Array, "F 3"]) -> Float[Array, "F 3"]:
    """Per-face lengths `(F, 3)`: `[f, c]` is the length of the edge opposite corner `c`.

    This is libigl's convention (`igl.edge_lengths`: column 0 is edge `(F[f,1], F[f,2])`).
    """
    return ell[face_edges]


def face_lengths(V: Float[ArrayLike, "V 2"], F: Int[ArrayLike, "F 3"]) -> Float[Array, "F 3"]:
    """The per-face lengths `(F, 3)` of the mesh `(V, F)` in the convention of `corner_lengths`."""
    P = jnp.asarray(V)[jnp.asarray(F)]
    d = jnp.roll(P, -1, axis=1) - jnp.roll(P, 1, axis=1)  # p_{c+1} - p_{c-1}
    return jnp.sqrt(jnp.sum(d**2, axis=-1))


def _safe_sqrt(x: Array) -> Array:
    ok = x > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def _gaps(lengths: Array) -> tuple[Array, Array]:
    """Half perimeter `s` `(F,)` and the gaps `s - l_c` `(F, 3)` (all positive iff valid).

    Each gap is `((max(l_a, l_b) - l_c) + min(l_a, l_b)) / 2`: the difference of the two
    close lengths first (exact when they are within a factor 2, by Sterbenz's lemma), so a needle's
    tiny gap keeps its relative precision (Kahan's ordering for Heron's formula).
    """
    s = 0.5 * jnp.sum(lengths, axis=-1)
    la = jnp.roll(lengths, -1, axis=-1)
    lb = jnp.roll(lengths, 1, axis=-1)
    g = 0.5 * ((jnp.maximum(la, lb) - lengths) + jnp.minimum(la, lb))
    return s, g


def corner_angles(lengths: Float[Array, "F 3"]) -> Float[Array, "F 3"]:
    r"""The angle at each corner from the edge lengths (`lengths[f, c]` opposite corner `c`).

    The half-angle form of the law of cosines, `tan(alpha_c / 2) = sqrt((s - l_a)(s - l_b) /
    (s (s - l_c)))` with `a, b` the other two edges, evaluated as

        alpha_c = 2 atan2(sqrt((s - l_a)(s - l_b)), sqrt(s (s - l_c))),

    accurate to rounding for needles and caps (unlike `arccos`). Past degeneracy it extends
    continuously, as in Springborn et al. 2008: the angle opposite an edge longer than the sum of
    the others is `pi`, the other two `0`. Gradients are finite wherever the triangle is valid.
    """
    s, g = _gaps(lengths)
    ga = jnp.roll(g, -1, axis=-1)
    gb = jnp.roll(g, 1, axis=-1)
    num = _safe_sqrt(jnp.maximum(ga, 0) * jnp.maximum(gb, 0))
    den = _safe_sqrt(s[..., None] * jnp.maximum(g, 0))
    return 2 * jnp.arctan2(num, den)


def heron_areas(lengths: Float[Array, "F 3"]) -> Float[Array, " F"]:
    """Face areas from lengths (Heron's formula, `sqrt(s (s-a)(s-b)(s-c))`; 0 past degeneracy)."""
    s, g = _gaps(lengths)
    return _safe_sqrt(s * jnp.prod(jnp.maximum(g, 0), axis=-1))


def intrinsic_cotangents(lengths: Float[Array, "F 3"]) -> Float[Array, "F 3"]:
    r"""`cot(alpha_c) = (l_a^2 + l_b^2 - l_c^2) / (4 A)` from lengths; 0 on degenerate faces.

    Zero (not NaN or Inf) where Heron's area vanishes: the extended CETM energy is flat in the
    lengths of a degenerate face, so its Hessian contribution is zero there.
    """
    A = heron_areas(lengths)
    l2 = lengths**2
    num = jnp.roll(l2, -1, axis=-1) + jnp.roll(l2, 1, axis=-1) - l2
    ok = A > 0
    return jnp.where(ok[..., None], num / (4 * jnp.where(ok, A, 1.0))[..., None], 0.0)


def intrinsic_laplacian(lengths: Float[Array, "F 3"], conn) -> EdgeLaplacian:
    r"""The intrinsic cotan Laplacian of the lengths, `(L x)_i = sum_j w_ij (x_i - x_j)`,
    `w_ij = (cot alpha_ij + cot beta_ij) / 2`: positive semi-definite, equal to
    `-igl.cotmatrix_intrinsic(lengths, F)`."""
    cot = intrinsic_cotangents(lengths)
    w = jax.ops.segment_sum(0.5 * cot.ravel(), conn.face_edges.ravel(), conn.edges.shape[0])
    return EdgeLaplacian(edges=conn.edges, weights=w, n_vertices=conn.n_vertices)


def angle_sums(
    angles: Float[Array, "F 3"], F: Int[Array, "F 3"], n_vertices: int
) -> Float[Array, " V"]:
    """The sum of the corner angles at every vertex."""
    return jax.ops.segment_sum(angles.ravel(), F.ravel(), n_vertices)


def triangle_inequality(
    lengths: Float[ArrayLike, "F 3"], rtol: float = TRIANGLE_RTOL
) -> Bool[Array, " F"]:
    r"""Mask `(F,)` of the faces whose lengths fail the triangle inequality.

    A face fails when `s - l_c <= rtol * s` for some corner (`s` the half perimeter): an edge at
    least as long as the other two together, up to the relative margin `rtol` (so needles too
    thin for finite cotangents fail as well), or a non-finite length.
    """
    lengths = jnp.asarray(lengths)
    s, g = _gaps(lengths)
    bad = jnp.any(g <= rtol * s[..., None], axis=-1)
    return bad | ~jnp.all(jnp.isfinite(lengths), axis=-1)


def check_triangle_inequality(
    x, lengths: Float[Array, "F 3"], rtol: float = TRIANGLE_RTOL
) -> tuple[object, Bool[Array, " F"]]:
    """Attaches a run-time error to `x` (any pytree) when some face of `lengths` fails.

    Returns `(x, mask)`. The error (through `equinox.branched_error_if`) says "triangle
    inequality", the first failing face and how many fail.
    """
    bad = triangle_inequality(lengths, rtol)
    x = error_if_faces(
        x,
        bad,
        "the blended edge lengths break the triangle inequality on {many} face(s), the first "
        "being face {first}: this frame has no intrinsic metric (log edge blending does this "
        "under strong angle distortion, Sec. 5.2 / Fig. 3). List them with "
        "jaxinterp.triangle_inequality_violations(V0, V1, F, t, blend); use blend='linear' or "
        "'sqrt', or a metric-blending realization (lscm/arap) instead.",
    )
    return x, bad


def _interior_mask(F: np.ndarray, n: int) -> np.ndarray:
    from ._mesh import mesh_topology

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
    "angle_sums",
    "blended_lengths",
    "check_triangle_inequality",
    "corner_angles",
    "corner_lengths",
    "curvature",
    "edge_lengths",
    "face_lengths",
    "heron_areas",
    "intrinsic_cotangents",
    "intrinsic_laplacian",
    "triangle_inequality",
    "triangle_inequality_violations",
]
