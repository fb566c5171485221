"""Every live `jaxinterp.solve.HostSolver` seen as one, for the benchmarks.

A benchmark builds interpolators whose `Cholesky` solvers each own a host solver; `CACHE.clear()`
clears them all (numeric factorizations forgotten, symbolic analyses kept, counters reset), and
`CACHE.calls`, `CACHE.analyses`, ... sum their `stats()`.
"""

from jaxinterp.solve import _host_solver


class _AllHostSolvers:
    def clear(self, symbolic: bool = False) -> None:
        for solver in list(_host_solver._SOLVERS.values()):
            solver.clear(symbolic)

    def __getattr__(self, name: str):
        return sum(getattr(s.stats(), name) for s in list(_host_solver._SOLVERS.values()))


CACHE = _AllHostSolvers()
