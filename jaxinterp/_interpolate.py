r"""The interpolation of Alg. 4 and Alg. 5 as one differentiable JAX computation.

`Interpolator(V0, V1, F, blend, realize)` validates the pair and precomputes everything that does
not depend on `t` (connectivity, boundary, pins, the per-face Jacobians `J_f`). A frame at a time
`t` is (`_frame`, Alg. 4)

    J_f -> J_f(t) (Alg. 2) -> soup triangles -> Delta_cor(t) -> realization -> global similarity,

or, for the edge-length realizations, the blended edge lengths of Alg. 3 -> realization. It is
solved in working units (`jaxinterp._working`) so that no finite input overflows or loses its
digits. Everything is differentiable with respect to `t`, `V0` and `V1` (`jax.grad` of a
function that builds the interpolator from them, or `equinox.filter_grad` with respect to the
interpolator itself).

Around the frame, each in its own module: the checks of the inputs and of the range of `t`
(`jaxinterp._validation`), the memory policy (`jaxinterp._memory_check`), the compiled programs
and their dispatch (`jaxinterp._programs`), the chunks of an eager batch in threads
(`jaxinterp._batching`), the sharding over devices (`jaxinterp._sharding`) and the readable
run-time errors (`jaxinterp._runtime_errors`). An array of times is one `vmap`-ed computation.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._memory_check import check_batch, check_build
from ._padding import (
    PaddedMesh,
    pad_connectivity,
    padded_interpolator,
    padded_jacobians,
    pads,
    to_device,
    unpadded,
)
from ._programs import Programs
from ._runtime_errors import ON_ERROR, raise_if_interrupted as raise_if_interrupted
from ._sharding import solve_sharded
from ._validation import (
    check_align,
    check_extrapolation as _check_extrapolation,
    check_precision,
    check_time,
    check_time_traced,
    check_traced_poses,
    is_traced,
    t_range,
)
from ._working import working
from .blend._blend import (
    Blend,
    blend_jacobians,
    check_blend,
    face_jacobians,
    face_jacobians_host,
)
from .geometry import Mesh, check_pair, check_same_faces, validate_faces
from .geometry._connectivity import Connectivity, connectivity
from .geometry._soup import soup_triangles
from .realize import AbstractRealization, realization
from .realize._align import AbstractAlignment, Centroid
from .solve._checks import error_if


class Frame(eqx.Module):
    """One interpolated frame (or a batch of them) with its solver statistics.

    **Fields:** `vertices` `(V, 2)` (or `(T, V, 2)`), and `stats`, a dict of arrays (one value
    per frame) such as `"cg_steps"`, `"iterations"`, `"energy"`, `"converged"`.
    """

    vertices: Float[Array, "*T V 2"]
    stats: dict[str, Array]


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
    - `check_memory`: refuse, with `jaxinterp.solve._memory.InsufficientMemoryError` (a
      `ValueError` and a `MemoryError`) giving the estimate and the memory available, a mesh
      whose interpolation would not fit in the available memory: checked when the interpolator
      is built from concrete inputs (one frame) and when a batch of `T > 1` times is solved in
      one call (`T` frames), before anything large is allocated (`jaxinterp._memory_check`).
      The environment variable `JAXINTERP_MEMORY_LIMIT` sets the memory taken as available
      (`"2G"`, `"500M"`, `"1.5e9"` bytes; default: `MemAvailable` in `/proc/meminfo`), or turns
      the check off (`"off"`). `False` skips the check.
    - `programs`: the `jaxinterp.Programs` that compile and run this interpolator's frames;
      default `Programs.shared()`, which interpolators of the same size and options share (one
      compiled program per batch shape). `interp.programs.clear()` drops them. Its `padding`
      (size buckets, on by default) pads the mesh so that meshes of similar size share the
      programs too (LSCM, Baxter and Local/Global with the built-in alignment rules; `padded`
      holds the padded connectivity, `None` when the frames run at the mesh's own size).

    Calling `interp(t)` gives the frame `(V, 2)` for a scalar `t`, or `(T, V, 2)` for `T` times
    in one batched computation; `interp.solve(t)` also returns the solver statistics. `t`
    outside [0, 1] extrapolates: log blending for every `t`, linear and square-root blending in
    the open interval `interp.t_range()` (while the blended singular values, or edge lengths,
    stay positive); outside it a concrete `t` raises `ValueError` and a traced one a run-time
    error, both naming `t`, the blend and the first failing face.

    Any finite scale of the inputs works: the frame of `(s V0, s V1)` is `s` times that of
    `(V0, V1)` (`jaxinterp._working`; the solver statistics, e.g. energies, are those of the
    working units `V / working_scale(V0, V1)`, the user's units for every ordinary mesh).

    A run-time failure (a solver that does not converge with `throw=True`, a frame with NaN or
    Inf vertices, a traced `t` outside the range) raises `equinox.EquinoxRuntimeError` with
    one message naming the cause (and, for a non-finite frame of a batch, the frame).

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
    programs: Programs = eqx.field(static=True)
    padded: PaddedMesh | None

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
        programs: Programs | None = None,
    ):
        V0, V1, F = _unpack_meshes(V0, V1, F)
        self.blend = check_blend(blend)
        self.realization = realization(realize)
        check_precision(self.realization)
        self.check_memory = bool(check_memory)
        self.programs = Programs.shared() if programs is None else programs
        if self.check_memory:
            check_build(V0, F, self.realization, traced=is_traced(V0, V1))
        if is_traced(V0, V1):
            # Under a transformation: the connectivity is checked now, the geometry at run time.
            F = validate_faces(np.asarray(F), np.shape(V0)[0])
            V0, V1 = check_traced_poses(V0, V1, np.asarray(F))
        else:
            V0, V1, F = check_pair(np.asarray(V0), np.asarray(V1), np.asarray(F))
        self.conn = connectivity(np.asarray(F), np.shape(V0)[0], V0)
        self.realization.check(self.conn)
        check_align(align, self.conn.n_vertices)
        self.align = Centroid() if align is None else align
        self.V0, self.V1 = to_device(V0), to_device(V1)
        buckets = self.programs.padding
        # Not inside the caller's `jax.jit` (the connectivity is traced there): the frame is
        # traced into the caller's program, which padding would only enlarge.
        padding = pads(self.realization, self.align) and not is_traced(*jax.tree.leaves(self.conn))
        self.padded = pad_connectivity(self.conn, buckets) if buckets and padding else None
        if not is_traced(V0, V1):  # NumPy: no set-up program to compile
            J = face_jacobians_host(np.asarray(V0), np.asarray(V1), np.asarray(self.conn.F))
            self.J = to_device(J)
        elif self.padded is None:
            self.J = face_jacobians(self.V0, self.V1, self.conn.F)
        else:
            self.J = padded_jacobians(self.V0, self.V1, np.asarray(F), self.padded)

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
        `jaxinterp.blend._extrapolation`.

        The interval contains [0, 1]. (For `bff` and `cetm` a frame inside it may still fail the
        triangle inequality.) Python floats for a concrete interpolator, arrays under a trace.
        """
        lo, hi = t_range(self)
        if is_traced(lo, hi):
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
        frames of a 1-D `t` would not fit in memory (see `check_memory` in the class docstring);
        `equinox.EquinoxRuntimeError` for a run-time failure (one message naming the cause; for
        a non-finite frame of a batch, the frame).
        """
        t = check_time(t)
        if not is_traced(t):
            _check_extrapolation(self, np.asarray(t))
        if self.check_memory:
            check_batch(self, t)
        if devices is not None:
            if t.ndim != 1:
                raise ValueError("sharding over devices needs a 1-D array of times")
            devices = tuple(jax.devices() if devices == "all" else devices)
            return solve_sharded(_frame_or_raise, self, t, devices)
        if self.padded is None:
            run = self
        elif is_traced(*jax.tree.leaves(self)):
            run = padded_interpolator(self)
        else:  # padded once, kept by the programs while this interpolator lives
            run = self.programs.padded(self, padded_interpolator)
        if is_traced(t):  # under a transformation: traced into the caller's program
            frames = self.programs.filtered(_frames)(run, t)
            return unpadded(frames, self.conn.n_vertices)
        ts = np.asarray(t)
        frames = unpadded(
            self.programs(_frames_eager, run, ts, traced=_frames, by_frame=True),
            self.conn.n_vertices,
        )
        _raise_if_not_finite(self.realization, ts, frames)
        return frames

    def __call__(self, t: Float[ArrayLike, "*T"], *, devices=None) -> Float[Array, "*T V 2"]:
        # Through the class: Equinox wraps a method looked up on the instance (a cost per call).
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
    if is_traced(F):
        raise ValueError("F must be a concrete integer array (connectivity is static)")
    for name, other in others:
        check_same_faces(np.asarray(F), other, names=(f"the faces of {first}", name))
    V0, V1 = (m.vertices if isinstance(m, Mesh) else m for m in (V0, V1))
    return V0, V1, F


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


# ------------------------------------------------------------------------------------------------
# The frame (Alg. 4)


def _frame(interp: Interpolator, t: Float[Array, ""]) -> Frame:
    """One frame of Alg. 4: the realization of the blended soup (or edge lengths) at `t`, placed
    by the global similarity (`align`); solved centred and in working units, moved and scaled
    back (`jaxinterp._working`)."""
    work, s, c0, c1 = working(interp)
    X, stats = work.realization(work, t)
    X = work.align(X, work.V0, work.V1, work.conn.F, t)
    return Frame(vertices=X * s + ((1 - t) * c0 + t * c1), stats=stats)


def _checked_frame(
    interp: Interpolator, t: Float[Array, ""], raise_non_finite: bool, check_t: bool = True
) -> Frame:
    """`_frame` with its run-time checks: `t` inside the blend's range (before the solve, so
    that its message comes first; `check_t=False` for a concrete `t`, which `solve` has checked
    against `t_range()` on the host), and the frame's finiteness (`_check_finite`)."""
    if check_t:
        t = check_time_traced(working(interp)[0], t)
    frame = _frame(interp, t)
    X, stats = _check_finite(interp.realization, frame.vertices, frame.stats, raise_non_finite)
    return Frame(vertices=X, stats=stats)


def _frames(interp: Interpolator, t, raise_non_finite: bool = True, check_t: bool = True) -> Frame:
    """The frame at a scalar `t`, or the `vmap`-ed frames of a 1-D `t`."""
    t = jnp.asarray(t)  # traced: free
    frame = functools.partial(_checked_frame, raise_non_finite=raise_non_finite, check_t=check_t)
    if t.ndim == 0:
        return frame(interp, t)
    return jax.vmap(frame, in_axes=(None, 0))(interp, t)


#: The frames of a concrete call: a non-finite frame is reported after the call, by frame
#: (`_raise_if_not_finite`), not by a check inside the compiled program (unless equinox's
#: `EQX_ON_ERROR` asks for NaN frames, no check, or a breakpoint there); `t` was checked
#: against the blend's range before the call (`check_extrapolation`).
_HOST_CHECKS = ON_ERROR == "raise"
_frames_eager = functools.partial(_frames, raise_non_finite=not _HOST_CHECKS, check_t=False)
_frame_or_raise = functools.partial(_checked_frame, raise_non_finite=True)


def _throws(realization: AbstractRealization) -> bool:
    """Whether the realization raises on failure: its own `throw`, else its solver's."""
    for owner in (realization, *realization.solvers()):
        throw = getattr(owner, "throw", None)
        if isinstance(throw, bool):
            return throw
    return True


_NON_FINITE = (
    "the frame has NaN or Inf vertices although its solver finished: the problem at this"
    " t is beyond what float64 resolves (check t against Interpolator.t_range(), or"
    " use a smaller |t|); pass throw=False to the realization to read"
    " stats['converged'] instead"
)


def _check_finite(
    realization: AbstractRealization, X: Array, stats: dict, raise_non_finite: bool = True
) -> tuple[Array, dict]:
    """A frame with NaN or Inf vertices never counts as converged: `stats["converged"]` is
    and-ed with its finiteness, and a realization that throws raises at run time (with
    `raise_non_finite`; else the caller reports it)."""
    finite = jnp.all(jnp.isfinite(X))
    converged = stats.get("converged", jnp.asarray(True))
    stats = dict(stats, converged=converged & finite)
    if raise_non_finite and _throws(realization):
        X = error_if(X, ~finite, _NON_FINITE)
    return X, stats


def _raise_if_not_finite(realization: AbstractRealization, t: np.ndarray, frames: Frame) -> None:
    """`equinox.EquinoxRuntimeError` naming the frames with NaN or Inf vertices of a concrete
    call, when the realization throws (`_check_finite`'s check, made after the call)."""
    converged = frames.stats["converged"]
    if not _HOST_CHECKS or is_traced(converged) or not _throws(realization):
        return
    if np.all(np.asarray(converged)):
        return  # converged frames are finite
    finite = np.all(np.isfinite(np.asarray(frames.vertices)), axis=(-2, -1))
    if np.all(finite):
        return
    if np.ndim(t) == 0:
        raise eqx.EquinoxRuntimeError(_NON_FINITE)
    bad = np.flatnonzero(~finite)
    ts = ", ".join(f"{float(t[k]):.6g}" for k in bad[:5]) + (", ..." if bad.size > 5 else "")
    raise eqx.EquinoxRuntimeError(
        f"{_NON_FINITE} (frame{'s' if bad.size > 1 else ''} {bad[:5].tolist()}"
        f"{' ...' if bad.size > 5 else ''} of the {len(t)} of this batch, t = {ts})"
    )
