r"""The checks around a frame: the inputs of `Interpolator(...)` and of its call, before anything
is solved, and the range of `t` over which the blend extrapolates.

Static problems (a `t` that is not a finite real scalar or 1-D array, a concrete `t` outside
`Interpolator.t_range()`, anchors out of range, float32 where a realization cannot serve it:
`AbstractRealization.float32_limit`) raise `ValueError` at call time naming the argument, the
value and the allowed range.
What can only be known at run time (a traced pose with a flipped face, a traced `t` outside the
range) is attached to the computation with `equinox.error_if`.

The range itself is the blend's (`jaxinterp.blend._extrapolation`), measured on the interpolator
in working units (`jaxinterp._working`).
"""

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._working import working
from .blend import _extrapolation as ext
from .geometry._face_errors import error_if_faces
from .geometry._scale import working_scale
from .geometry._soup import triangle_areas
from .realize import AbstractRealization
from .realize._align import AbstractAlignment, Anchors
from .solve._checks import error_if

_X64_HINT = (
    "enable float64 with jax.config.update('jax_enable_x64', True) at the start of the program,"
    " before any array is created"
)


def is_traced(*xs) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def check_precision(realize: AbstractRealization) -> None:
    """Refuses float32 (JAX without `jax_enable_x64`) for a realization that cannot serve it
    (`AbstractRealization.supports_float32()` False): `ValueError` naming the realization, the
    measured reason (`float32_limit()`) and how to enable float64. Those that can keep their
    frames within 1e-4 of the float64 frame and their gradients within 1e-3
    (`tests/test_float32.py`)."""
    if jax.config.read("jax_enable_x64") or realize.supports_float32():
        return
    name = type(realize).__name__
    mode = getattr(realize, "mode", None)
    if isinstance(mode, str):
        name += f"(mode={mode!r})"
    raise ValueError(
        f"float32 is not supported by realize={name}: {realize.float32_limit()}; " + _X64_HINT
    )


def check_traced_poses(V0: Any, V1: Any, F: np.ndarray) -> tuple[Array, Array]:
    """Traced poses as arrays, with a run-time error when a face is clockwise or degenerate in
    `V0` or flipped or degenerate in `V1` (the log of such a Jacobian does not exist); the
    connectivity `F` is checked at call time by the caller."""
    V0, V1 = jnp.asarray(V0, dtype=float), jnp.asarray(V1, dtype=float)
    if V0.shape != V1.shape or V0.shape[-1] != 2:
        raise ValueError(f"V0 {V0.shape} and V1 {V1.shape} must both be (V, 2)")
    s = working_scale(V0, V1)
    a0 = triangle_areas(V0[F] / s)
    a1 = triangle_areas(V1[F] / s)
    V1 = error_if(
        V1,
        jnp.any(a0 <= 0) | jnp.any(a1 <= 0),
        "a face is clockwise or degenerate in V0 or flipped or degenerate in V1",
    )
    return V0, V1


def check_align(align: AbstractAlignment | None, n_vertices: int) -> None:
    """`ValueError` for `Anchors` that are not distinct vertices of the mesh."""
    if isinstance(align, Anchors):
        idx = [align.vertex, *align.edge]
        if not all(0 <= i < n_vertices for i in idx) or align.edge[0] == align.edge[1]:
            raise ValueError(
                f"Anchors indices {idx} must be distinct vertices in [0, {n_vertices})"
            )


def check_time(t: ArrayLike) -> Array | np.ndarray:
    """A real scalar or 1-D array of times; NaN and other shapes raise `ValueError`."""
    if is_traced(t):
        t = jnp.asarray(t)
        if t.ndim > 1:
            raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {t.shape}")
        if not jnp.issubdtype(t.dtype, jnp.floating):
            t = t.astype(float)
        return error_if(t, ~jnp.all(jnp.isfinite(t)), "t must be finite (got NaN or Inf)")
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


# ------------------------------------------------------------------------------------------------
# The range of t


@eqx.filter_jit
def t_range(interp: Any) -> tuple[Array, Array]:
    """`(t_min, t_max)` of `Interpolator.t_range()`, as arrays: the tightest face bounds."""
    lo, hi = ext.bounds(working(interp)[0])
    return jnp.max(lo), jnp.min(hi)


def check_extrapolation(interp: Any, t: np.ndarray) -> None:
    """`ValueError` naming `t`, the blend and the first failing face, for a concrete `t` outside
    `interp.t_range()` (the interpolator concrete too; else the run-time check does it)."""
    if is_traced(interp.J, interp.V0, interp.V1):
        return
    ts = t.reshape(-1)
    if np.all((ts >= 0) & (ts <= 1)):
        return  # every range contains [0, 1]: no need to compute it (a compiled program)
    lo, hi = interp.t_range()
    outside = np.flatnonzero((ts <= lo) | (ts >= hi))
    if not outside.size:
        return
    work = working(interp)[0]
    if interp.blend == "log":
        face_lo, face_hi = (np.asarray(b) for b in ext.log_face_bounds(work))
        failing = lambda tk: (tk <= face_lo) | (tk >= face_hi)
    else:
        x = np.asarray(ext.ratios(work))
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
            f" {interp.blend} blending is {ext.validity(interp)} for this mesh: at this t"
            f" {ext.failure(interp)} on {bad.size} of its {n_faces} faces, the first being face"
            f" {int(bad[0])}." + ext.hint(interp)
        )


def check_time_traced(work: Any, t: Float[Array, ""]) -> Array:
    """`t` with a run-time error attached when the blend is invalid (linear, sqrt) or not
    representable (log) at `t`; `work` is the interpolator in working units. The message names
    no face count: a padded interpolator's program is shared by the meshes of its size bucket
    (`jaxinterp._padding`), and its faces are the bucket's (the padded ones never fail)."""
    if work.blend == "log":
        lo, hi = ext.log_face_bounds(work)
        bad = (t <= lo) | (t >= hi)
    else:
        bad = jnp.any((1 - t) + t * ext.ratios(work) <= 0, axis=-1)
    return error_if_faces(
        t,
        bad,
        f"t is outside the range of t where {work.blend} blending is {ext.validity(work)} for"
        f" this mesh: at this t {ext.failure(work)} on {{many}} faces, the first being face"
        " {first}." + ext.hint(work),
    )
