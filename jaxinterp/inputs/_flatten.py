r"""Flattening a disk-topology 3D surface into a planar mesh with the package's own LSCM.

The paper's inputs are planar meshes; 3D surfaces (a camel's body, a cow's head) become planar
inputs by a conformal flattening. `flatten` does it with the same machinery the interpolation
uses (Sec. 6.1.1-6.1.2), which is the paper's observation in reverse: a 3D triangle mesh *is* a
triangle soup once each face is laid flat on its own.

1. Each 3D triangle `(a, b, c)` is laid isometrically in its own 2D frame,
   `p_0 = (0, 0)`, `p_1 = (|b - a|, 0)`, `p_2 = (e_2 . e_1 / |e_1|, |e_1 x e_2| / |e_1|)` with
   `e_1 = b - a`, `e_2 = c - a`: counter-clockwise, with the face's edge lengths and angles.
2. The cotangents of these triangles give the corner Laplacian `Delta_cor` (for a 3D mesh it is
   the usual cotan Laplace-Beltrami operator of the surface).
3. LSCM (`jaxinterp.realize._lscm.lscm`, conjugate gradients) with two far-apart boundary vertices
   pinned (the connectivity's `pins`, half the boundary loop apart) at their 3D distance.
4. The result is scaled so that its area equals the surface's area and centred at the origin.

Steps 1-4 are one `jit`-compiled JAX computation, run on the CPU in float64 whatever the global
settings. The topology is checked first (a single connected manifold disk: one boundary loop,
Euler characteristic 1), nothing is removed or repaired silently, and the result is checked for
flipped faces.

LSCM is not injective (it folds the feet of `camel_b`). Where it folds, `flatten` falls back (with
a warning) to an injective method: Tutte's embedding on a circle, then projected Newton on the
symmetric Dirichlet energy with a flip-preventing line search and a boundary barrier (NumPy/SciPy).
That method is in `_injective`, its descent engine (shared with the flip-free fallback of
`jaxinterp.deform.arap`) in `_descent`.
"""

import contextlib
import dataclasses
import os
import warnings
from collections.abc import Iterator

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ..geometry._combinatorics import check_faces, validate_faces
from ..geometry._connectivity import Connectivity, connectivity
from ..geometry._laplacian import cotangents, edge_laplacian
from ..geometry._mesh import DEGENERATE_RTOL, Mesh, signed_areas
from ..geometry._messages import show
from ..geometry._soup import triangle_areas
from ..geometry._topology import half_edges, mesh_topology
from ..realize._align import area_centroid, normalize_area
from ..realize._lscm import lscm
from ..solve._linear_solve import CG
from ._injective import injective_flatten

__all__ = ["flatten", "flatten_file", "float64_cpu", "isometric_soup"]

#: The default options of the LSCM solve: a tight tolerance (the flattening of a planar mesh is
#: then that mesh up to a similarity to ~1e-10) and room for the O(sqrt(n)) CG iterations.
FLATTEN_CG = CG(rtol=1e-12, max_steps=50_000)


@contextlib.contextmanager
def float64_cpu(cpu: bool = True) -> Iterator[None]:
    """Float64 JAX (and the CPU device when `cpu`) for the enclosed computation, whatever the
    global settings: for the input generators, which are not part of the user's computation."""
    enable = getattr(jax, "enable_x64", None)
    if enable is None:  # older JAX
        from jax import experimental

        enable = experimental.enable_x64  # type: ignore[attr-defined]
    with contextlib.ExitStack() as stack:
        stack.enter_context(enable(True))
        if cpu:
            stack.enter_context(jax.default_device(jax.devices("cpu")[0]))
        yield


def isometric_soup(X: Float[Array, "F 3 3"]) -> Float[Array, "F 3 2"]:
    """Lays each 3D triangle `X[f] = (a, b, c)` flat in its own frame, counter-clockwise.

    `p_0 = 0`, `p_1 = (|e_1|, 0)`, `p_2 = (e_2 . e_1, |e_1 x e_2|) / |e_1|`, with `e_1 = b - a`,
    `e_2 = c - a`: the edge lengths (hence the angles and the area) of the face are kept.
    """
    e1 = X[:, 1] - X[:, 0]
    e2 = X[:, 2] - X[:, 0]
    l1 = jnp.linalg.norm(e1, axis=-1)
    x2 = jnp.sum(e1 * e2, axis=-1) / l1
    y2 = jnp.linalg.norm(jnp.cross(e1, e2), axis=-1) / l1
    zero = jnp.zeros_like(l1)
    p0 = jnp.stack([zero, zero], axis=-1)
    p1 = jnp.stack([l1, zero], axis=-1)
    p2 = jnp.stack([x2, y2], axis=-1)
    return jnp.stack([p0, p1, p2], axis=1)


@eqx.filter_jit
def _flatten(V3: Float[Array, "V 3"], conn: Connectivity, solver: CG):
    P = isometric_soup(V3[conn.F])
    L = edge_laplacian(cotangents(P), conn.face_edges, conn.edges, conn.n_vertices)
    a, b = conn.pins[0], conn.pins[1]
    d = jnp.linalg.norm(V3[b] - V3[a])
    pin_positions = jnp.stack([jnp.zeros(2, V3.dtype), jnp.stack([d, jnp.zeros((), V3.dtype)])])
    X, stats = lscm(L, conn, conn.pins, pin_positions, solver=solver)
    area = jnp.sum(triangle_areas(P))
    X = normalize_area(X, conn.F, area)
    X = X - area_centroid(X, conn.F)
    return X, area, stats


def _check_vertices_3d(V: ArrayLike) -> np.ndarray:
    try:
        V = np.asarray(V)
    except Exception as e:
        raise ValueError(f"flatten: vertices could not be read as an array: {e}") from None
    if not (np.issubdtype(V.dtype, np.floating) or np.issubdtype(V.dtype, np.integer)):
        raise ValueError(f"flatten: vertices must be real numbers, got dtype {V.dtype}")
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise ValueError(
            f"flatten: vertices must have shape (n_vertices, 3) (or (n_vertices, 2)), got {V.shape}"
        )
    V = V.astype(np.float64)
    if V.shape[1] == 2:
        V = np.concatenate([V, np.zeros((len(V), 1))], axis=1)
    bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
    if bad.size:
        raise ValueError(f"flatten: {bad.size} vertices have NaN or Inf coordinates: {show(bad)}")
    return V


def _check_disk(F: np.ndarray, n: int) -> None:
    """Refuses anything but a single connected, manifold, orientable disk."""
    # Closedness first, for a clearer message than "no boundary" of a planar mesh.
    a, b = half_edges(F)
    key = np.minimum(a, b).astype(np.int64) * n + np.maximum(a, b)
    _, counts = np.unique(key, return_counts=True)
    if not np.any(counts == 1):
        raise ValueError(
            "flatten needs a disk-topology surface (one boundary loop), but this surface is "
            "closed (it has no boundary edge): cut it open first"
        )
    F = validate_faces(F, n, name="flatten")  # manifold, one component, consistent orientation
    topo = mesh_topology(F, n)
    loops = topo.boundary_loops
    if len(loops) != 1:
        sizes = [len(loop) for loop in loops]
        raise ValueError(
            f"flatten needs a disk-topology surface (one boundary loop), but this surface has "
            f"{len(loops)} boundary loops (with {sizes} vertices): it has holes"
        )
    chi = n - topo.n_edges + topo.n_faces
    if chi != 1:
        raise ValueError(
            f"flatten needs a disk-topology surface, but this surface has one boundary loop and "
            f"Euler characteristic V - E + F = {chi} (a disk has 1): it has handles "
            f"(genus {(1 - chi) // 2})"
        )


METHODS = ("auto", "lscm", "injective")


def flatten(
    surface_vertices: Float[ArrayLike, "V 3"],
    faces: Int[ArrayLike, "F 3"],
    *,
    method: str = "auto",
    solver: CG = FLATTEN_CG,
) -> Mesh:
    r"""Flattens a disk-topology 3D triangle surface into a planar `Mesh`: LSCM, or an injective
    method where LSCM folds.

    **LSCM** (`method="lscm"`, and the first try of `"auto"`): every face is laid isometrically
    in its own 2D frame (`isometric_soup`), the cotangents of these triangles give the cotan
    Laplacian of the surface, and the least-squares conformal map
    (`jaxinterp.realize._lscm.lscm`) with two boundary vertices half the boundary loop apart
    pinned at their 3D distance gives the planar positions (jitted, on the CPU in float64). LSCM
    is not injective: it can fold where the conformal factor of the surface becomes tiny (the
    ends of long protrusions, e.g. the feet of `camel_b`, where it flips 8 faces).

    **The injective method** (`method="injective"`, and the fallback of `"auto"`; NumPy/SciPy):

    1. Tutte's embedding: the boundary loop on a circle of the surface's perimeter, by 3D arc
       length, each interior vertex the mean-value-weighted average of its neighbours (weights
       from the 3D angles, all positive): an embedding (Tutte 1963, Floater 2003).
    2. Projected Newton on the symmetric Dirichlet energy `sum_f A_f (|J_f|^2 + |J_f^{-1}|^2)` of
       the map from the 3D triangles (their isometric frames), with a free boundary (one vertex
       held against translation). The line search never flips a face: for each face the
       smallest positive root of its signed area along the step, a quadratic in the step
       length, bounds the step to 0.8 times the smallest root (Smith & Schaefer 2015); the step
       is then halved until the energy decreases (Armijo) and the boundary polygon does not
       cross itself. Every iterate is therefore a flip-free map whose boundary is a simple
       polygon, i.e. an embedding. So that parts of the boundary pressed together (the legs of
       `camel_b`) slide along each other rather than stall the descent, a barrier
       `w (eps / d - 1)^2` on each boundary vertex at distance `d < eps` from a boundary segment
       (not within two edges of it; `eps` = `BOUNDARY_EPS` median 3D boundary edges, `w` the
       mean face area; also Smith & Schaefer's) is added to the energy. It stops when the
       Newton decrement is at most `INJECTIVE_RTOL` times the energy, when the line search
       stalls, or after `INJECTIVE_MAX_ITER` steps.

    With `method="auto"` LSCM is tried first and its result is returned when no face is
    flipped; otherwise a `UserWarning` names LSCM's flip count and the fallback, and the
    injective method's result is returned. `method="lscm"` refuses a folded LSCM result.

    Either way the result is scaled so that its total area is the surface's area, and its area
    centroid is put at the origin. The faces keep their order and vertex order; they come out
    counter-clockwise when the surface is consistently oriented (which is checked), i.e. seen from
    the side its normals point to. A planar mesh (z constant, or `(V, 2)` vertices) flattens to
    itself up to a rigid motion (LSCM: to the CG tolerance; the injective method: to its
    stopping tolerance, unless its boundary comes within the barrier's reach of itself).

    **Arguments:**

    - `surface_vertices`: `(V, 3)` vertex positions (`(V, 2)` is read as z = 0).
    - `faces`: `(F, 3)` vertex indices, consistently oriented.
    - `method`: `"auto"` (default), `"lscm"` or `"injective"`.
    - `solver`: the CG of the LSCM solve (`jaxinterp.CG`; the keyword of every solve).

    **Returns:** a `jaxinterp.Mesh` with the same vertices (in the same order) and faces.

    **Raises:** `ValueError` when the input is not a single connected, manifold, consistently
    oriented disk (closed surfaces, several boundary loops, handles, unreferenced vertices,
    repeated or non-manifold faces are all refused, never repaired), when a 3D face is
    degenerate, for an unknown `method`, when the CG solve does not converge, or, with
    `method="lscm"`, when the flattened mesh has flipped faces (with their count).
    """
    if method not in METHODS:
        raise ValueError(f"flatten: unknown method {method!r}; expected one of {METHODS}")
    V = _check_vertices_3d(surface_vertices)
    n = V.shape[0]
    F = check_faces(faces, n, "flatten")
    _check_disk(F, n)
    F = F.astype(np.int32)

    X3 = V[F]
    cross = np.cross(X3[:, 1] - X3[:, 0], X3[:, 2] - X3[:, 0])
    area3 = 0.5 * np.linalg.norm(cross, axis=1)
    longest = np.max(np.sum((np.roll(X3, -1, axis=1) - X3) ** 2, axis=-1), axis=1)
    bad = np.flatnonzero(area3 <= DEGENERATE_RTOL * longest)
    if bad.size:
        raise ValueError(
            f"flatten: {bad.size} faces are degenerate in 3D (zero area): faces {show(bad)}"
        )

    if method != "injective":
        with float64_cpu():
            conn = connectivity(F, n)
            quiet = dataclasses.replace(solver, throw=False)  # non-convergence is raised below
            X, _, stats = _flatten(jnp.asarray(V), conn, quiet)
            X = np.asarray(X, dtype=np.float64)
            converged = bool(stats.converged)
            steps, residual = int(stats.steps), float(stats.residual)
        if not converged:
            raise ValueError(
                f"flatten: the LSCM solve did not converge ({steps} CG steps, relative residual "
                f"{residual:.3g}); raise solver.max_steps or loosen solver.rtol"
            )
        flipped = np.flatnonzero(signed_areas(X, F) <= 0)
        if not flipped.size:
            return Mesh(X, F)
        if method == "lscm":
            raise ValueError(
                f"flatten: the conformal flattening has {flipped.size} flipped or collapsed "
                f"faces (signed area <= 0): faces {show(flipped)}. LSCM is not guaranteed to be "
                "injective: it can fold where the conformal factor of the surface becomes tiny "
                "(the ends of long protrusions); cut the surface, or flatten it with "
                "method='injective'"
            )
        warnings.warn(
            f"flatten: LSCM flips {flipped.size} face(s) of this surface (faces "
            f"{show(flipped)}); falling back to the injective method (Tutte embedding, then "
            "symmetric Dirichlet descent with a flip-preventing line search)",
            UserWarning,
            stacklevel=2,
        )

    loop = mesh_topology(F, n).boundary_loops[0]
    X = injective_flatten(V, F, np.asarray(loop))
    area = signed_areas(X, F)
    bad = np.flatnonzero(area <= 0)
    if bad.size:  # not expected: every iterate is flip-free
        raise ValueError(
            f"flatten: the injective method left {bad.size} collapsed faces: faces {show(bad)}"
        )
    centroid = np.sum(area[:, None] * X[F].mean(axis=1), axis=0) / area.sum()
    X = (X - centroid) * np.sqrt(area3.sum() / area.sum())
    return Mesh(X, F)


def flatten_file(path: str | os.PathLike, *, method: str = "auto") -> Mesh:
    """`flatten` of the surface in an OBJ or OFF file (read by `jaxinterp.load_mesh_raw`)."""
    from ._io import load_mesh_raw

    V, F = load_mesh_raw(path)
    try:
        return flatten(V, F, method=method)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
