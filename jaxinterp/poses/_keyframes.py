r"""Keyframe animation through several poses: the paper's method key to key, or a cubic B-spline.

`Keyframes(poses, times, F, spline=...)` is called with times `t` in seconds:

- `"piecewise"`: between consecutive keys `k, k+1` the two-pose interpolation of the paper
  (`jaxinterp.Interpolator(P_k, P_k+1)`, Alg. 4/5) at the local time
  `s = (t - t_k) / (t_k+1 - t_k)`: the frames pass through the keys (Lagrange property) and the
  motion is C0 there (each segment has its own source as reference). Every bound of the
  two-pose method holds on each segment, relative to its source.
- `"bspline"`: the pose blend of `jaxinterp.PoseBlend` (reference `reference`) with the
  weights `w_i(t) = N_i,p(t)` of a clamped B-spline of degree `p = min(3, K - 1)` over the `K`
  keys, the poses its control points in log-metric and angle space. The weights are
  non-negative and sum to one, so with log blending `log D_w = sum w_i log D_i` and
  `log K_w <= sum w_i log K_i` at every `t` and face. The motion is C2 (for `K <= 4` a single
  Bezier segment, polynomial in `t`); it starts at the first key and ends at the last, and
  approximates the inner keys (it does not pass through them).

Knots of the B-spline (`knots=`): `"times"` (default), de Boor's averaging of the key times,
`u_(j+p) = (t_j + ... + t_(j+p-1)) / p`, so that key `k` has most weight near `t_k`;
`"uniform"`, equally spaced in `[t_0, t_(K-1)]`; `"chordal"`, the averaging of the chordal
parameters (the area-weighted RMS distance between consecutive poses, cumulated and mapped
onto `[t_0, t_(K-1)]`). Times outside `[t_0, t_(K-1)]` hold the end frames (both splines).
Frames are batched (a 1-D `t`) and differentiable with respect to `t`, `times` and `poses`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._interpolate import Frame, Interpolator
from ..blend._blend import Blend
from ..realize import AbstractRealization
from ..realize._align import lumped_areas
from ..solve._checks import error_if
from ._pose_blend import PoseBlend

SPLINES = ("bspline", "piecewise")
KNOTS = ("times", "uniform", "chordal")


def _safe_div(x: Array, d: Array) -> Array:
    ok = d > 0
    return jnp.where(ok, x / jnp.where(ok, d, 1.0), 0.0)


def bspline_knots(
    tau: Float[ArrayLike, " K"], degree: int, kind: str = "times"
) -> Float[Array, " K+degree+1"]:
    """The clamped knot vector `(K + degree + 1,)` of a B-spline over parameters `tau` `(K,)`
    (increasing): `degree + 1` copies of each end and the inner knots by `kind` (`"times"`:
    de Boor's averaging of `tau`; `"uniform"`: equally spaced)."""
    tau = jnp.asarray(tau)
    K, p = tau.shape[0], degree
    a, b = tau[0], tau[-1]
    n_inner = K - p - 1
    if kind == "uniform":
        inner = a + (b - a) * jnp.arange(1, n_inner + 1, dtype=tau.dtype) / (K - p)
    else:
        means = [jnp.mean(tau[j : j + p]) for j in range(1, n_inner + 1)]
        inner = jnp.stack(means) if means else tau[:0]
    return jnp.concatenate([jnp.full(p + 1, a), inner, jnp.full(p + 1, b)])


def bspline_weights(
    t: Float[ArrayLike, ""], knots: Float[ArrayLike, " M"], degree: int
) -> Float[Array, " K"]:
    r"""The B-spline basis `N_i,p(t)` `(K,)`, `K = M - degree - 1`, by the Cox-de Boor recursion.

    `t` is clamped to the knots' range; the last span is closed on the right, so the weights
    sum to one on all of it. Non-negative; differentiable with respect to `t` and the knots
    (`0/0` terms of repeated knots are zero).
    """
    U = jnp.asarray(knots)
    t = jnp.clip(jnp.asarray(t, dtype=U.dtype), U[0], U[-1])
    M, p = U.shape[0], degree
    K = M - p - 1
    span = jnp.clip(jnp.searchsorted(U, t, side="right") - 1, p, K - 1)
    N = jax.nn.one_hot(span, M - 1, dtype=U.dtype)
    for d in range(1, p + 1):
        left = _safe_div(t - U[: M - d - 1], U[d : M - 1] - U[: M - d - 1]) * N[:-1]
        right = _safe_div(U[d + 1 :] - t, U[d + 1 :] - U[1 : M - d]) * N[1:]
        N = left + right
    return N


def _check_times(times, n: int) -> Array | np.ndarray:
    if isinstance(times, jax.core.Tracer):
        times = jnp.asarray(times)
        if times.shape != (n,):
            raise ValueError(f"times must have shape ({n},) (one a key), got {times.shape}")
        return error_if(
            times, ~jnp.all(jnp.diff(times) > 0), "times must increase strictly (traced)"
        )
    arr = np.asarray(times, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"times must have shape ({n},) (one a key), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"times must be finite, got {arr.tolist()}")
    bad = np.flatnonzero(np.diff(arr) <= 0)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"times must increase strictly; times[{k}] = {arr[k]:g} >= times[{k + 1}] ="
            f" {arr[k + 1]:g}"
        )
    return arr


class Keyframes(eqx.Module):
    r"""Animates a planar mesh through keyframe poses at given times (see the module docstring).

    **Arguments:**

    - `poses`: `(K, V, 2)` (or a sequence of `(V, 2)`), `K >= 2` poses of one mesh.
    - `times`: `(K,)` strictly increasing key times, in seconds.
    - `F`: faces `(F, 3)`.
    - `spline`: `"bspline"` (C2, bounds of log blending at every `t`) or `"piecewise"`
      (the paper's method key to key, through the keys).
    - `blend`: `"log"`, `"linear"` or `"sqrt"` (the blend of each segment, or of the poses).
    - `realize`: as for `jaxinterp.Interpolator` (`"piecewise"`) or `jaxinterp.PoseBlend`
      (`"bspline"`: a soup or edge-length realization).
    - `knots`: `"times"`, `"uniform"` or `"chordal"` (`"bspline"` only).
    - `reference`: the reference pose of the B-spline's pose blend.

    `kf(t)` gives the frame `(V, 2)` at a scalar `t`, or `(T, V, 2)` for a 1-D `t`;
    `kf.solve(t)` also returns the solver statistics; `kf.weights(t)` the pose weights
    `(K,)` or `(T, K)` of the B-spline.
    """

    times: Float[Array, " K"]
    spline: str = eqx.field(static=True)
    knots: str = eqx.field(static=True)
    degree: int = eqx.field(static=True)
    blend: PoseBlend | None
    segments: tuple[Interpolator, ...]

    def __init__(
        self,
        poses,
        times: Float[ArrayLike, " K"],
        F: Int[ArrayLike, "F 3"],
        spline: str = "bspline",
        blend: Blend = "log",
        realize: str | AbstractRealization = "lscm",
        *,
        knots: str = "times",
        reference: int = 0,
        check_memory: bool = True,
    ):
        if spline not in SPLINES:
            raise ValueError(f"spline must be one of {SPLINES}, got {spline!r}")
        if knots not in KNOTS:
            raise ValueError(f"knots must be one of {KNOTS}, got {knots!r}")
        n = len(poses)
        if n < 2:
            raise ValueError(f"Keyframes needs at least 2 poses, got {n}")
        self.times = jnp.asarray(_check_times(times, n))
        self.spline, self.knots, self.degree = spline, knots, min(3, n - 1)
        if spline == "bspline":
            self.blend = PoseBlend(poses, F, reference, blend, realize, check_memory=check_memory)
            self.segments = ()
        else:
            self.blend = None
            self.segments = tuple(
                Interpolator(poses[k], poses[k + 1], F, blend, realize, check_memory=check_memory)
                for k in range(n - 1)
            )

    @property
    def n_keys(self) -> int:
        return self.times.shape[0]

    def knot_vector(self) -> Float[Array, " M"]:
        """The clamped knot vector of the B-spline, in seconds."""
        tau = self.times
        if self.knots == "chordal":
            assert self.blend is not None  # noqa: S101 -- internal: the bspline's knots
            P, F = self.blend.poses, self.blend.conn.F
            m = lumped_areas(P[self.blend.reference], F)
            d = jnp.sqrt(jnp.sum(m[:, None] * jnp.diff(P, axis=0) ** 2, axis=(1, 2)) / jnp.sum(m))
            c = jnp.concatenate([jnp.zeros(1, dtype=d.dtype), jnp.cumsum(d)])
            tau = tau[0] + (tau[-1] - tau[0]) * c / c[-1]
        kind = "uniform" if self.knots == "uniform" else "times"
        return bspline_knots(tau, self.degree, kind)

    def weights(self, t: Float[ArrayLike, "*T"]) -> Float[Array, "*T K"]:
        """The B-spline weights of the poses at `t` (`"bspline"`; for `"piecewise"` the hat
        functions of the segments' local times, for reference)."""
        t = jnp.asarray(t, dtype=self.times.dtype)
        if self.spline == "piecewise":
            U = jnp.concatenate([self.times[:1], self.times, self.times[-1:]])
            f = lambda s: bspline_weights(s, U, 1)
        else:
            U = self.knot_vector()
            f = lambda s: bspline_weights(s, U, self.degree)
        return f(t) if t.ndim == 0 else jax.vmap(f)(t)

    def solve(self, t: Float[ArrayLike, "*T"]) -> Frame:
        """The frame(s) at `t` (seconds) with the solver statistics."""
        traced = isinstance(t, jax.core.Tracer) or isinstance(self.times, jax.core.Tracer)
        if not traced:
            t = np.asarray(t, dtype=float)
            if t.ndim > 1 or not np.all(np.isfinite(t)):
                raise ValueError(f"t must be a finite scalar or 1-D array, got {t!r}")
        if self.spline == "bspline":
            assert self.blend is not None  # noqa: S101 -- set for "bspline"
            if traced:
                return PoseBlend.solve(self.blend, self.weights(t))
            w = np.asarray(_weights(self, jnp.asarray(t)))
            return PoseBlend.solve(self.blend, w / w.sum(-1, keepdims=True))
        if traced:
            return _piecewise(self, jnp.asarray(t))
        return _piecewise_concrete(self, np.asarray(t))

    def __call__(self, t: Float[ArrayLike, "*T"]) -> Float[Array, "*T V 2"]:
        return Keyframes.solve(self, t).vertices


@eqx.filter_jit
def _weights(kf: Keyframes, t: Array) -> Array:
    return kf.weights(t)


def _segment(times: Array, t: Array) -> tuple[Array, Array]:
    """The segment `k` of `t` (`t_k <= t < t_k+1`, the last one closed) and the local time."""
    n = times.shape[0] - 1
    t = jnp.clip(t, times[0], times[-1])
    k = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, n - 1)
    s = (t - times[k]) / (times[k + 1] - times[k])
    return k, s


def _piecewise_frame(kf: Keyframes, t: Array) -> Frame:
    k, s = _segment(kf.times, t)
    branches = [lambda s, seg=seg: Interpolator.solve(seg, s) for seg in kf.segments]
    return jax.lax.switch(k, branches, s)


def _piecewise(kf: Keyframes, t: Array) -> Frame:
    if t.ndim == 0:
        return _piecewise_frame(kf, t)
    return jax.vmap(_piecewise_frame, in_axes=(None, 0))(kf, t)


def _piecewise_concrete(kf: Keyframes, t: np.ndarray) -> Frame:
    """The frames of concrete times: each segment's frames in one batched call of its own."""
    times = np.asarray(kf.times)
    n = times.shape[0] - 1
    ts = np.clip(t.reshape(-1), times[0], times[-1])
    k = np.clip(np.searchsorted(times, ts, side="right") - 1, 0, n - 1)
    s = (ts - times[k]) / (times[k + 1] - times[k])
    parts, where = [], []
    for j in np.unique(k):
        idx = np.flatnonzero(k == j)
        parts.append(Interpolator.solve(kf.segments[j], s[idx]))
        where.append(idx)
    order = np.argsort(np.concatenate(where))
    frame = jax.tree.map(lambda *xs: jnp.concatenate(xs)[order], *parts)
    if t.ndim == 0:
        frame = jax.tree.map(lambda x: x[0], frame)
    return frame


__all__ = ["KNOTS", "SPLINES", "Keyframes", "bspline_knots", "bspline_weights"]
