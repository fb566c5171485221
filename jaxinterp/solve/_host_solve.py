"""The host solve of `jaxinterp.Cholesky`: a pinned sparse system solved by a `HostSolver`.

`host_spd_solve` packs the system's terms into two arrays (integers, floats) and calls the XLA
FFI target `jaxinterp_host_spd_solve` (`jaxinterp.solve._ffi`, registered when this module is
imported) with `vmap_method="expand_dims"`, so a batch of frames arrives on the host as one call
(factored and solved in the solver's threads). Every static size (edges, boundary, pins,
unknowns, the right-hand side's shape, LSCM or not, the backend) is in the integer array's
header, and the solver is found from its handle, which follows it: the compiled program holds a
target name and data only, so it is the same for every solver, holds none of them, and can be
kept by JAX's persistent compilation cache and run by a later process.

A frame whose factorization the backend refuses (QDLDL's zero pivot of a singular matrix) is
solved as NaN, like a frame of non-finite weights: `Cholesky.solve`'s residual check reports it.

A program can outlive its solver (when the `Cholesky` was made inside the traced function): its
handle then gets an adopted solver, one of at most `MAX_ADOPTED` kept for such programs.
"""

from __future__ import annotations

import collections
import threading

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._factor_cache import RETAIN as RETAIN
from ._ffi import register_cpu_target
from ._host_pattern import Pattern
from ._host_solver import HostSolver, host_threads, lookup
from ._interface import PinnedMatrix

__all__ = ["RETAIN", "TARGET", "host_spd_solve", "host_threads"]

#: The XLA FFI target of the host solve (CPU).
TARGET = "jaxinterp_host_spd_solve"
#: The backends by their code in the integer array's header.
BACKEND_CODES = ("auto", "qdldl", "cholespy", "scipy", "cholmod")
#: The header of the integer array: edges, boundary vertices, pins, unknowns `n`, LSCM (0/1),
#: backend code, the right-hand side's rows and columns.
_HEADER = 8


def _unpack(ints: np.ndarray, floats: np.ndarray):
    """The solver's handle, the keyword options and the arguments of `HostSolver.solve` from
    the target's two packed arrays: `ints` holds `(header, edges, boundary, next, prev, pins,
    handle)` and `floats` `(weights, b)`, each with the leading batch axes of `vmap`."""
    first = ints.reshape(-1, ints.shape[-1])[0]  # the structure is the same in every frame
    n_edges, n_boundary, n_pins, n, lscm, code, rows, cols = (int(x) for x in first[:_HEADER])
    ends = _HEADER + np.cumsum([0, 2 * n_edges, n_boundary, n_boundary, n_boundary, n_pins])
    edges, boundary, nxt, prv = (first[ends[k] : ends[k + 1]] for k in range(4))
    pins = ints[..., ends[4] : ends[5]]
    handle = int(first[ends[5]])
    b = floats[..., n_edges:].reshape(floats.shape[:-1] + (rows, cols))
    options = {"n": n, "lscm": bool(lscm), "backend": BACKEND_CODES[code]}
    return handle, options, (edges, floats[..., :n_edges], pins, boundary, nxt, prv, b)


#: Solvers adopted for the handles of collected solvers, most recent last (see `_solver`).
_ADOPTED: collections.OrderedDict[int, HostSolver] = collections.OrderedDict()
_ADOPTED_LOCK = threading.Lock()
#: At most this many adopted solvers; the least recently used one is dropped for a new handle.
MAX_ADOPTED = 2


def _solver(handle: int) -> HostSolver:
    """The solver with this `handle`; if it was collected while a compiled program that uses it
    lives on (compiled from a function that makes its `Cholesky` inside, e.g. `jax.jit` of a
    loss that builds its interpolator, or loaded from the persistent compilation cache), a
    solver adopted for the handle, so that the program's calls keep reusing factorizations.
    Pass a `Cholesky` made outside the traced function to keep its own solver instead."""
    solver = lookup(handle)
    if solver is not None:
        return solver
    with _ADOPTED_LOCK:
        solver = _ADOPTED.get(handle)
        if solver is None:
            solver = _ADOPTED[handle] = HostSolver()
            while len(_ADOPTED) > MAX_ADOPTED:
                _ADOPTED.popitem(last=False)  # freed when its solves in progress end
        _ADOPTED.move_to_end(handle)
        return solver


def _execute(args: list[np.ndarray], rets: list[np.ndarray]) -> None:
    """The target's body: solves into the result buffer (in the result's dtype)."""
    ints, floats = args
    (out,) = rets
    if not np.any(ints.reshape(-1, ints.shape[-1])[0, :_HEADER]):
        # A zero-filled state (optimistix fills the linear operators it keeps with zeros, the
        # packed structure included): no metric, so the solution is zero, as for zero weights.
        out[...] = 0
        return
    handle, options, solve_args = _unpack(ints, floats)
    x = _solver(handle).solve(*solve_args, **options, refused="nan")
    np.copyto(out, np.broadcast_to(x, out.shape), casting="unsafe")


register_cpu_target(TARGET, _execute)


def host_spd_solve(
    M: PinnedMatrix, b: Float[Array, "V ..."], *, handle: Int[Array, ""], backend: str
) -> Float[Array, "V ..."]:
    """Solves the pinned system `M` on the host by the `HostSolver` with this `handle` (not
    differentiable: `Cholesky.solve` wraps it in `jax.lax.custom_linear_solve`).

    Without `M.lscm`, the matrix is the edge Laplacian with the pins' rows and columns replaced
    by the identity, applied to each column of `b` `(V, C)`; with `M.lscm`, the pinned LSCM
    Hessian on the interleaved unknowns `(x_0, y_0, x_1, ...)`, `b` `(V, 2)`. A frame whose
    matrix the backend cannot factor comes back as NaN.
    """
    if backend not in BACKEND_CODES:
        raise ValueError(f"backend must be one of {BACKEND_CODES}, got {backend!r}")
    edges = M.edges
    empty = jnp.zeros(0, dtype=edges.dtype)
    boundary, nxt, prv = (
        empty if x is None else x for x in (M.boundary, M.boundary_next, M.boundary_prev)
    )
    rows, cols = b.shape[0], int(np.prod(b.shape[1:], dtype=int))
    sizes = (edges.shape[0], boundary.shape[0], M.pins.shape[0], M.n, int(M.lscm))
    header = np.asarray(sizes + (BACKEND_CODES.index(backend), rows, cols))
    # Two packed arguments rather than eight: fewer buffers to pass and to read on the host.
    parts = (jnp.asarray(header), edges, boundary, nxt, prv, M.pins, jnp.reshape(handle, (1,)))
    ints = jnp.concatenate([x.ravel().astype(edges.dtype) for x in parts])
    floats = jnp.concatenate([M.weights.astype(b.dtype), b.ravel()])
    shape = jax.ShapeDtypeStruct((rows, cols), b.dtype)
    x = jax.ffi.ffi_call(TARGET, shape, vmap_method="expand_dims")(ints, floats)
    return x.reshape(b.shape)


def assemble(edges, weights, n, boundary, nxt, prv, pins, lscm: bool):
    """The pinned matrix as a SciPy CSC matrix (for tests and benchmarks)."""
    p = Pattern(edges, boundary, nxt, prv, n, lscm)
    return p.matrix(p.values(np.asarray(weights, dtype=np.float64), np.asarray(pins)))
