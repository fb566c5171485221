"""The host callback of `jaxinterp.Cholesky`: a pinned sparse system solved by a `HostSolver`.

`host_spd_solve` packs the system's terms into two arrays (integers, floats) and hands them to
`jax.pure_callback` with `vmap_method="expand_dims"`, so a batch of frames arrives on the host as
one call (factored and solved in the solver's threads). The callback is a module-level function
of static sizes only; the solver is found from its handle, which travels in the integer array.
A compiled program is therefore the same for every solver, and holds none of them.

A program can outlive its solver (when the `Cholesky` was made inside the traced function): its
handle then gets an adopted solver, one of at most `MAX_ADOPTED` kept for such programs.
"""

from __future__ import annotations

import collections
import functools
import threading

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._factor_cache import RETAIN as RETAIN
from ._host_pattern import Pattern
from ._host_solver import HostSolver, host_threads, lookup
from ._interface import PinnedMatrix

__all__ = ["RETAIN", "host_spd_solve", "host_threads"]


def _unpack(ints, floats, *, sizes, rhs_shape):
    """The arguments of `HostSolver.solve` and the solver's handle, from the callback's two
    packed arrays: `ints` holds `(edges, boundary, next, prev, pins, handle)` and `floats`
    `(weights, b)` (`sizes`: the numbers of edges, boundary vertices and pins), each with the
    leading batch axes of `vmap`."""
    ints, floats = np.asarray(ints), np.asarray(floats)
    n_edges, n_boundary, n_pins = sizes
    ends = np.cumsum([0, 2 * n_edges, n_boundary, n_boundary, n_boundary, n_pins])
    first = ints.reshape(-1, ints.shape[-1])[0]  # the structure is the same in every frame
    edges, boundary, nxt, prv = (first[ends[k] : ends[k + 1]] for k in range(4))
    pins = ints[..., ends[4] : ends[5]]
    handle = int(first[ends[5]])
    b = floats[..., n_edges:].reshape(floats.shape[:-1] + rhs_shape)
    return handle, (edges, floats[..., :n_edges], pins, boundary, nxt, prv, b)


#: Solvers adopted for the handles of collected solvers, most recent last (see `_solver`).
_ADOPTED: collections.OrderedDict[int, HostSolver] = collections.OrderedDict()
_ADOPTED_LOCK = threading.Lock()
#: At most this many adopted solvers; the least recently used one is dropped for a new handle.
MAX_ADOPTED = 2


def _solver(handle: int) -> HostSolver:
    """The solver with this `handle`; if it was collected while a compiled program that uses it
    lives on (compiled from a function that makes its `Cholesky` inside, e.g. `jax.jit` of a
    loss that builds its interpolator), a solver adopted for the handle, so that the program's
    calls keep reusing factorizations. Pass a `Cholesky` made outside the traced function to
    keep its own solver instead."""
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


def _callback(ints, floats, *, sizes, rhs_shape, n, lscm, backend, dtype):
    handle, args = _unpack(ints, floats, sizes=sizes, rhs_shape=rhs_shape)
    return _solver(handle).solve(*args, n=n, lscm=lscm, backend=backend).astype(dtype)


def host_spd_solve(
    M: PinnedMatrix, b: Float[Array, "V 2"], *, handle: Int[Array, ""], backend: str
) -> Float[Array, "V 2"]:
    """Solves the pinned system `M` on the host by the `HostSolver` with this `handle` (not
    differentiable: `Cholesky.solve` wraps it in `jax.lax.custom_linear_solve`).

    Without `M.lscm`, the matrix is the edge Laplacian with the pins' rows and columns replaced
    by the identity, applied to each column of `b` `(V, C)`; with `M.lscm`, the pinned LSCM
    Hessian on the interleaved unknowns `(x_0, y_0, x_1, ...)`, `b` `(V, 2)`.
    """
    edges = M.edges
    empty = jnp.zeros(0, dtype=edges.dtype)
    boundary, nxt, prv = (
        empty if x is None else x for x in (M.boundary, M.boundary_next, M.boundary_prev)
    )
    # Two packed arguments rather than eight: `pure_callback` moves each argument to a device
    # array before the callback sees it, a cost paid on every solve.
    parts = (edges, boundary, nxt, prv, M.pins, jnp.reshape(handle, (1,)))
    ints = jnp.concatenate([x.ravel().astype(edges.dtype) for x in parts])
    floats = jnp.concatenate([M.weights.astype(b.dtype), b.ravel()])
    callback = functools.partial(
        _callback,
        sizes=(edges.shape[0], boundary.shape[0], M.pins.shape[0]),
        rhs_shape=b.shape,
        n=M.n,
        lscm=M.lscm,
        backend=backend,
        dtype=b.dtype,
    )
    shape = jax.ShapeDtypeStruct(b.shape, b.dtype)
    return jax.pure_callback(callback, shape, ints, floats, vmap_method="expand_dims")


def assemble(edges, weights, n, boundary, nxt, prv, pins, lscm: bool):
    """The pinned matrix as a SciPy CSC matrix (for tests and benchmarks)."""
    p = Pattern(edges, boundary, nxt, prv, n, lscm)
    return p.matrix(p.values(np.asarray(weights, dtype=np.float64), np.asarray(pins)))
