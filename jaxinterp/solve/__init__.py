"""Solvers beneath the realizations: sparse SPD solves through one interface
(`AbstractLinearSolver.solve(system, b, x0)`: conjugate gradients on the device, `CG`, or a
sparse direct factorization on the host, `Cholesky`, whose cache and threads a `HostSolver`
owns), fixed-point iterations (Local/Global's outer loop), implicit derivatives of stationary
points, and the memory model of a run.

Nothing here knows about meshes: the stages above hand these solvers matrices (as
matrix-vector products or sparse patterns) and right-hand sides.
"""

from ._fixed_point import Anderson as Anderson, FixedPointIteration as FixedPointIteration
from ._host_solver import HostSolver as HostSolver, HostSolverStats as HostSolverStats
from ._linear_solve import (
    CG as CG,
    AbstractLinearSolver as AbstractLinearSolver,
    Cholesky as Cholesky,
    PinnedMatrix as PinnedMatrix,
    SolveStats as SolveStats,
    SPDSystem as SPDSystem,
)
from ._memory import (
    InsufficientMemoryError as InsufficientMemoryError,
    MemoryModel as MemoryModel,
    estimate_memory as estimate_memory,
)
