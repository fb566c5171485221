"""`Cholesky`: the sparse direct solver on the host, behind an XLA FFI custom call.

The pinned matrix (`PinnedMatrix`) is assembled and factored on the host by a `HostSolver`,
which keeps the symbolic analysis of every sparsity pattern and the numeric factorizations of
recent matrices. The solver is found by its integer handle, a leaf of the `Cholesky` pytree, so
the compiled frame is the same program for every `Cholesky` with the same options.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import error_if
from ._host_solve import host_spd_solve
from ._host_solver import HostSolver, lookup
from ._interface import AbstractLinearSolver, SolveStats, SPDSystem, vdot
from ._options import check_integer, check_tolerance

BACKENDS = ("auto", "qdldl", "cholespy", "scipy", "cholmod")


@jax.tree_util.register_pytree_node_class
class HostRef:
    """A `HostSolver` as a pytree: its handle is the one (integer array) leaf, and the object
    itself is held alongside (not a leaf, not in the tree structure), so that every `Cholesky`
    has the same tree structure and the solver lives as long as the `Cholesky` that holds it.
    Rebuilt from a concrete handle (`jax.tree.map`, `equinox.tree_at`), it finds its solver
    again; rebuilt from a tracer it holds the handle only, which is all a compiled solve needs."""

    __slots__ = ("handle", "solver")

    def __init__(self, handle, solver: HostSolver | None = None):
        self.handle, self.solver = handle, solver

    def tree_flatten(self):
        return (self.handle,), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        (handle,) = children
        solver = None
        if isinstance(handle, np.ndarray | np.generic) or (
            isinstance(handle, jax.Array) and not isinstance(handle, jax.core.Tracer)
        ):
            if np.ndim(handle) == 0 and np.issubdtype(handle.dtype, np.integer):
                solver = lookup(int(handle))
        return cls(handle, solver)

    def __repr__(self) -> str:
        return repr(self.solver) if self.solver is not None else "HostRef(...)"


def _direct_residual_bound(dtype) -> float:
    """The relative residual above which a direct solve counts as failed: `1e-6` in float64; in
    lower precision the residual of the correctly rounded solution itself is about `eps` times the
    condition number, so `sqrt(eps)` (3.5e-4 in float32). A failed factorization gives a residual
    of order one or a non-finite one."""
    eps = float(jnp.finfo(dtype).eps)
    return max(1e-6, eps**0.5)


class Cholesky(AbstractLinearSolver):
    """The host sparse direct solver (the fast CPU path), with the state it keeps.

    The matrix is assembled on the host and factored by QDLDL (an LDL^T factorization after an
    AMD ordering) unless another backend is chosen, behind an XLA FFI custom call
    (`jaxinterp.solve._host_solve`: a target name, so that a program using it can be kept in
    JAX's persistent compilation cache). Every frame of
    one mesh has the same sparsity pattern: its ordering and symbolic analysis are done once, and
    a new frame's matrix is refactored numerically into an existing factorization. Numeric
    factorizations are cached by the matrix's values, so the iterations of a Local/Global frame,
    and the backward solve of `jax.grad`, reuse one factorization. The frames of a batched call
    are factored in parallel threads. Gradients stay implicit (`jax.lax.custom_linear_solve`;
    the system is symmetric). Works under `jit` and `vmap`; not on accelerators without a host
    round trip, so `CG` is the default there.

    The cache and the threads belong to a `jaxinterp.solve.HostSolver`, `host`: a new one for
    every `Cholesky` unless one is passed (to share it, or to choose its threads), so an
    interpolator's factorizations are trimmed only by its own limits. `Cholesky(...).host`
    gives its `stats()`, `clear()` and `close()`.

    Not a Cholesky factorization in lineax's sense (`lineax.Cholesky` factors a dense matrix on
    the device): this one is sparse, on the host, and by default an LDL^T.

    **Arguments:**

    - `backend`: `"auto"` (QDLDL, else cholespy, else SciPy, whichever is installed first),
      `"qdldl"`, `"cholespy"` (CHOLMOD's simplicial Cholesky with nested-dissection ordering,
      refactored from scratch for every matrix), `"scipy"` (SuperLU told the matrix is
      symmetric: MMD ordering of `A + A^T`, diagonal pivots; from scratch for every matrix) or
      `"cholmod"` (CHOLMOD's supernodal Cholesky through CVXOPT, which is not installed with
      jaxinterp: `pip install cvxopt`, GPL-licensed).
    - `cache_size`, `cache_bytes`: at most how many factorizations its host solver keeps
      (default 256), and roughly how much memory they may take (default 2e9 bytes); see
      `HostSolver` (`max_factors`, `max_bytes`). Not given with `host`, they are its limits.
    - `host`: the `HostSolver` to use (default: a new one with the limits above).
    """

    backend: str = eqx.field(static=True)
    host_ref: HostRef

    on_host: ClassVar[bool] = True

    def __init__(
        self,
        backend: str = "auto",
        cache_size: int | None = None,
        cache_bytes: float | None = None,
        *,
        host: HostSolver | None = None,
    ):
        if cache_size is not None:
            check_integer("Cholesky", "cache_size", cache_size, 1)
        if cache_bytes is not None:
            check_tolerance("Cholesky", "cache_bytes", cache_bytes)
        if backend not in BACKENDS:
            names = ", ".join(repr(b) for b in BACKENDS[:-1])
            raise ValueError(f"backend must be {names} or {BACKENDS[-1]!r}, got {backend!r}")
        if host is None:
            host = HostSolver(
                max_factors=256 if cache_size is None else cache_size,
                max_bytes=2e9 if cache_bytes is None else cache_bytes,
            )
        elif not isinstance(host, HostSolver):
            raise ValueError(f"Cholesky host must be a jaxinterp.solve.HostSolver, got {host!r}")
        elif (cache_size, cache_bytes) != (None, None):
            raise ValueError(
                "Cholesky: give cache_size and cache_bytes to the HostSolver passed as host "
                "(its max_factors and max_bytes), not to Cholesky"
            )
        self.backend = backend
        # A device array (a NumPy one would be transferred on every call), put without a program.
        self.host_ref = HostRef(jax.device_put(np.asarray(host.handle, dtype=np.int32)), host)

    @property
    def host(self) -> HostSolver | None:
        """The host solver (None in a traced copy, which holds only its handle)."""
        return self.host_ref.solver

    # The limits are the host solver's, not part of the tree structure: interpolators whose
    # solvers differ only in them run one compiled program.
    @property
    def cache_size(self) -> int:
        """The host solver's `max_factors` (256 in a traced copy)."""
        return 256 if self.host is None else self.host.max_factors

    @property
    def cache_bytes(self) -> float:
        """The host solver's `max_bytes` (2e9 in a traced copy)."""
        return 2e9 if self.host is None else self.host.max_bytes

    def solve(
        self, system: SPDSystem, b: Float[Array, "..."], x0: Float[Array, "..."] | None = None
    ) -> tuple[Float[Array, "..."], SolveStats]:
        """Factors `system.matrix` on the host and solves (`x0` unused). The relative residual
        is checked after the solve, so a solve that lost its accuracy (or a frame of non-finite
        weights, solved as NaN) is reported like a CG failure, and so is a factorization that
        the backend refuses (a zero pivot of a singular matrix: its frame is solved as NaN;
        `docs/errors.md`)."""
        M = system.matrix
        if M is None:
            raise ValueError("Cholesky needs the system's sparse terms (SPDSystem(matrix=...))")
        handle, backend = self.host_ref.handle, self.backend

        def direct(matvec, rhs: Array) -> Array:
            return host_spd_solve(M, rhs, handle=handle, backend=backend)

        x = jax.lax.custom_linear_solve(system.matvec, b, direct, symmetric=True)
        r = b - system.matvec(x)
        b_norm = jnp.sqrt(vdot(b, b))
        rel = jnp.sqrt(vdot(r, r)) / jnp.where(b_norm > 0, b_norm, 1.0)
        converged = jnp.isfinite(rel) & (rel < _direct_residual_bound(b.dtype))
        x = error_if(
            x, ~converged, "the sparse direct solve failed (the matrix is singular or not finite)"
        )
        return x, SolveStats(steps=jnp.array(1), residual=rel, converged=converged)
