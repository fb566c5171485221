r"""The intrinsic mesh of a frame blended by edge lengths (Sec. 5.2, Alg. 3, Fig. 3).

Edge-length blending (Eq. 15-17) gives every edge of the shared connectivity one length at time
`t`, so the frame is an *intrinsic* triangle mesh: compatible across faces (unlike the soup of
Alg. 1/2), but not necessarily flat, and, for logarithmic blending, not even a valid metric, since
`l0^(1-t) l1^t` may break the triangle inequality (Sec. 5.2; Fig. 3's Tutte example).

This module holds the intrinsic geometry shared by the BFF and CETM realizations (Alg. 5); the
blended lengths themselves, and Fig. 3's curvature of them, are in `jaxinterp.blend._lengths`.

- `edge_lengths(V, edges)`, `corner_lengths(l, face_edges)`;
- `corner_angles(lengths)`: the angles from the lengths alone, by the half-angle formula in an
  `atan2` form that is accurate for needles and extends continuously past degeneracy (an angle
  opposite a too-long edge is `pi`, the other two `0`, as in Springborn et al. 2008);
- `heron_areas`, `intrinsic_laplacian` (cotan weights from lengths, `-igl.cotmatrix_intrinsic`);
- `triangle_inequality(lengths)`: the faces whose lengths fail (or nearly fail) it;

Inside a realization (traced), a failing face is reported by `check_triangle_inequality` through
`equinox.error_if`: the frame raises at run time with a message containing "triangle
inequality", the first failing face and their number; no NaN mesh is ever returned.
"""

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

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


def safe_sqrt(x2: Array) -> Array:
    """`sqrt(x2)` for `x2 >= 0`, 0 for `x2 <= 0`, with a zero (not NaN) gradient at `x2 = 0`."""
    positive = x2 > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x2, 1.0)), 0.0)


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
    num = safe_sqrt(jnp.maximum(ga, 0) * jnp.maximum(gb, 0))
    den = safe_sqrt(s[..., None] * jnp.maximum(g, 0))
    return 2 * jnp.arctan2(num, den)


def heron_areas(lengths: Float[Array, "F 3"]) -> Float[Array, " F"]:
    """Face areas from lengths (Heron's formula, `sqrt(s (s-a)(s-b)(s-c))`; 0 past degeneracy)."""
    s, g = _gaps(lengths)
    return safe_sqrt(s * jnp.prod(jnp.maximum(g, 0), axis=-1))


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


__all__ = [
    "angle_sums",
    "check_triangle_inequality",
    "corner_angles",
    "corner_lengths",
    "edge_lengths",
    "face_lengths",
    "heron_areas",
    "intrinsic_cotangents",
    "intrinsic_laplacian",
    "triangle_inequality",
]
