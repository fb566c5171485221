"""The linear solvers of the realizations, and the defaults they take.

Every solver is an `AbstractLinearSolver` with `solve(system, b, x0) -> (x, SolveStats)` for a
symmetric positive-definite `SPDSystem`: `CG` (conjugate gradients in JAX, on any device) and
`Cholesky` (a sparse direct factorization on the host, behind `jax.pure_callback`, whose state a
`HostSolver` owns). On the CPU the direct solver is the default: a frame's factorization is
reused by every solve with its matrix (Local/Global's iterations, the backward pass), where CG
iterates again; elsewhere CG, which needs no host round trip (`docs/performance.md`).
"""

import jax

from ._cg import CG as CG, cg_solve as cg_solve, pcg as pcg
from ._cholesky import Cholesky as Cholesky
from ._host_solver import HostSolver as HostSolver
from ._interface import (
    AbstractLinearSolver as AbstractLinearSolver,
    PinnedMatrix as PinnedMatrix,
    SolveStats as SolveStats,
    SPDSystem as SPDSystem,
)

#: The type of a realization's linear-solver option.
LinearSolver = AbstractLinearSolver


def default_solver(rtol: float = 1e-10) -> LinearSolver:
    """`Cholesky()` on the CPU backend, `CG(rtol)` elsewhere."""
    return Cholesky() if jax.default_backend() == "cpu" else CG(rtol=rtol)


def tight_solver() -> LinearSolver:
    """The default for solves nested in an outer iteration: `CG(rtol=1e-12)` off the CPU."""
    return default_solver(rtol=1e-12)
