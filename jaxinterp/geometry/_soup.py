r"""The per-face triangle soup of a blended frame (Alg. 4, lines 1-8; Fig. 4)."""

from jaxtyping import Array, Float, Int


def soup_triangles(
    V0: Float[Array, "V 2"], F: Int[Array, "F 3"], Jt: Float[Array, "F 2 2"]
) -> Float[Array, "F 3 2"]:
    r"""The triangles `J_f(t) (p_c - p_0)` of every face, each with its first corner at the origin.

    Alg. 4 builds the soup from the blended half edges `E_t(f, i) = J_f(t) e_i`; the triangle
    `[0, E_t(f, 2), -E_t(f, 1)]` of line 8 is this one. Adjacent soup triangles need not agree on
    their shared edge: the embedding is broken, not the connectivity.

    **Arguments:**

    - `V0`: source vertices `(V, 2)`.
    - `F`: faces `(F, 3)`, counter-clockwise in `V0`.
    - `Jt`: blended Jacobians `(F, 2, 2)` (`jaxinterp.blend_jacobians`).

    **Returns:** the soup triangles, shape `(F, 3, 2)`.
    """
    P = V0[F]
    P = P - P[:, :1]
    # J P written out: XLA's CPU dot_general is slow on 2x2 blocks, above all under `vmap`.
    return Jt[:, None, :, 0] * P[:, :, None, 0] + Jt[:, None, :, 1] * P[:, :, None, 1]


def triangle_areas(P: Float[Array, "F 3 2"]) -> Float[Array, " F"]:
    """Signed areas of triangles `(F, 3, 2)` (positive when counter-clockwise)."""
    e1 = P[:, 1] - P[:, 0]
    e2 = P[:, 2] - P[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
