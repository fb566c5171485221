"""Solvers beneath the realizations: sparse SPD solves (conjugate gradients on the device, a
sparse direct factorization on the host), fixed-point iterations (Local/Global's outer loop),
implicit derivatives of stationary points, and the memory model of a run.

Nothing here knows about meshes: the stages above hand these solvers matrices (as
matrix-vector products or sparse patterns) and right-hand sides.
"""

from ._fixed_point import Anderson as Anderson, FixedPointIteration as FixedPointIteration
from ._linear_solve import CG as CG, Cholesky as Cholesky, SolveStats as SolveStats
from ._memory import (
    InsufficientMemoryError as InsufficientMemoryError,
    MemoryModel as MemoryModel,
    estimate_memory as estimate_memory,
)
