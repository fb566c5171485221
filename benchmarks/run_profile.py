"""The `profile` group of `run.py`: the host factorizations, and where a frame's time goes.

`profile factor/solve/assemble ...` (generated meshes): the host factorizations behind the
default solver on the matrices our frames factor (the pinned LSCM 2V system and the pinned
Laplacian): QDLDL refactoring a frame's values into the analysis kept for the sparsity pattern
(`ours`, the steady state of a run) against QDLDL from scratch (AMD ordering, symbolic and
numeric), cholespy, SciPy's `splu` told the matrix is symmetric (`ji.Cholesky(backend="scipy")`),
libigl's whole `lscm` / `arap_precomputation`, and CHOLMOD's supernodal refactorization where
CVXOPT is installed (`backend="cholmod"`); `... T=8`: eight refactorizations in the host thread
pool against one after another; the back-substitutions of each backend; the assembly.

`profile host ...`: where a frame's or a gradient's time goes: the time inside the host
callback of the default solver (factorizations, assembly, the rest: hashing, cache, solves)
against the whole call, with the number of host solves (for a gradient, the backward ones:
one per adjoint CG step of LG-ARAP).
"""

from __future__ import annotations

import concurrent.futures
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from _host_solvers import CACHE
from _suite import Mesh, Table
from _timing import block, clear_factor_cache, median_time, strong

import jaxinterp as ji


def group_profile(mesh: Mesh, table: Table, repeats: int) -> None:
    """Host factorizations of one frame's matrices: the default backend (QDLDL, refactored into a
    kept symbolic analysis) against QDLDL from scratch, cholespy, SciPy's splu and libigl."""
    import igl

    from jaxinterp.geometry._laplacian import corner_laplacian
    from jaxinterp.solve._host_backends import BACKENDS as FACTORS, resolve_backend
    from jaxinterp.solve._host_pattern import Pattern
    from jaxinterp.solve._host_solver import host_threads

    M, lab, res = mesh, mesh.label, mesh.results
    interp = ji.Interpolator(M.V0, M.V1, M.F, "log", ji.LSCM())
    c = M.conn
    weights = [np.asarray(corner_laplacian(interp.soup(t), c).weights) for t in (0.5, 0.45)]
    edges = np.asarray(corner_laplacian(interp.soup(0.5), c).edges)
    pins = np.asarray(c.pins)
    reps = max(3, repeats)
    default = resolve_backend(ji.Cholesky().backend)
    try:
        import cvxopt  # noqa: F401 -- the optional CHOLMOD backend

        extra = ["cholmod"]
    except ImportError:
        extra = []

    def med(fn: Callable[[], Any]) -> float:
        return median_time(fn, repeats=reps, warmup=1)["median_s"]

    igl_lscm = med(lambda: igl.lscm(M.V0, M.F64, M.pins, M.V0[M.pins]))

    def igl_pre():
        data = igl.ARAPData()
        data.energy = igl.ARAP_ENERGY_TYPE_ELEMENTS
        igl.arap_precomputation(M.V0, M.F64, 2, np.array([int(M.pins[0])], np.int32), data)

    igl_arap = med(igl_pre)
    prof: dict[str, Any] = {}
    for kind, lscm, igl_name, igl_s in (
        ("LSCM 2V", True, "igl.lscm (whole call)", igl_lscm),
        ("Laplacian V", False, "igl.arap_precomputation", igl_arap),
    ):
        empty = np.zeros(0, np.int32)
        structure = (
            (np.asarray(c.boundary), np.asarray(c.boundary_next), np.asarray(c.boundary_prev))
            if lscm
            else (empty, empty, empty)
        )
        P = Pattern(edges, *structure, c.n_vertices, lscm)
        data = [P.values(w, pins) for w in weights]
        b = np.random.default_rng(0).standard_normal(P.size if lscm else (P.size, 2))
        scratch = {
            name: med(lambda cls=FACTORS[name], P=P, d=data[1]: cls(P, d))
            for name in ["qdldl", "cholespy", "scipy", *extra]
        }
        # a frame's refactorization into the pattern's kept analysis (the steady state)
        refactor = {}
        for name in [n for n in ["qdldl", *extra] if FACTORS[n].recyclable]:
            f = FACTORS[name](P, data[0])
            refactor[name] = med(lambda f=f, P=P, d=data[1]: f.refactor(P, d))
        assemble = med(lambda P=P: P.values(weights[1], pins))
        ours = refactor.get(default, scratch[default])
        solves = {name: FACTORS[name](P, data[1]) for name in scratch}
        solve = {name: med(lambda f=f, b=b: f.solve(b)) for name, f in solves.items()}
        # T = 8 refactorizations, in the thread pool against one after another
        batch = [FACTORS[default](P, data[0]) for _ in range(8)]

        def refactor_all(parallel: bool, P=P, d=data[1], batch=batch) -> None:
            one = lambda f: f.refactor(P, d)
            list(pool.map(one, batch)) if parallel else [one(f) for f in batch]

        serial = med(lambda: refactor_all(False))
        with concurrent.futures.ThreadPoolExecutor(host_threads()) as pool:
            pooled = med(lambda: refactor_all(True))
        prof[kind] = {
            "scratch": scratch,
            "refactor": refactor,
            "solve": solve,
            "assemble": assemble,
            "igl": igl_s,
            "batch8_serial": serial,
            "batch8_threads": pooled,
            "n": P.size,
            "nnz": P.nnz,
        }
        note = f"{default} refactor (symbolic analysis kept); n {P.size}, nnz {P.nnz}"
        rows = [
            (f"{default} from scratch", scratch[default], "ordering + symbolic + numeric"),
            ("cholespy", scratch["cholespy"], "CHOLMOD simplicial, NESDIS ordering"),
            ("scipy splu symmetric MMD", scratch["scipy"], "Cholesky(backend='scipy')"),
            (igl_name, igl_s, ""),
        ]
        rows += [(f"{n} refactor", refactor[n], "optional backend") for n in extra if n in refactor]
        for name, base, why in rows:
            table.add(
                lab,
                f"profile factor {kind}",
                ours_s=ours,
                baseline=name,
                base_s=base,
                note=note + (f"; {why}" if why else ""),
            )
        table.add(
            lab,
            f"profile factor {kind} T=8",
            ours_s=pooled,
            baseline="8 one after another",
            base_s=serial,
            note=f"{default} refactors in {host_threads()} threads (the GIL released)",
        )
        for name in [n for n in solve if n != default]:
            table.add(
                lab,
                f"profile solve {kind}",
                ours_s=solve[default],
                baseline=f"{name} solve",
                base_s=solve[name],
                note=f"{default}, " + ("1 rhs" if lscm else "2 rhs"),
            )
        table.add(
            lab,
            f"profile assemble {kind}",
            ours_s=assemble,
            baseline=f"{default} refactor",
            base_s=ours,
            note="the pattern's values (one bincount) before each factorization",
        )
    res["profile"] = prof


class HostProbe:
    """The host side of the default solver (the statistics of every live `HostSolver`) while
    active: calls of the callback, factorizations made from scratch and refactored into a kept
    symbolic analysis, their time (matrix assembly included; summed over the threads of a
    batch), and the rest (pattern and cache look-up, hashing, back-substitution, copies)."""

    def __enter__(self) -> HostProbe:
        CACHE.clear()  # resets the statistics; keeps the symbolic analyses (the steady state)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.calls, self.host_s, self.factor_s = CACHE.calls, CACHE.host_s, CACHE.factor_s
        self.analyses, self.refactors = CACHE.analyses, CACHE.refactors
        self.factors = self.analyses + self.refactors

    @property
    def other_s(self) -> float:
        return self.host_s - self.factor_s


def probe_call(fn: Callable[[], Any], repeats: int) -> tuple[float, HostProbe]:
    """Median seconds of `fn()` (cache cleared first) and the host probe of the last call."""
    times = []
    for _ in range(repeats):
        clear_factor_cache()
        with HostProbe() as pr:
            start = time.perf_counter()
            block(fn())
            times.append(time.perf_counter() - start)
    return statistics.median(times), pr


def group_host_profile(mesh: Mesh, table: Table, repeats: int) -> None:
    """Where a frame's and a gradient's time goes: the host solver's share, per part."""
    lab, res = mesh.label, mesh.results
    items = []
    if "lscm chol" in res:
        items.append(("lscm chol frame", lambda: res["lscm chol"]["interp"].solve(0.45), None))
    if "conv" in res.get("arap", {}):
        interp = res["arap"]["conv"]["interp"]
        its = int(interp.solve(0.45).stats["iterations"])
        items.append(("arap conv frame", lambda: interp.solve(0.45), its))
    for name in ("lscm", "arap"):
        g = res.get(f"grad {name}")
        if g and "fns" in g:
            fwd, grad, V0, V1 = g["fns"]
            for case, f in ((f"grad {name} fwd", fwd), (f"grad {name}", grad)):
                items.append((case, lambda f=f, a=(V0, V1): f(strong(0.45), *a), None))
    calls: dict[str, int] = {}
    for case, fn, its in items:
        total, pr = probe_call(fn, max(2, repeats))
        calls[case] = pr.calls
        note = (
            f"{pr.calls} host calls, {pr.factors} factorizations ({pr.refactors} refactored) "
            f"{1e3 * pr.factor_s:.4g} ms with assembly, rest {1e3 * pr.other_s:.3g} ms; "
            f"outside host {1e3 * (total - pr.host_s):.4g} ms"
        )
        if its:
            note += f" ({1e3 * (total - pr.host_s) / its:.3g} ms/it over {its} it)"
        if case in ("grad lscm", "grad arap") and f"{case} fwd" in calls:
            note += f"; backward host solves {pr.calls - calls[f'{case} fwd']}"
        table.add(
            lab,
            f"profile host {case}",
            ours_s=pr.host_s,
            baseline="whole call",
            base_s=total,
            note=note,
        )
        res[f"host {case}"] = {
            "total_s": total,
            "host_s": pr.host_s,
            "factor_s": pr.factor_s,
            "factors": pr.factors,
            "calls": pr.calls,
        }


# --------------------------------------------------------------------------------------------------
# sharding over forced host devices (a subprocess: XLA_FLAGS must be set before JAX starts)
