r"""Blending several poses of one mesh with the bounds of log blending (beyond the paper, Sec. 8).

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

**Complex form** (see `jaxinterp._blend`). With `J z = a z + b conj(z)` and `x = |b| / |a|`,

    log S = l I + B,   l = log(det J) / 2,   B z = beta conj(z),
    beta = (atanh(x) / x) b conj(a) / |a|^2,   log K = 2 |beta|,   log D = 2 l,

and `exp(l I + B) z = e^l (cosh|beta| z + sinh|beta| / |beta| beta conj(z))`. The log blend is
the weighted sum of `(l, beta, theta)`; `atanh(x)/x`, `cosh(sqrt y)` and `sinh(sqrt y)/sqrt y`
are evaluated as functions of `x^2`, `y = |beta|^2` (series below a threshold), so values and
gradients are finite at similarities.

**Angles.** The rotation of pose `i` as a whole is `Theta_i = phi(P_i)`, the weighted best-fit
rotation angle relative to the reference (`jaxinterp._align.rotation_angle`), in `(-pi, pi]`
(`Theta_r = 0`). Each face's angle is unwrapped to the representative nearest its pose's angle:
`theta_if = Theta_i + wrap(arg a_if - Theta_i)`, `wrap` into `[-pi, pi]`. The same rule, for
every pose, relative to the same reference: consistent across poses and faces, and for two
poses the total rotation `theta` of the `Centroid` rule.

**Global rigid motion** (the `Centroid` rule of `jaxinterp._align` generalized): the realized
shape `X` is translated so that its area-weighted centroid is `sum_i w_i c(P_i)`, and turned
so that its best-fit rotation relative to the reference is `sum_i w_i Theta_i`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import _memory
from ._align import _rotate, area_centroid, lumped_areas, rotation_angle
from ._blend import Blend, check_blend, face_jacobians, singular_values
from ._connectivity import Connectivity, connectivity
from ._face_errors import error_if_faces
from ._local_global import LocalGlobal
from ._lscm import LSCM
from ._mesh import check_pair, validate_faces
from ._realization import AbstractRealization, realization
from ._scale import working_scale
from ._soup import soup_triangles

#: Below this squared argument the series branches are used (truncation error below 1e-24).
_SERIES = 1e-6
#: The weights of a call must sum to 1 to within this (absolute) tolerance.
WEIGHT_ATOL = 1e-9


def _safe_sqrt(x2: Array) -> Array:
    positive = x2 > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x2, 1.0)), 0.0)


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
        l = 0.5 * (jnp.log(a2) + jnp.log1p(-x2))
        k = _atanh_over(x2) / am
        l_w, be_re, be_im = wsum(l), wsum(k * s_re), wsum(k * s_im)
        c, sc = _cosh_sinhc(be_re**2 + be_im**2)
        e = jnp.exp(l_w)
        p, q_re, q_im = e * c, e * sc * be_re, e * sc * be_im
    elif blend == "sqrt":
        p, q_re, q_im = wsum(am), wsum(s_re), wsum(s_im)
    else:  # the metric g = S^2: g z = (p^2 + |s|^2) z + 2 p s conj(z); its square root
        P, Q_re, Q_im = wsum(a2 + s_re**2 + s_im**2), wsum(2 * am * s_re), wsum(2 * am * s_im)
        r = _safe_sqrt(P**2 - Q_re**2 - Q_im**2)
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


class _PoseFrame(eqx.Module):
    """What a soup realization reads of an interpolator: `conn`, `V0`, `soup(t)`."""

    V0: Array
    conn: Connectivity
    Jw: Array

    def soup(self, t) -> Array:
        return soup_triangles(self.V0, self.conn.F, self.Jw)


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
    - `realize`: a soup realization: `"lscm"`, `"arap"`, `"aeap"`, or a `jaxinterp.LSCM` /
      `jaxinterp.LocalGlobal` with its options.
    - `check_memory`: as for `jaxinterp.Interpolator`.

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
        if not isinstance(self.realization, (LSCM, LocalGlobal)):
            raise ValueError(
                "realize must be a soup realization ('lscm', 'arap', 'aeap', or a jaxinterp.LSCM"
                f" / jaxinterp.LocalGlobal), got {type(self.realization).__name__}: pose blending"
                " gives one Jacobian per face"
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
                    P.shape[1], F.shape[0], self.realization, n_frames=P.shape[0]
                )
            for i in range(P.shape[0]):
                _, _, F_i = check_pair(
                    P[self.reference], P[i], F, names=(f"poses[{reference}]", f"poses[{i}]")
                )
            F = F_i
        else:  # under a transformation: the connectivity is checked now (as for Interpolator)
            F = validate_faces(F, P.shape[1])
        self.conn = connectivity(np.asarray(F), P.shape[1])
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
        return eqx.error_if(w, bad, f"the weights w must be finite and sum to 1 (+-{WEIGHT_ATOL})")
    try:
        w = np.asarray(w, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"w must be an array of real weights, got {w!r}") from err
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
    from ._interpolate import Frame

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
    Jw = blend_pose_jacobians(J, w, pose_angles(J, Theta), pb.blend)
    view = _PoseFrame(V0=ref, conn=pb.conn, Jw=Jw)
    X, stats = pb.realization(view, jnp.zeros((), dtype=ref.dtype))
    centroids = jax.vmap(area_centroid, in_axes=(0, None))(poses, F)
    c = jnp.tensordot(w, centroids, 1)
    phi = rotation_angle(X, ref, F, lumped_areas(ref, F))
    X = _rotate(X - area_centroid(X, F), jnp.dot(w, Theta) - phi) + c
    return Frame(vertices=X * s, stats=stats)


def _frames(pb: PoseBlend, w: Array):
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
      `K_err = Dist(ln K_X, [0, max_i ln K_i])`, `D_err = Dist(ln D_X, [min_i ln D_i, max_i ln D_i])`;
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


__all__ = [
    "PoseBlend",
    "blend_margin",
    "blend_pose_jacobians",
    "pose_angles",
    "pose_distortion_error",
]
