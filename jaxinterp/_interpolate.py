r"""The interpolation of Alg. 4 and Alg. 5 as one differentiable JAX computation.

`Interpolator(V0, V1, F, blend, realize)` validates the pair and precomputes everything that does
not depend on `t` (connectivity, boundary, pins, the per-face Jacobians `J_f`). Calling it with a
time `t` runs

    J_f -> J_f(t) (Alg. 2) -> soup triangles -> Delta_cor(t) -> realization -> global similarity,

or, for the edge-length realizations, the blended edge lengths of Alg. 3 -> realization. The call
is `jit`-compiled; an array of times is one `vmap`-ed computation; everything is differentiable
with respect to `t`, `V0` and `V1` (`jax.grad` of a function that builds the interpolator from
them, or `equinox.filter_grad` with respect to the interpolator itself).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._align import AbstractAlignment, Anchors, Centroid
from ._blend import Blend, blend_jacobians, check_blend, face_jacobians
from ._connectivity import Connectivity, connectivity
from ._mesh import check_pair, validate_faces
from ._realization import AbstractRealization, realization
from ._soup import soup_triangles, triangle_areas


class Frame(eqx.Module):
    """One interpolated frame (or a batch of them) with its solver statistics.

    **Fields:** `vertices` `(V, 2)` (or `(T, V, 2)`), and `stats`, a dict of arrays (one value
    per frame) such as `"cg_steps"`, `"iterations"`, `"energy"`, `"converged"`.
    """

    vertices: Float[Array, "*T V 2"]
    stats: dict[str, Array]


def _is_traced(*xs) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def _check_time(t: ArrayLike) -> Array:
    """A real scalar or 1-D array of times; NaN and other shapes raise `ValueError`."""
    if _is_traced(t):
        t = jnp.asarray(t)
        if t.ndim > 1:
            raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {t.shape}")
        if not jnp.issubdtype(t.dtype, jnp.floating):
            t = t.astype(float)
        return eqx.error_if(t, ~jnp.all(jnp.isfinite(t)), "t must be finite (got NaN or Inf)")
    try:
        arr = np.asarray(t, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"t must be a real number or a 1-D array of them, got {t!r}") from err
    if arr.ndim > 1:
        raise ValueError(f"t must be a scalar or a 1-D array of times, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr.ravel()))
    if bad.size:
        raise ValueError(f"t must be finite; NaN or Inf at index {bad[:5].tolist()}")
    return jnp.asarray(arr)


class Interpolator(eqx.Module):
    r"""Interpolates between two poses `V0` and `V1` of a planar mesh with faces `F`.

    **Arguments:**

    - `V0`, `V1`: source and target vertices `(V, 2)`; the same faces, no face flipped or
      degenerate in the target (its Jacobian has no logarithm).
    - `F`: faces `(F, 3)`; re-oriented counter-clockwise with respect to `V0`.
    - `blend`: `"log"` (Eq. 3, 12, 16), `"linear"` (Eq. 2, 13, 15) or `"sqrt"` (Eq. 4, 14, 17).
    - `realize`: `"lscm"`, `"arap"`, `"aeap"`, `"baxter"`, `"bff"`, `"cetm"`, or a realization
      object with its options (e.g. `jaxinterp.LSCM(solver=jaxinterp.CG(rtol=1e-12))`).
    - `align`: the global rigid motion, `jaxinterp.Centroid()` (default: the area-weighted
      centroid moves linearly and the best-fit rotation turns by `t theta`) or
      `jaxinterp.Anchors(vertex, edge)`.

    Calling `interp(t)` gives the frame `(V, 2)` for a scalar `t`, or `(T, V, 2)` for `T` times
    in one batched computation; `interp.solve(t)` also returns the solver statistics. `t`
    outside [0, 1] extrapolates (well defined for log blending; linear and square-root blending
    stay valid while their blended singular values are positive).

    Use float64 (`jax.config.update("jax_enable_x64", True)`) for reference precision.
    """

    V0: Float[Array, "V 2"]
    V1: Float[Array, "V 2"]
    J: Float[Array, "F 2 2"]
    conn: Connectivity
    blend: Blend = eqx.field(static=True)
    realization: AbstractRealization
    align: AbstractAlignment

    def __init__(
        self,
        V0: Float[ArrayLike, "V 2"],
        V1: Float[ArrayLike, "V 2"],
        F: Int[ArrayLike, "F 3"],
        blend: Blend = "log",
        realize: str | AbstractRealization = "lscm",
        align: AbstractAlignment | None = None,
    ):
        self.blend = check_blend(blend)
        self.realization = realization(realize)
        if _is_traced(F):
            raise ValueError("F must be a concrete integer array (connectivity is static)")
        if _is_traced(V0, V1):
            # Under a transformation: the connectivity is checked now, the geometry at run time.
            F = validate_faces(np.asarray(F), np.shape(V0)[0])
            V0, V1 = jnp.asarray(V0, dtype=float), jnp.asarray(V1, dtype=float)
            if V0.shape != V1.shape or V0.shape[-1] != 2:
                raise ValueError(f"V0 {V0.shape} and V1 {V1.shape} must both be (V, 2)")
            a0 = triangle_areas(V0[F])
            a1 = triangle_areas(V1[F])
            V1 = eqx.error_if(
                V1,
                jnp.any(a0 <= 0) | jnp.any(a1 <= 0),
                "a face is clockwise or degenerate in V0 or flipped or degenerate in V1",
            )
        else:
            V0, V1, F = check_pair(np.asarray(V0), np.asarray(V1), np.asarray(F))
        self.conn = connectivity(np.asarray(F), np.shape(V0)[0])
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

    def solve(self, t: Float[ArrayLike, "*T"], *, devices=None) -> Frame:
        """The frame(s) at `t` with solver statistics; see the class docstring.

        With `devices` (a sequence of `jax.Device`, or `"all"` for `jax.devices()`), the frames
        of a 1-D `t` are sharded over the devices: a 1-D `jax.sharding.Mesh` over the frame axis
        and `jax.shard_map`, each device solving its share of the frames (the times are padded to
        a multiple of the device count). The result is the same as on one device.
        """
        t = _check_time(t)
        if devices is None:
            return _solve(self, t)
        if t.ndim != 1:
            raise ValueError("sharding over devices needs a 1-D array of times")
        return _solve_sharded(self, t, tuple(jax.devices() if devices == "all" else devices))

    def __call__(self, t: Float[ArrayLike, "*T"], *, devices=None) -> Float[Array, "*T V 2"]:
        return self.solve(t, devices=devices).vertices


def _frame(interp: Interpolator, t: Array) -> Frame:
    X, stats = interp.realization(interp, t)
    X = interp.align(X, interp.V0, interp.V1, interp.conn.F, t)
    return Frame(vertices=X, stats=stats)


@eqx.filter_jit
def _solve(interp: Interpolator, t: Array) -> Frame:
    if t.ndim == 0:
        return _frame(interp, t)
    return jax.vmap(_frame, in_axes=(None, 0))(interp, t)


def _solve_sharded(interp: Interpolator, t: Array, devices: tuple) -> Frame:
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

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
    V0: Float[ArrayLike, "V 2"],
    V1: Float[ArrayLike, "V 2"],
    F: Int[ArrayLike, "F 3"],
    t: Float[ArrayLike, "*T"],
    blend: Blend = "log",
    realize: str | AbstractRealization = "lscm",
    align: AbstractAlignment | None = None,
) -> Float[Array, "*T V 2"]:
    """The one-off form of `Interpolator(V0, V1, F, blend, realize, align)(t)`.

    Differentiable with respect to `V0`, `V1` and `t` (`F` must stay concrete).
    """
    return Interpolator(V0, V1, F, blend=blend, realize=realize, align=align)(t)
