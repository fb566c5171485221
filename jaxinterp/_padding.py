r"""Size buckets: a mesh's arrays padded up to shared sizes, so that meshes of similar size run
one compiled program.

XLA compiles a program for every set of array shapes, and a frame's shapes are the mesh's
vertex, face, edge and boundary counts: without padding every new mesh compiles its frame
program again (seconds), however close its size to one already run. With `Buckets`, the counts
are rounded up to a geometric ladder (`per_octave` steps per doubling) and the arrays padded
with entries that change nothing (`jaxinterp.realize._padded` says how): every mesh of one
bucket shares the program of each batch shape, and the frame is sliced back to the real
vertices. The frame and its derivatives with respect to `t`, `V0` and `V1` are those of the
unpadded mesh up to rounding; a frame costs what the padded size costs (`docs/performance.md`).

The padded connectivity is made once, in NumPy, when the interpolator is built
(`pad_connectivity`); the padded poses and Jacobians of a call are the interpolator's with
constant rows appended (`padded_interpolator`): NumPy for a concrete call (no XLA program per
mesh), `jax.numpy` under a transformation. Only realizations that declare `pads = True` (LSCM,
Baxter, Local/Global ARAP and AEAP) are padded, with the built-in alignment rules; the others
run at their own size. Inside the caller's `jax.jit` (where the connectivity itself is traced)
nothing is padded: the frame is traced into the caller's program, whose shapes are the caller's.
"""

import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .blend._blend import face_jacobians
from .geometry._connectivity import Connectivity
from .realize._align import Anchors, Centroid


@dataclasses.dataclass(frozen=True)
class Buckets:
    """The sizes counts are padded up to: the ladder `ceil8(minimum * 2^(k / per_octave))`,
    `k = 0, 1, ...` (`ceil8`: up to a multiple of 8).

    **Arguments:**

    - `per_octave`: steps per doubling of the vertex and face counts (3: steps of about 1.26,
      at most 26% of padding; 1: powers of two). The edge count follows (`V + F` of the buckets,
      plus a power of two for the holes), the boundary counts take powers of two (they are
      small, and a coarse ladder keeps meshes of one size in one bucket).
    - `minimum`: the smallest bucket (meshes below it are padded up to it).
    """

    per_octave: int = 3
    minimum: int = 32

    def __post_init__(self):
        for name in ("per_octave", "minimum"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"Buckets {name} must be an integer >= 1, got {value!r}")

    def _rung(self, k: int, per_octave: int) -> int:
        if k < 0:
            return 0
        return 8 * math.ceil(self.minimum * 2.0 ** (k / per_octave) / 8)

    def _index(self, n: int, per_octave: int) -> int:
        k = max(0, math.ceil(per_octave * math.log2(max(n, 1) / self.minimum) - 1e-9))
        while self._rung(k, per_octave) < n:
            k += 1
        while k > 0 and self._rung(k - 1, per_octave) >= n:
            k -= 1
        return k

    def size(self, n: int, per_octave: int | None = None) -> int:
        """The bucket of a count `n`: the smallest rung `>= n`."""
        q = self.per_octave if per_octave is None else per_octave
        return self._rung(self._index(int(n), q), q)

    def below(self, n: int) -> int:
        """The rung below the bucket of `n` (0 for the first): the bucket holds `(below, size]`."""
        return self._rung(self._index(int(n), self.per_octave) - 1, self.per_octave)


class PaddedMesh(eqx.Module):
    """An interpolator's padded connectivity (`pad_connectivity`) and its anchor vertex `a`."""

    conn: Connectivity
    anchor: int = eqx.field(static=True)


def pads(realization: Any, align: Any) -> bool:
    """Whether frames of this realization and alignment rule are padded (see the module)."""
    return bool(getattr(realization, "pads", False)) and type(align) in (Centroid, Anchors)


def pad_connectivity(conn: Connectivity, buckets: Buckets) -> PaddedMesh:
    """`conn` padded up to the buckets (NumPy, once per interpolator): padded faces `(a, a, a)`,
    edges `(a, a)` and boundary entries `a`, `a = pins[0]`; padded vertices after the real
    ones, referenced by nothing and held (listed in `pins` after the LSCM pair, the list padded
    with `a` to the bucket's capacity); the face tree's sentinel moved to the padded face count.
    """
    ints = lambda x: np.asarray(x, dtype=np.int32)
    F, edges, face_edges = ints(conn.F), ints(conn.edges), ints(conn.face_edges)
    boundary, nxt, prv = ints(conn.boundary), ints(conn.boundary_next), ints(conn.boundary_prev)
    outer, pins, parent = ints(conn.outer_loop), ints(conn.pins), ints(conn.face_parent)
    n_v, n_f, n_e = conn.n_vertices, F.shape[0], edges.shape[0]
    a = int(pins[0])
    Vb, Fb = buckets.size(n_v), buckets.size(n_f)
    holes = n_e - n_v - n_f + 1  # boundary loops - 1 (Euler), 0 for a disk
    Eb = Vb + Fb + (0 if holes <= 0 else 2 ** math.ceil(math.log2(holes)))
    Bb, B0b = (buckets.size(x.size, per_octave=1) for x in (boundary, outer))
    held = Vb - buckets.below(n_v) - 1  # the most padded vertices a mesh of this bucket has
    pad = lambda x, n, value: np.concatenate([x, np.full((n - x.shape[0],) + x.shape[1:], value)])
    pinned = np.concatenate([pins[:2], np.arange(n_v, Vb, dtype=np.int32)])

    def as_jax(x):  # no XLA program per shape; concrete even inside a trace
        with jax.ensure_compile_time_eval():
            return jax.device_put(ints(x))

    padded = Connectivity(
        F=as_jax(pad(F, Fb, a)),
        edges=as_jax(pad(edges, Eb, a)),
        face_edges=as_jax(pad(face_edges, Fb, Eb - 1)),
        boundary=as_jax(pad(boundary, Bb, a)),
        boundary_next=as_jax(pad(nxt, Bb, a)),
        boundary_prev=as_jax(pad(prv, Bb, a)),
        outer_loop=as_jax(pad(outer, B0b, a)),
        pins=as_jax(pad(pinned, 2 + held, a)),
        face_parent=as_jax(pad(np.where(parent == n_f, Fb, parent), Fb, Fb)),
        n_vertices=Vb,
    )
    return PaddedMesh(conn=padded, anchor=a)


def _rows(x: Any, n: int, row: int | None) -> Any:
    """`x` with rows appended up to `n` rows: copies of row `row`, or identity matrices when
    `row` is None. NumPy and a device array for a concrete `x` (no XLA program per shape),
    `jax.numpy` for a traced one (the appended rows constant)."""
    extra = n - x.shape[0]
    if extra == 0:
        return x
    if isinstance(x, jax.core.Tracer):
        fill = jnp.eye(2, dtype=x.dtype) if row is None else jax.lax.stop_gradient(x[row])
        return jnp.concatenate([x, jnp.broadcast_to(fill, (extra,) + x.shape[1:])])
    rows = np.asarray(x)
    block = np.eye(2, dtype=rows.dtype) if row is None else rows[row]
    with jax.ensure_compile_time_eval():  # a concrete array even inside a trace (it is kept)
        return jax.device_put(
            np.concatenate([rows, np.broadcast_to(block, (extra,) + x.shape[1:])])
        )


def to_device(x: Any) -> Any:
    """A concrete array on the device without an XLA program (`jnp.asarray` compiles one per
    shape); a traced one as it is."""
    return x if isinstance(x, jax.core.Tracer) else jax.device_put(x)


def padded_jacobians(V0: Any, V1: Any, F: np.ndarray, mesh: PaddedMesh) -> Any:
    """`face_jacobians(V0, V1, F)` computed at the bucket's sizes (the set-up program is then one
    per bucket too): the poses padded as in `padded_interpolator`, the faces with copies of
    face 0 (finite Jacobians, so that derivatives stay finite), the padded rows sliced off."""
    n_f = F.shape[0]
    F = np.concatenate([F, np.repeat(F[:1], mesh.conn.n_faces - n_f, axis=0)])
    J = face_jacobians(
        _rows(V0, mesh.conn.n_vertices, mesh.anchor),
        _rows(V1, mesh.conn.n_vertices, mesh.anchor),
        F,
    )
    if isinstance(J, jax.core.Tracer):
        return J[:n_f]
    return jax.device_put(np.ascontiguousarray(np.asarray(J)[:n_f]))


def padded_interpolator(interp: Any) -> Any:
    """`interp` on its padded mesh: poses with rows at the anchor's source and target positions,
    identity Jacobians on the padded faces, the padded connectivity (and no padding of its own)."""
    mesh = interp.padded
    n_v, n_f = mesh.conn.n_vertices, mesh.conn.n_faces
    V0 = _rows(interp.V0, n_v, mesh.anchor)
    V1 = _rows(interp.V1, n_v, mesh.anchor)
    J = _rows(interp.J, n_f, None)
    return eqx.tree_at(
        lambda i: (i.V0, i.V1, i.J, i.conn, i.padded),
        interp,
        (V0, V1, J, mesh.conn, None),
    )


def unpadded(frames: Any, n_vertices: int) -> Any:
    """The frames of a padded call with their vertices sliced back to the first `n_vertices`
    (on the host for concrete frames, so that no program is compiled per mesh)."""
    X = frames.vertices
    if X.shape[-2] == n_vertices:
        return frames
    if isinstance(X, jax.core.Tracer):
        X = X[..., :n_vertices, :]
    else:
        X = jax.device_put(np.ascontiguousarray(np.asarray(X)[..., :n_vertices, :]))
    return type(frames)(vertices=X, stats=frames.stats)
