r"""`PoseBlend`: frames of several poses of one mesh blended by weights (beyond the paper, Sec. 8).

The per-face blend and its bounds are those of `jaxinterp.blend._pose_kernel` (see its
docstring: the log-Euclidean metric blend, the angle rule, the linear and sqrt blends for
comparison). A frame's blended Jacobians make a triangle soup that any soup realization (LSCM,
ARAP, AEAP) turns into vertices, unchanged (an edge-length realization, BFF or CETM, takes the
poses' blended edge lengths instead: `_PoseFrame.blended_lengths`), and Baxter's method its own
several-pose form (`jaxinterp.realize._baxter.blend_poses`: the same stretch blends, the angles
of the rule below unwrapped along a face tree, a Poisson solve); then the global rigid motion,
the `Centroid` rule of `jaxinterp.realize._align` generalized: the realized shape is translated
so that its area-weighted centroid is `sum_i w_i c(P_i)`, and turned so that its best-fit
rotation relative to the reference is `sum_i w_i Theta_i` (`Theta_i` the rotation of pose `i`,
`Theta_r = 0`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ..blend._blend import Blend, check_blend, face_jacobians, singular_values
from ..blend._pose_kernel import blend_margin, blend_pose_jacobians, pose_angles
from ..geometry import check_pair, validate_faces
from ..geometry._connectivity import Connectivity, connectivity
from ..geometry._face_errors import error_if_faces
from ..geometry._intrinsic import edge_lengths
from ..geometry._scale import working_scale
from ..geometry._soup import soup_triangles
from ..realize import AbstractRealization, Baxter, realization, registry
from ..realize._align import (
    _centred_angle,
    _rotate,
    area_centroid,
    lumped_areas,
    rotation_angle,
)
from ..realize._baxter import blend_poses as baxter_blend_poses
from ..solve import _memory
from ..solve._checks import error_if

#: The weights of a call must sum to 1 to within this (absolute) tolerance.
WEIGHT_ATOL = 1e-9


class _PoseFrame(eqx.Module):
    """What a soup realization reads of an interpolator (`conn`, `V0`, `soup(t)`) and what an
    edge-length one does (`conn`, `V0`, `blended_lengths(t, pairs)`), for one weight row `w`."""

    V0: Array
    conn: Connectivity
    Jw: Array
    poses: Array
    w: Array
    blend: Blend = eqx.field(static=True)

    def soup(self, t) -> Array:
        return soup_triangles(self.V0, self.conn.F, self.Jw)

    def blended_lengths(self, t, pairs: Array) -> Array:
        """The pose blend of the lengths of the vertex `pairs` (Alg. 3 for several poses):
        `exp(sum_i w_i log l_i)` (`"log"`), `(sum_i w_i l_i^2)^(1/2)` (`"linear"`),
        `sum_i w_i l_i` (`"sqrt"`); with two poses and `w = (1 - t, t)`, Eq. (15)-(17)."""
        L = jax.vmap(edge_lengths, in_axes=(0, None))(self.poses, pairs)  # (P, E)
        if self.blend == "log":
            return jnp.exp(jnp.tensordot(self.w, jnp.log(L), 1))
        if self.blend == "linear":
            return jnp.sqrt(jnp.tensordot(self.w, L**2, 1))
        return jnp.tensordot(self.w, L, 1)


def blends_poses(cls: type[AbstractRealization]) -> bool:
    """Whether `PoseBlend` takes the realization class `cls`: a soup realization (per-face
    Jacobians), an edge-length one, or Baxter's (its several-pose form)."""
    return cls.realizes_soup or cls.blends_edge_lengths or issubclass(cls, Baxter)


def _as_poses(poses) -> np.ndarray | Array:
    if isinstance(poses, jax.core.Tracer) or (
        isinstance(poses, (list, tuple)) and any(isinstance(p, jax.core.Tracer) for p in poses)
    ):
        return jnp.stack([jnp.asarray(p, dtype=float) for p in poses])
    return np.stack([np.asarray(p, dtype=float) for p in poses])


class PoseBlend(eqx.Module):
    r"""Blends `P >= 2` poses of a planar mesh with weights, realized as one frame per weight row.

    See the module docstring for the blends, the bounds, the angle rule and the rigid motion.

    **Arguments:**

    - `poses`: `(P, V, 2)` (or a sequence of `(V, 2)`): the poses, sharing the faces `F`; no face
      flipped or degenerate in any pose relative to the reference.
    - `F`: faces `(F, 3)`, re-oriented counter-clockwise in the reference pose.
    - `reference`: the index of the reference pose (the domain of the metrics; results depend on
      it, as the two-pose method depends on which pose is the source).
    - `blend`: `"log"`, `"linear"` or `"sqrt"`.
    - `realize`: a soup realization (`AbstractRealization.realizes_soup`: `"lscm"`, `"arap"`,
      `"aeap"`), which realizes the soup of the blended Jacobians, or an edge-length one
      (`blends_edge_lengths`: `"bff"`, `"cetm"`), which realizes the pose blend of the edge
      lengths (`exp(sum_i w_i log l_i)` for `"log"`, `(sum_i w_i l_i^2)^(1/2)` for `"linear"`,
      `sum_i w_i l_i` for `"sqrt"`: Alg. 3 for several poses), or `"baxter"` (below); by its
      name in `jaxinterp.realize.registry()` or as the realization object with its options.
    - `check_memory`: as for `jaxinterp.Interpolator`.

    **Baxter** (`realize="baxter"`: Baxter et al. 2008 for several poses, a deformation-gradient
    blend as in MeshIK): per face `J_w = R(sum_i w_i theta_i) S_w`, `J_i = R(theta_i) S_i` the
    polar decompositions, with the stretch blend of `blend` (`"sqrt"`, Baxter's own:
    `S_w = sum_i w_i S_i`; `"log"`: `exp(sum_i w_i log S_i)`; `"linear"`:
    `(sum_i w_i S_i^2)^(1/2)`), the angles of the rule above at the root of a face tree and
    unwrapped along the tree from there (Baxter's rotation fix: neighbouring faces never differ
    by more than `pi`), realized by the area-weighted Poisson solve on the reference and placed
    by the same rigid motion. With two poses and `w = (1 - t, t)` it is
    `Interpolator(P_r, P_1, blend=blend, realize="baxter")(t)`. Bounds: with `"log"` the blended
    Jacobians keep both bounds of log blending (their stretch is the log blend's); with `"sqrt"`
    (Baxter's linear stretch blend) and `"linear"` there is no log bound: the area only grows
    (`log det` is concave, `log D_w >= sum_i w_i log D_i`) and `log K_w` may exceed
    `sum_i w_i log K_i`. The Poisson frame fits the blended Jacobians in least squares, so its
    own distortion meets a bound only approximately (as every realization's).

    Calling `pb(w)` with weights `(P,)` gives the frame `(V, 2)`; with `(B, P)` the `B` frames
    `(B, V, 2)` in one `vmap`-ed computation; `pb.solve(w)` also returns the solver statistics.
    Differentiable with respect to `w` and `poses`. Weights must be finite and sum to 1
    (`WEIGHT_ATOL`). Weights outside the simplex extrapolate: always defined for `"log"` (the
    bounds then need not hold); for `"linear"` and `"sqrt"` only where the blended metric or
    stretch stays positive definite at every face, else `ValueError` (concrete) or a run-time
    error (traced) naming the row and the first failing face.
    """

    poses: Float[Array, "P V 2"]
    conn: Connectivity
    reference: int = eqx.field(static=True)
    blend: Blend = eqx.field(static=True)
    realization: AbstractRealization
    check_memory: bool = eqx.field(static=True)

    def __init__(
        self,
        poses,
        F: Int[ArrayLike, "F 3"],
        reference: int = 0,
        blend: Blend = "log",
        realize: str | AbstractRealization = "lscm",
        *,
        check_memory: bool = True,
    ):
        self.blend = check_blend(blend)
        self.realization = realization(realize)
        if not blends_poses(type(self.realization)):
            classes = registry().items()
            names = tuple(n for n, cls in classes if cls.realizes_soup or cls.blends_edge_lengths)
            baxter = tuple(n for n, cls in classes if issubclass(cls, Baxter))
            raise ValueError(
                f"realize must be a soup or edge-length realization (one of {names}, or a"
                " realization whose class has realizes_soup or blends_edge_lengths) or Baxter's"
                f" {baxter}, got {type(self.realization).__name__}: pose blending gives one"
                " Jacobian per face or one length per edge"
            )
        self.check_memory = bool(check_memory)
        P = _as_poses(poses)
        if P.ndim != 3 or P.shape[0] < 2 or P.shape[-1] != 2:
            raise ValueError(f"poses must be (P, V, 2) with P >= 2, got shape {P.shape}")
        if not (isinstance(reference, (int, np.integer)) and 0 <= reference < P.shape[0]):
            raise ValueError(f"reference must be an index in [0, {P.shape[0]}), got {reference!r}")
        self.reference = int(reference)
        if isinstance(F, jax.core.Tracer):
            raise ValueError("F must be a concrete integer array (connectivity is static)")
        F = np.asarray(F)
        if isinstance(P, np.ndarray):
            if self.check_memory:
                _memory.check_interpolation_memory(
                    P.shape[1], F.shape[0], self.realization, n_frames=1
                )
            for i in range(P.shape[0]):
                _, _, F_i = check_pair(
                    P[self.reference], P[i], F, names=(f"poses[{reference}]", f"poses[{i}]")
                )
            F = F_i
        else:  # under a transformation: the connectivity is checked now (as for Interpolator)
            F = validate_faces(F, P.shape[1])
        self.conn = connectivity(np.asarray(F), P.shape[1])
        self.realization.check(self.conn)
        self.poses = jnp.asarray(P)

    @property
    def F(self) -> Int[Array, "F 3"]:
        """The faces, counter-clockwise in the reference pose."""
        return self.conn.F

    @property
    def n_poses(self) -> int:
        return self.poses.shape[0]

    def pose_jacobians(self) -> Float[Array, "P F 2 2"]:
        """The Jacobians `J_i` `(P, F, 2, 2)` of every pose relative to the reference
        (exactly the identity for the reference)."""
        ref = self.poses[self.reference]
        J = jax.vmap(face_jacobians, in_axes=(None, 0, None))(ref, self.poses, self.conn.F)
        return J.at[self.reference].set(jnp.eye(2, dtype=J.dtype))

    def pose_rotations(self) -> Float[Array, " P"]:
        """The global angles `Theta_i` `(P,)` of the poses relative to the reference."""
        ref, F = self.poses[self.reference], self.conn.F
        wts = lumped_areas(ref, F)
        Theta = jax.vmap(rotation_angle, in_axes=(0, None, None, None))(self.poses, ref, F, wts)
        return Theta.at[self.reference].set(0.0)

    def jacobians(self, w: Float[ArrayLike, " P"]) -> Float[Array, "F 2 2"]:
        """The blended Jacobians `J_w` `(F, 2, 2)` of one weight row."""
        J = self.pose_jacobians()
        theta = pose_angles(J, self.pose_rotations())
        return blend_pose_jacobians(J, jnp.asarray(w), theta, self.blend)

    def solve(self, w: Float[ArrayLike, "*B P"]):
        """The frame(s) at the weights `w` with solver statistics (a `jaxinterp.Frame`)."""
        w = _check_weights(self, w)
        if isinstance(w, np.ndarray):
            _check_defined(self, w)
            if self.check_memory and w.ndim == 2 and w.shape[0] > 1:
                _memory.check_interpolation_memory(
                    self.conn.n_vertices, self.conn.n_faces, self.realization, w.shape[0]
                )
        return _solve(self, w)

    def __call__(self, w: Float[ArrayLike, "*B P"]) -> Float[Array, "*B V 2"]:
        return PoseBlend.solve(self, w).vertices


def _check_weights(pb: PoseBlend, w) -> Array | np.ndarray:
    n = pb.n_poses
    if isinstance(w, jax.core.Tracer):
        w = jnp.asarray(w)
        if w.ndim not in (1, 2) or w.shape[-1] != n:
            raise ValueError(f"w must have shape ({n},) or (B, {n}), got {w.shape}")
        bad = ~jnp.all(jnp.isfinite(w)) | jnp.any(jnp.abs(jnp.sum(w, -1) - 1) > WEIGHT_ATOL)
        return error_if(w, bad, f"the weights w must be finite and sum to 1 (+-{WEIGHT_ATOL})")
    try:
        w = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"w must be an array of real weights, got {w!r}") from err
    return _check_concrete_weights(w, n)


def _check_concrete_weights(w: np.ndarray, n: int) -> np.ndarray:
    if w.ndim not in (1, 2) or w.shape[-1] != n:
        raise ValueError(f"w must have shape ({n},) or (B, {n}) (one weight a pose), got {w.shape}")
    rows = w.reshape(-1, n)
    bad = np.flatnonzero(~np.all(np.isfinite(rows), axis=1))
    if bad.size:
        raise ValueError(f"w must be finite; NaN or Inf in row(s) {bad[:5].tolist()}")
    sums = rows.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1) > WEIGHT_ATOL)
    if bad.size:
        raise ValueError(
            f"the weights of each row must sum to 1 (+-{WEIGHT_ATOL}); row {int(bad[0])} sums to"
            f" {sums[bad[0]]:.12g} ({bad.size} such row(s))"
        )
    return w


@eqx.filter_jit
def _margins(pb: PoseBlend, w: Array) -> Array:
    J = pb.pose_jacobians()
    return jax.vmap(blend_margin, in_axes=(None, 0, None))(J, w.reshape(-1, pb.n_poses), pb.blend)


def _check_defined(pb: PoseBlend, w: np.ndarray) -> None:
    """`ValueError` naming the row and the first face where a linear or sqrt blend is undefined."""
    if pb.blend == "log" or np.all(w >= 0) or isinstance(pb.poses, jax.core.Tracer):
        return
    margin = np.asarray(_margins(pb, jnp.asarray(w)))
    bad_rows = np.flatnonzero(np.any(margin <= 0, axis=1))
    if bad_rows.size:
        k = int(bad_rows[0])
        faces = np.flatnonzero(margin[k] <= 0)
        what = "metric" if pb.blend == "linear" else "stretch"
        raise ValueError(
            f"w (row {k}: {np.reshape(w, (-1, pb.n_poses))[k].tolist()}) is outside the weights"
            f" where {pb.blend} blending is defined: the blended {what} is not positive definite"
            f" on {faces.size} of the {pb.conn.n_faces} faces, the first being face"
            f" {int(faces[0])}; weights in the simplex (w >= 0) are always valid, and"
            " blend='log' is valid for every w"
        )


def _frame(pb: PoseBlend, w: Array):
    from .._interpolate import Frame

    F = pb.conn.F
    s = working_scale(pb.poses, pb.poses)
    poses = pb.poses / s
    ref = poses[pb.reference]
    J = pb.pose_jacobians()
    Theta = pb.pose_rotations()
    if pb.blend != "log":
        w = error_if_faces(
            w,
            blend_margin(J, w, pb.blend) <= 0,
            f"the weights are outside those where {pb.blend} blending is defined: the blended"
            " metric is not positive definite on {many} of the {n_faces} faces, the first being"
            " face {first}",
        )
    if isinstance(pb.realization, Baxter):
        X, stats = baxter_blend_poses(pb.realization, pb.conn, ref, J, w, Theta, pb.blend)
    else:
        Jw = blend_pose_jacobians(J, w, pose_angles(J, Theta), pb.blend)
        view = _PoseFrame(V0=ref, conn=pb.conn, Jw=Jw, poses=poses, w=w, blend=pb.blend)
        X, stats = pb.realization(view, jnp.zeros((), dtype=ref.dtype))
    centroids = jax.vmap(area_centroid, in_axes=(0, None))(poses, F)
    c = jnp.tensordot(w, centroids, 1)
    c_X = area_centroid(X, F)
    phi = _centred_angle(X - c_X, ref - area_centroid(ref, F), lumped_areas(ref, F))
    X = _rotate(X - c_X, jnp.dot(w, Theta) - phi) + c
    return Frame(vertices=X * s, stats=stats)


def _frames(pb: PoseBlend, w: Array | np.ndarray):
    w = jnp.asarray(w)
    if w.ndim == 1:
        return _frame(pb, w)
    return jax.vmap(_frame, in_axes=(None, 0))(pb, w)


_solve = eqx.filter_jit(_frames)


def _dist(x: Array, lo: Array, hi: Array) -> Array:
    return jnp.where(x < lo, x - lo, jnp.where(x > hi, x - hi, jnp.zeros_like(x)))


def pose_distortion_error(
    pb: PoseBlend, X: Float[ArrayLike, "V 2"], w: Float[ArrayLike, " P"] | None = None
) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    r"""Per-face distortion errors `(K_err, D_err)` of a frame `X` of `pb` (signed, log scale).

    With `K_i, D_i` the distortions of the reference -> pose `i` (`jaxinterp.distortion`) and
    `K_X, D_X` those of the reference -> `X`:

    - `w=None`, the hull bound (Eq. 5-6 for two poses):
      `K_err = Dist(ln K_X, [0, max_i ln K_i])`,
      `D_err = Dist(ln D_X, [min_i ln D_i, max_i ln D_i])`;
    - with the weights `w` of the frame, the weighted bound of log blending:
      `K_err = Dist(ln K_X, [0, sum_i w_i ln K_i])`, `D_err = ln D_X - sum_i w_i ln D_i`.
    """
    J = pb.pose_jacobians()
    s1, s2 = singular_values(J)
    lK, lD = jnp.log(s1 / s2), jnp.log(s1 * s2)
    ref = pb.poses[pb.reference]
    t1, t2 = singular_values(face_jacobians(ref, jnp.asarray(X), pb.conn.F))
    t2 = jnp.abs(t2)
    xK, xD = jnp.log(t1 / t2), jnp.log(t1 * t2)
    zero = jnp.zeros_like(xK)
    if w is None:
        return _dist(xK, zero, jnp.max(lK, 0)), _dist(xD, jnp.min(lD, 0), jnp.max(lD, 0))
    w = jnp.asarray(w)
    return _dist(xK, zero, jnp.tensordot(w, lK, 1)), xD - jnp.tensordot(w, lD, 1)


__all__ = ["WEIGHT_ATOL", "PoseBlend", "pose_distortion_error"]
