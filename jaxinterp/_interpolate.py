r"""The interpolation of Alg. 4 and Alg. 5 as one differentiable JAX computation.

`Interpolator(V0, V1, F, blend, realize)` validates the pair and precomputes everything that does
not depend on `t` (connectivity, boundary, pins, the per-face Jacobians `J_f`). Calling it with a
time `t` runs

    J_f -> J_f(t) (Alg. 2) -> soup triangles -> Delta_cor(t) -> realization -> global similarity,

or, for the edge-length realizations, the blended edge lengths of Alg. 3 -> realization. The call
is `jit`-compiled; an array of times is one `vmap`-ed computation (which an eager call on the
CPU runs on chunks of the frames in parallel threads: `_in_chunks`); everything is differentiable
with respect to `t`, `V0` and `V1` (`jax.grad` of a function that builds the interpolator from
them, or `equinox.filter_grad` with respect to the interpolator itself).

Two guards surround the computation:

- *Scale.* Each frame is solved in working units, `V0 / s` and `V1 / s` with `s` a power of two
  (`jaxinterp._scale.working_scale`: 1 for coordinates of magnitude `2^-64 .. 2^64`), and
  multiplied back by `s`. The interpolation is scale-equivariant and the division exact, so the
  frame is unchanged; but areas, energies and the alignment's sums (of degree up to 4 in the
  coordinates) can no longer overflow or underflow, for any finite input.
- *Extrapolation.* Linear and square-root blending are defined only while the blended quantity
  `(1 - t) + t x` stays positive for every ratio `x` of the frame: `x = s^2` (linear) or `s`
  (sqrt) for the singular values `s` of the Jacobians `J_f`, or `x = (l1/l0)^2` or `l1/l0` for
  the edge-length realizations. That holds for `t` in [0, 1] and, beyond, in the open interval
  `(t_min, t_max)` of `Interpolator.t_range()`, with `t_max = 1 / (1 - min x)` (when `min x < 1`)
  and `t_min = 1 / (1 - max x)` (when `max x > 1`). A concrete `t` outside it raises `ValueError`
  when called; a traced one raises at run time through `equinox.branched_error_if`, naming `t`,
  the blend, the number of faces and the first face that fails.
"""

import functools
import logging
import warnings
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .blend._blend import Blend, blend_jacobians, check_blend, face_jacobians, singular_values
from .blend._extrapolation import LOG_EDGE_QUANTITY, LOG_QUANTITY, log_face_bounds
from .geometry import Mesh, check_pair, check_same_faces, validate_faces
from .geometry._connectivity import Connectivity, connectivity
from .geometry._face_errors import error_if_faces
from .geometry._intrinsic import edge_lengths
from .geometry._scale import working_scale
from .geometry._soup import soup_triangles, triangle_areas
from .realize import AbstractRealization, realization
from .realize._align import AbstractAlignment, Anchors, Centroid
from .solve import _memory
from .solve._host_solve import host_threads, thread_pool
from .solve._linear_solve import Cholesky


class Frame(eqx.Module):
    """One interpolated frame (or a batch of them) with its solver statistics.

    **Fields:** `vertices` `(V, 2)` (or `(T, V, 2)`), and `stats`, a dict of arrays (one value
    per frame) such as `"cg_steps"`, `"iterations"`, `"energy"`, `"converged"`.
    """

    vertices: Float[Array, "*T V 2"]
    stats: dict[str, Array]


_X64_HINT = (
    "enable float64 with jax.config.update('jax_enable_x64', True) at the start of the program,"
    " before any array is created"
)


def _check_precision(realize: AbstractRealization) -> None:
    """Refuses, or warns about, float32 (JAX without `jax_enable_x64`) for the realizations that
    do not support it yet (`AbstractRealization.supports_float32`: LSCM and Baxter with the host
    solver do): with the host solver their iterations cannot reach their float64 tolerances
    (`ValueError` naming the realization), and other solves lose digits (`UserWarning`)."""
    if jax.config.read("jax_enable_x64") or realize.supports_float32():
        return
    solvers = realize.solvers()
    name = type(realize).__name__
    if any(isinstance(s, Cholesky) for s in solvers):
        raise ValueError(
            f"float32 is not supported by realize={name} with the host solver"
            " (jaxinterp.Cholesky, the CPU default; its solves fail in float32): " + _X64_HINT
        )
    warnings.warn(
        f"float32: realize={name} runs in float32, which jaxinterp does not support yet (frames"
        " lose digits: BFF's frame at t = 0 is about 1e-3 off the source); " + _X64_HINT,
        UserWarning,
        stacklevel=3,
    )


def _is_traced(*xs) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def _check_time(t: ArrayLike) -> Array | np.ndarray:
    """A real scalar or 1-D array of times; NaN and other shapes raise `ValueError`."""
    if _is_traced(t):
        t = jnp.asarray(t)
        if t.ndim > 1:
            raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {t.shape}")
        if not jnp.issubdtype(t.dtype, jnp.floating):
            t = t.astype(float)
        return eqx.error_if(t, ~jnp.all(jnp.isfinite(t)), "t must be finite (got NaN or Inf)")
    try:
        raw = np.asarray(t)
        if raw.dtype.kind not in "biuf":  # strings ("0.5"), objects, complex numbers, None
            raise TypeError(f"t of dtype {raw.dtype}")
        arr = raw.astype(float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"t must be a real number or a 1-D array of them, got {t!r}") from err
    if arr.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr.ravel()))
    if bad.size:
        raise ValueError(f"t must be finite; NaN or Inf at index {bad[:5].tolist()}")
    return arr  # NumPy: `jax.jit` takes it as it is (`jnp.asarray` would cost a dispatch)


class Interpolator(eqx.Module):
    r"""Interpolates between two poses `V0` and `V1` of a planar mesh with faces `F`.

    **Arguments:**

    - `V0`, `V1`: source and target vertices `(V, 2)`, or `jaxinterp.Mesh` objects; the same
      faces, no face flipped or degenerate in the target (its Jacobian has no logarithm).
    - `F`: faces `(F, 3)`; re-oriented counter-clockwise with respect to `V0`. Optional when
      `V0` or `V1` is a `Mesh` (its faces; faces given twice must be equal).
    - `blend`: `"log"` (Eq. 3, 12, 16), `"linear"` (Eq. 2, 13, 15) or `"sqrt"` (Eq. 4, 14, 17).
    - `realize`: `"lscm"`, `"arap"`, `"aeap"`, `"baxter"`, `"bff"`, `"cetm"`, or a realization
      object with its options (e.g. `jaxinterp.LSCM(solver=jaxinterp.CG(rtol=1e-12))`).
    - `align`: the global rigid motion, `jaxinterp.Centroid()` (default: the area-weighted
      centroid moves linearly and the best-fit rotation turns by `t theta`) or
      `jaxinterp.Anchors(vertex, edge)`.
    - `check_memory`: refuse, with `jaxinterp._memory.InsufficientMemoryError` (a `ValueError`
      and a `MemoryError`) giving the estimate and the memory available, a mesh whose
      interpolation would not fit in the available memory: checked when the interpolator is built
      from concrete inputs (one frame) and when a batch of `T > 1` times is solved in one call
      (`T` frames), before anything large is allocated (`jaxinterp._memory.estimate_memory`, a
      rough model of the CPU process's peak memory). The environment variable
      `JAXINTERP_MEMORY_LIMIT` sets the memory taken as available (`"2G"`, `"500M"`,
      `"1.5e9"` bytes; default: `MemAvailable` in `/proc/meminfo`), or turns the check off
      (`"off"`). `False` skips the check.

    Calling `interp(t)` gives the frame `(V, 2)` for a scalar `t`, or `(T, V, 2)` for `T` times
    in one batched computation; `interp.solve(t)` also returns the solver statistics. `t`
    outside [0, 1] extrapolates: log blending for every `t`, linear and square-root blending in
    the open interval `interp.t_range()` (while the blended singular values, or edge lengths,
    stay positive); outside it a concrete `t` raises `ValueError` and a traced one a run-time
    error, both naming `t`, the blend and the first failing face.

    Any finite scale of the inputs works: the frame of `(s V0, s V1)` is `s` times that of
    `(V0, V1)` (see the module docstring; the solver statistics, e.g. energies, are those of the
    working units `V / working_scale(V0, V1)`, the user's units for every ordinary mesh).

    Use float64 (`jax.config.update("jax_enable_x64", True)`) for reference precision.
    """

    V0: Float[Array, "V 2"]
    V1: Float[Array, "V 2"]
    J: Float[Array, "F 2 2"]
    conn: Connectivity
    blend: Blend = eqx.field(static=True)
    realization: AbstractRealization
    align: AbstractAlignment
    check_memory: bool = eqx.field(static=True)

    def __init__(
        self,
        V0: Float[ArrayLike, "V 2"] | Mesh,
        V1: Float[ArrayLike, "V 2"] | Mesh,
        F: Int[ArrayLike, "F 3"] | None = None,
        blend: Blend = "log",
        realize: str | AbstractRealization = "lscm",
        align: AbstractAlignment | None = None,
        *,
        check_memory: bool = True,
    ):
        V0, V1, F = _unpack_meshes(V0, V1, F)
        self.blend = check_blend(blend)
        self.realization = realization(realize)
        _check_precision(self.realization)
        self.check_memory = bool(check_memory)
        if self.check_memory and not _is_traced(V0, V1) and np.ndim(V0) == np.ndim(F) == 2:
            # From the shapes alone, before the validation allocates anything of the mesh's size.
            _memory.check_interpolation_memory(
                np.shape(V0)[0], np.shape(F)[0], self.realization, n_frames=1
            )
        if _is_traced(V0, V1):
            # Under a transformation: the connectivity is checked now, the geometry at run time.
            F = validate_faces(np.asarray(F), np.shape(V0)[0])
            V0, V1 = jnp.asarray(V0, dtype=float), jnp.asarray(V1, dtype=float)
            if V0.shape != V1.shape or V0.shape[-1] != 2:
                raise ValueError(f"V0 {V0.shape} and V1 {V1.shape} must both be (V, 2)")
            s = working_scale(V0, V1)
            a0 = triangle_areas(V0[F] / s)
            a1 = triangle_areas(V1[F] / s)
            V1 = eqx.error_if(
                V1,
                jnp.any(a0 <= 0) | jnp.any(a1 <= 0),
                "a face is clockwise or degenerate in V0 or flipped or degenerate in V1",
            )
        else:
            V0, V1, F = check_pair(np.asarray(V0), np.asarray(V1), np.asarray(F))
        self.conn = connectivity(np.asarray(F), np.shape(V0)[0], V0)
        self.realization.check(self.conn)
        if isinstance(align, Anchors):
            n = self.conn.n_vertices
            idx = [align.vertex, *align.edge]
            if not all(0 <= i < n for i in idx) or align.edge[0] == align.edge[1]:
                raise ValueError(f"Anchors indices {idx} must be distinct vertices in [0, {n})")
        self.align = Centroid() if align is None else align
        self.V0 = jnp.asarray(V0)
        self.V1 = jnp.asarray(V1)
        self.J = face_jacobians(self.V0, self.V1, self.conn.F)

    def __hash__(self) -> int:
        # By identity, so that an interpolator is a valid callable for `jax.jit(interp)` (JAX keys
        # its compiled functions by the callable; Equinox's hash of the fields fails on arrays).
        return id(self)

    @property
    def F(self) -> Int[Array, "F 3"]:
        """The faces, counter-clockwise in `V0`."""
        return self.conn.F

    def jacobians(self, t: Float[ArrayLike, ""]) -> Float[Array, "F 2 2"]:
        """The blended Jacobians `J_f(t)` of Alg. 2."""
        return blend_jacobians(self.J, t, self.blend)

    def soup(self, t: Float[ArrayLike, ""]) -> Float[Array, "F 3 2"]:
        """The soup triangles at `t` (Alg. 4, lines 1-8)."""
        return soup_triangles(self.V0, self.conn.F, self.jacobians(t))

    def t_range(self) -> tuple[Float[ArrayLike, ""], Float[ArrayLike, ""]]:
        r"""The open interval `(t_min, t_max)` of the times at which the blend is defined.

        `(-inf, inf)` for log blending. For linear and square-root blending, the blended
        quantity `(1 - t) + t x` must stay positive for every ratio `x` of the mesh (`s^2` or `s`,
        the singular values `s` of the Jacobians `J_f`; `(l1/l0)^2` or `l1/l0` of the edges for
        the edge-length realizations `bff` and `cetm`), so

            t_max = 1 / (1 - min x)  if min x < 1, else inf;
            t_min = 1 / (1 - max x)  if max x > 1, else -inf.

        For log blending, valid for every `t` in exact arithmetic, the range is where float64
        still represents the soup, measured from the nearer end: below 0 from the source, past
        1 from the target, by the smallest over the faces of `ln(q_f / 1e-12) / ln K_f` (a soup
        triangle of anisotropy `K_f^|t|` stays non-degenerate, `q_f` the end's `|area| /
        longest edge^2`) and `64 ln 2 / |ln s|` (every blended singular value `s^t`, or
        edge-length ratio `(l1/l0)^t` for `bff` and `cetm`, within `2^+-64` of the end's); see
        `jaxinterp._extrapolation`.

        The interval contains [0, 1]. (For `bff` and `cetm` a frame inside it may still fail the
        triangle inequality.) Python floats for a concrete interpolator, arrays under a trace.
        """
        lo, hi = _t_range(self)
        if _is_traced(lo, hi):
            return lo, hi
        return float(lo), float(hi)

    def solve(self, t: Float[ArrayLike, "*T"], *, devices=None) -> Frame:
        """The frame(s) at `t` with solver statistics; see the class docstring.

        With `devices` (a sequence of `jax.Device`, or `"all"` for `jax.devices()`), the frames
        of a 1-D `t` are sharded over the devices: a 1-D `jax.sharding.Mesh` over the frame axis
        and `jax.shard_map`, each device solving its share of the frames (the times are padded to
        a multiple of the device count). The result is the same as on one device.

        **Raises:** `ValueError` for a `t` that is not finite, not a scalar or 1-D, or (when
        concrete) outside `t_range()`; `InsufficientMemoryError` (a `ValueError`) when the `T`
        frames of a 1-D `t` would not fit in memory (see `check_memory` in the class docstring).
        """
        t = _check_time(t)
        if not _is_traced(t):
            _check_extrapolation(self, np.asarray(t))
        if self.check_memory and t.ndim == 1 and t.shape[0] > 1:
            _memory.check_interpolation_memory(
                self.conn.n_vertices, self.conn.n_faces, self.realization, n_frames=t.shape[0]
            )
        if devices is None:
            return _dispatch(self, t)
        if t.ndim != 1:
            raise ValueError("sharding over devices needs a 1-D array of times")
        return _solve_sharded(self, t, tuple(jax.devices() if devices == "all" else devices))

    def __call__(self, t: Float[ArrayLike, "*T"], *, devices=None) -> Float[Array, "*T V 2"]:
        # Through the class: Equinox wraps a method looked up on the instance (~30 us a call).
        return Interpolator.solve(self, t, devices=devices).vertices


def _unpack_meshes(V0, V1, F) -> tuple[ArrayLike, ArrayLike, ArrayLike]:
    """`(V0, V1, F)` from arrays or `jaxinterp.Mesh` objects: a mesh gives its vertices, and its
    faces stand for `F` when `F` is not given; every face array given must be the same."""
    faces = [(name, m.faces) for name, m in (("V0", V0), ("V1", V1)) if isinstance(m, Mesh)]
    if F is not None:
        faces.insert(0, ("F", F))
    if not faces:
        raise ValueError("F is required unless V0 or V1 is a jaxinterp.Mesh (which has faces)")
    (first, F), *others = faces
    if _is_traced(F):
        raise ValueError("F must be a concrete integer array (connectivity is static)")
    for name, other in others:
        check_same_faces(np.asarray(F), other, names=(f"the faces of {first}", name))
    V0, V1 = (m.vertices if isinstance(m, Mesh) else m for m in (V0, V1))
    return V0, V1, F


# ------------------------------------------------------------------------------------------------
# Extrapolation of linear and square-root blending

_QUANTITIES = {
    ("linear", False): "the blended squared singular value (1 - t) + t s^2",
    ("sqrt", False): "the blended singular value (1 - t) + t s",
    ("linear", True): "the blended squared edge length (1 - t) l0^2 + t l1^2",
    ("sqrt", True): "the blended edge length (1 - t) l0 + t l1",
}


_EXTRAPOLATION_HINT = (
    " Linear and sqrt blending extrapolate only while it stays positive"
    " (Interpolator.t_range() gives the range); blend='log' extrapolates further"
)
_LOG_HINT = " Interpolator.t_range() gives the range; t in [0, 1] is always inside it"


def _quantity(interp: Interpolator) -> str:
    if interp.blend == "log":
        return LOG_EDGE_QUANTITY if interp.realization.blends_edge_lengths else LOG_QUANTITY
    return _QUANTITIES[interp.blend, interp.realization.blends_edge_lengths]


def _hint(interp: Interpolator) -> str:
    return _LOG_HINT if interp.blend == "log" else _EXTRAPOLATION_HINT


def _validity(interp: Interpolator) -> str:
    return "representable" if interp.blend == "log" else "valid"


def _bounds(interp: Interpolator) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    """Per face `(lo, hi)`: the frame's blend is valid (log: representable) for `lo < t < hi`;
    `interp` in working units."""
    if interp.blend == "log":
        return log_face_bounds(interp)
    return _face_bounds(_ratios(interp))


def _ratios(interp: Interpolator) -> Float[Array, "F k"]:
    """Per face, the ratios `x` whose blend `(1 - t) + t x` must stay positive (linear and sqrt).

    `s1^2, s2^2` (linear) or `s1, s2` (sqrt) of the face's Jacobian for the per-face blends;
    `(l1/l0)^2` or `l1/l0` of the face's three edges for the edge-length realizations. Call it
    with the interpolator in working units (the ratios are scale-free; the lengths are not).
    """
    if interp.realization.blends_edge_lengths:
        conn = interp.conn
        ratio = edge_lengths(interp.V1, conn.edges) / edge_lengths(interp.V0, conn.edges)
        x = ratio[conn.face_edges]
    else:
        x = jnp.stack(singular_values(interp.J), axis=-1)
    return x**2 if interp.blend == "linear" else x


def _face_bounds(x: Float[Array, "F k"]) -> tuple[Float[Array, " F"], Float[Array, " F"]]:
    """Per face, `(lo, hi)`: `(1 - t) + t x > 0` for all its ratios `x` exactly when `lo < t < hi`.

    `1 + t (x - 1) > 0` means `t < 1 / (1 - x)` for `x < 1` and `t > 1 / (1 - x)` for `x > 1`.
    """
    r = 1 / jnp.where(x == 1, 0.5, 1 - x)
    lo = jnp.max(jnp.where(x > 1, r, -jnp.inf), axis=-1)
    hi = jnp.min(jnp.where(x < 1, r, jnp.inf), axis=-1)
    return lo, hi


@eqx.filter_jit
def _t_range(interp: Interpolator) -> tuple[Array, Array]:
    lo, hi = _bounds(_working(interp)[0])
    return jnp.max(lo), jnp.min(hi)


def _check_extrapolation(interp: Interpolator, t: np.ndarray) -> None:
    """`ValueError` naming `t`, the blend and the first failing face, for a concrete `t` outside
    `interp.t_range()` (the interpolator concrete too; else the run-time check does it)."""
    if _is_traced(interp.J, interp.V0, interp.V1):
        return
    ts = t.reshape(-1)
    if np.all((ts >= 0) & (ts <= 1)):
        return  # every range contains [0, 1]: no need to compute it (a compiled program)
    lo, hi = interp.t_range()
    outside = np.flatnonzero((ts <= lo) | (ts >= hi))
    if not outside.size:
        return
    work = _working(interp)[0]
    if interp.blend == "log":
        face_lo, face_hi = (np.asarray(b) for b in log_face_bounds(work))
        failing = lambda tk: (tk <= face_lo) | (tk >= face_hi)
    else:
        x = np.asarray(_ratios(work))
        failing = lambda tk: np.any((1 - tk) + tk * x <= 0, axis=-1)
    for k in outside:
        bad = np.flatnonzero(failing(ts[k]))
        if not bad.size:  # at the end of the interval, positive after all (rounding)
            continue
        name = "t" if t.ndim == 0 else f"t[{k}]"
        more = outside.size - 1
        others = f" (and {more} more of the {ts.size} times)" if more > 0 else ""
        n_faces = interp.conn.n_faces
        raise ValueError(
            f"{name} = {ts[k]:.6g}{others} is outside ({lo:.6g}, {hi:.6g}), the range of t where"
            f" {interp.blend} blending is {_validity(interp)} for this mesh: at this t"
            f" {_failure(interp)} on {bad.size} of its {n_faces} faces, the first being face"
            f" {int(bad[0])}." + _hint(interp)
        )


def _check_time_traced(interp: Interpolator, t: Array) -> Array:
    """`t` with a run-time error attached when the blend is invalid (linear, sqrt) or not
    representable (log) at `t`."""
    if interp.blend == "log":
        lo, hi = log_face_bounds(interp)
        bad = (t <= lo) | (t >= hi)
    else:
        bad = jnp.any((1 - t) + t * _ratios(interp) <= 0, axis=-1)
    return error_if_faces(
        t,
        bad,
        f"t is outside the range of t where {interp.blend} blending is {_validity(interp)} for"
        f" this mesh: at this t {_failure(interp)} on {{many}} of its {{n_faces}} faces, the"
        " first being face {first}." + _hint(interp),
    )


def _failure(interp: Interpolator) -> str:
    return _quantity(interp) + ("" if interp.blend == "log" else " is <= 0")


# ------------------------------------------------------------------------------------------------
# Frames


def _centre(V: Float[Array, "V 2"]) -> Float[Array, " 2"]:
    """The midpoint of `V`'s bounding box (a constant for `jax.grad`, see `_working`)."""
    V = jax.lax.stop_gradient(V)
    return (jnp.min(V, axis=0) + jnp.max(V, axis=0)) / 2


def _working(interp: Interpolator) -> tuple[Interpolator, Array, Array, Array]:
    """`interp` in working units, `(V0 - c0) / s` and `(V1 - c1) / s`, and `(s, c0, c1)`.

    `c0`, `c1` are the centres of the two poses' bounding boxes and `s` the power of two
    `working_scale` of the centred poses. Every realization and alignment rule is equivariant
    under translations of the two poses (the frame of `(V0 + a, V1 + b)` is that of `(V0, V1)`
    moved by `(1 - t) a + t b`) and under a common scale, so the frame is `s X + (1 - t) c0 +
    t c1`, `X` the working frame; but solved far from the origin (a mesh of size 20 at 1e10)
    the solves and sums would cancel away most digits of the shape. The subtraction is exact
    for poses far from the origin (Sterbenz), and the constants have zero derivative by the
    equivariance (as in `jaxinterp._scale`).
    """
    c0, c1 = _centre(interp.V0), _centre(interp.V1)
    U0, U1 = interp.V0 - c0, interp.V1 - c1
    s = working_scale(U0, U1)
    work = eqx.tree_at(lambda i: (i.V0, i.V1), interp, (U0 / s, U1 / s))
    return work, s, c0, c1


def _frame(interp: Interpolator, t: Array) -> Frame:
    """One frame: solved centred and in working units (`_working`), moved and scaled back."""
    work, s, c0, c1 = _working(interp)
    t = _check_time_traced(work, t)
    X, stats = work.realization(work, t)
    X = work.align(X, work.V0, work.V1, work.conn.F, t)
    X, stats = _check_finite(work.realization, X, stats)
    return Frame(vertices=X * s + ((1 - t) * c0 + t * c1), stats=stats)


def _throws(realization: AbstractRealization) -> bool:
    """Whether the realization raises on failure: its own `throw`, else its solver's."""
    for owner in (realization, *realization.solvers()):
        throw = getattr(owner, "throw", None)
        if isinstance(throw, bool):
            return throw
    return True


def _check_finite(realization: AbstractRealization, X: Array, stats: dict) -> tuple[Array, dict]:
    """A frame with NaN or Inf vertices never counts as converged: `stats["converged"]` is
    and-ed with its finiteness, and a realization that throws raises at run time."""
    finite = jnp.all(jnp.isfinite(X))
    converged = stats.get("converged", jnp.asarray(True))
    stats = dict(stats, converged=converged & finite)
    if _throws(realization):
        X = eqx.error_if(
            X,
            ~finite,
            "the frame has NaN or Inf vertices although its solver finished: the problem at this"
            " t is beyond what float64 resolves (check t against Interpolator.t_range(), or"
            " use a smaller |t|); pass throw=False to the realization to read"
            " stats['converged'] instead",
        )
    return X, stats


def _frames(interp: Interpolator, t: Array | np.ndarray) -> Frame:
    t = jnp.asarray(t)  # traced: free
    if t.ndim == 0:
        return _frame(interp, t)
    return jax.vmap(_frame, in_axes=(None, 0))(interp, t)


_solve = eqx.filter_jit(_frames)

#: `jax.jit`-compiled `_frames`, one per interpolator structure (see `_dispatch`).
_COMPILED: dict[tuple, Callable] = {}
_COMPILED_MAX = 64
_CALLBACK_LOG = logging.getLogger("jax._src.callback")


class _QuietCallbackFailure(logging.Filter):
    """Drops JAX's log record of a failed callback (the error is raised anyway)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.getMessage() != "jax.pure_callback failed"


def _dispatch(interp: Interpolator, t: Array | np.ndarray) -> Frame:
    """`_solve(interp, t)`, with less overhead per call for a concrete interpolator and `t`.

    `equinox.filter_jit` partitions the interpolator and hashes its static part on every call
    (about 0.15 ms: as much as the whole frame's JAX work on a 1k-face mesh). Here the
    interpolator's leaves are split once per call by a flatten, and the frames go through a
    `jax.jit` over its array leaves, kept per structure (tree definition and non-array leaves,
    which stay static as under `filter_jit`). A run-time error (`equinox.error_if`) is raised
    by running the call again through `_solve`, whose `filter_jit` gives Equinox's readable
    `EquinoxRuntimeError`.
    """
    leaves, treedef = jax.tree.flatten(interp)
    if _is_traced(t, *leaves):  # under a transformation: `filter_jit` inlines
        return _solve(interp, t)
    dynamic = tuple(eqx.is_array(x) for x in leaves)
    arrays = [x for x, d in zip(leaves, dynamic, strict=True) if d]
    static = tuple(x for x, d in zip(leaves, dynamic, strict=True) if not d)
    key = (treedef, dynamic, static)
    try:
        run = _COMPILED.get(key)
    except TypeError:  # an unhashable static leaf
        return _solve(interp, t)
    if run is None:
        if len(_COMPILED) >= _COMPILED_MAX:
            del _COMPILED[next(iter(_COMPILED))]
        run = _COMPILED[key] = _compiled_frames(treedef, dynamic, static)
    quiet = _QuietCallbackFailure()
    _CALLBACK_LOG.addFilter(quiet)
    try:
        if np.ndim(t) == 1 and len(t) > 1 and jax.default_backend() == "cpu":
            return _in_chunks(run, arrays, np.asarray(t), interp.conn.n_faces)
        return jax.block_until_ready(run(arrays, t))
    except RUNTIME_ERRORS as err:  # re-raised, readably, by the same call under filter_jit
        raise_if_interrupted(err)
    finally:
        _CALLBACK_LOG.removeFilter(quiet)
    try:
        return _solve(interp, t)
    except RUNTIME_ERRORS as err:
        raise_if_interrupted(err)
        raise


#: What a failed run-time check (`equinox.error_if`, a host callback) raises out of a compiled
#: call: `jax.errors.JaxRuntimeError` and `equinox.EquinoxRuntimeError` are `RuntimeError`s; a
#: host solver's own `ValueError` may come through as it is. Nothing else is caught (never
#: `KeyboardInterrupt`, a `BaseException`).
RUNTIME_ERRORS = (RuntimeError, ValueError)


def raise_if_interrupted(err: BaseException) -> None:
    """Raises `KeyboardInterrupt` when `err` wraps one (a Ctrl-C that landed in a host callback
    arrives as a `JaxRuntimeError` whose message names it)."""
    if "KeyboardInterrupt" in str(err):
        raise KeyboardInterrupt from err


#: Faces in the frames of one chunk of an eager batch on the CPU (see `_in_chunks`).
CHUNK_FACES = 32_768


def _chunks(n_frames: int, n_faces: int, threads: int) -> tuple[int, int]:
    """`(k, c)`: an eager batch of `n_frames` runs as `k` chunks of `c` frames (the last one
    padded), `c <= max(1, CHUNK_FACES // n_faces)` and `k >= min(n_frames, threads)`; `k` is
    the multiple of `threads` that this size needs, less any chunks that would be all padding."""
    most = max(1, CHUNK_FACES // n_faces)
    c = -(-n_frames // (threads * -(-n_frames // (threads * most))))
    return -(-n_frames // c), c


def _in_chunks(run: Callable, arrays: list, t: np.ndarray, n_faces: int) -> Frame:
    """The frames of the times `t`, the compiled (`vmap`-ed) computation run on chunks of them
    in parallel threads, concatenated.

    XLA's CPU runtime runs concurrent executions in parallel, and a single frame keeps about one
    core busy (its sparse factorization, or the iterations of Local/Global), which a `vmap`-ed
    batch of large frames does not improve on: its scatters cost as much per frame, and an
    iterative realization runs every frame of the batch to the slowest one's iteration count.
    So the frames are cut into chunks of at most about `CHUNK_FACES` faces in all (large meshes:
    a few frames a chunk; small ones: a chunk per thread, where `vmap` saves dispatch), run by
    `host_threads()` threads (`JAXINTERP_HOST_THREADS`). Each chunk is the same computation as
    the whole batch, so the frames are those of one `vmap`-ed call.
    """
    threads = host_threads()
    T = t.shape[0]
    k, c = _chunks(T, n_faces, threads)
    if k == 1:
        return jax.block_until_ready(run(arrays, t))
    padded = np.concatenate([t, np.repeat(t[-1:], k * c - T)]).reshape(k, c)
    pool = thread_pool("frames", threads)  # not the host solver's pool, which they use
    outs = list(pool.map(lambda ts: jax.block_until_ready(run(arrays, ts)), padded))
    return _concatenate(outs, T)


@functools.partial(jax.jit, static_argnums=1)
def _concatenate(frames: list[Frame], T: int) -> Frame:
    """The first `T` frames of the chunks `frames`, in one dispatch."""
    return jax.tree.map(lambda *xs: jnp.concatenate(xs)[:T], *frames)


def _compiled_frames(treedef, dynamic: tuple[bool, ...], static: tuple) -> Callable:
    def run(arrays, t):
        a, s = iter(arrays), iter(static)
        leaves = [next(a) if d else next(s) for d in dynamic]
        return _frames(jax.tree.unflatten(treedef, leaves), t)

    return jax.jit(run)


def _check_host_callbacks(interp: Interpolator, devices: tuple) -> None:
    """Refuses a sharding that deadlocks: the host solver's callbacks on several CPU devices
    (each device's callback waits for a transfer to the first CPU device, which is blocked in its
    own callback: seen for LSCM from ~10k faces, and for Local/Global at 2k faces even with
    `jax_cpu_enable_async_dispatch` off)."""
    solvers = interp.realization.solvers()
    if (
        len(devices) > 1
        and all(d.platform == "cpu" for d in devices)
        and any(isinstance(s, Cholesky) for s in solvers)
    ):
        raise ValueError(
            "devices: sharding frames over several CPU devices with the host solver "
            "(jaxinterp.Cholesky) deadlocks XLA's CPU runtime (the devices' host callbacks wait "
            "for each other); use solver=jaxinterp.CG() for it, or one CPU device (a batched "
            "call already factors its frames in parallel threads)"
        )


def _solve_sharded(interp: Interpolator, t: Array | np.ndarray, devices: tuple) -> Frame:
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    _check_host_callbacks(interp, devices)
    n = len(devices)
    T = t.shape[0]
    padded = jnp.concatenate([t, jnp.broadcast_to(t[-1:], (-T % n,))])
    mesh = Mesh(np.asarray(devices), ("frames",))
    padded = jax.device_put(padded, NamedSharding(mesh, PartitionSpec("frames")))
    frame = _sharded_solver(mesh)(interp, padded)
    return jax.tree.map(lambda x: x[:T], frame)


def _sharded_solver(mesh):
    from jax.sharding import PartitionSpec

    @eqx.filter_jit
    def solve(interp, t):
        params, static = eqx.partition(interp, eqx.is_array)
        local = lambda p, ts: jax.vmap(_frame, in_axes=(None, 0))(eqx.combine(p, static), ts)
        return jax.shard_map(
            local,
            mesh=mesh,
            in_specs=(PartitionSpec(), PartitionSpec("frames")),
            out_specs=PartitionSpec("frames"),
            check_vma=False,
        )(params, t)

    return solve


def interpolate(
    V0: Float[ArrayLike, "V 2"] | Mesh,
    V1: Float[ArrayLike, "V 2"] | Mesh,
    F: Int[ArrayLike, "F 3"] | None = None,
    t: Float[ArrayLike, "*T"] | None = None,
    blend: Blend = "log",
    realize: str | AbstractRealization = "lscm",
    align: AbstractAlignment | None = None,
    *,
    check_memory: bool = True,
) -> Float[Array, "*T V 2"]:
    """The one-off form of `Interpolator(V0, V1, F, blend, realize, align)(t)`.

    Differentiable with respect to `V0`, `V1` and `t` (`F` must stay concrete). With
    `jaxinterp.Mesh` objects for `V0` and `V1`, `F` may be left out: `interpolate(mesh0, mesh1,
    t=0.5)`.
    """
    if t is None:
        raise ValueError("t is required: interpolate(V0, V1, F, t) or interpolate(m0, m1, t=t)")
    interp = Interpolator(
        V0, V1, F, blend=blend, realize=realize, align=align, check_memory=check_memory
    )
    return interp(t)
