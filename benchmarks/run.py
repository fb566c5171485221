"""Speed and scale: one table of per-frame time, memory and throughput against libigl and SciPy.

    .venv/bin/python benchmarks/run.py [--sizes 1000 10000 100000] [--quick] [--json PATH]
        [--only lscm,arap,bff,grad,batch,kernel,profile] [--devices 2] [--repeats 5]
        [--real full|coarse|none] [--batch-max-faces 20000] [--memory-budget-gib G]

Inputs: generated meshes `ji.demo_mesh("blob", n_faces=N)` with the high-distortion target
`ji.deform.tutte(V0, F)`, and (not with `--quick`) the real pairs of `shared/data/pairs`
(`{horse,giraffe,elephant,deer}_{rest,deformed}.obj`, ~9k faces; `--real coarse` for the ~1.5k
versions), each skipped with a message when absent. float64 throughout; JAX's default device
(CPU unless a GPU build is installed).

Every row pairs one of our computations with one baseline measured in the same run, on the same
mesh, and gives `ratio = ours / baseline` (below 1: ours is faster). The rows:

- `lscm chol` / `lscm cg`: a frame of log blending + LSCM with the default solver
  (`ji.Cholesky()`: QDLDL behind `jax.pure_callback`) and with `ji.CG`, against
  `igl.lscm(V0, F, pins, V0[pins])` (the same two pins; libigl assembles and factorizes inside
  every call) and against the SciPy pipeline of `bench_lscm.ScipyLSCM` (closed-form blend, the
  soup's corner Laplacian, the pinned 2V system factorized by `splu`, area normalization and
  alignment: a frame's matrix depends on t, so every frame factorizes).
- `arap conv`: log + `ji.LocalGlobal()` (default: Anderson, rtol 1e-9) to convergence, against
  (i) the SciPy pipeline (`bench_lscm.ScipyLSCM` start, `bench_arap.ScipyLocalGlobal`: the soup's
  pinned Laplacian prefactored once per frame by `splu`, closed-form rotations) iterated plainly
  with the SAME stopping rule and gauge fixing as ours (`||x_{k+1} - x_k||_inf <= rtol
  ||x_{k+1}||_inf`; its iteration count is in the baseline's name); (ii) the same SciPy pipeline
  with the SAME NUMBER of iterations as ours; (iii) libigl `arap_precomputation` +
  `arap_solve(max_iter = our count)` from the same LSCM start (libigl cannot take a soup: its
  rest shape is the source mesh, a same-size problem with the same per-iteration work). A frame
  of ours computes its start and its factorization (the soup changes with t), so libigl's frame
  is `igl.lscm` (its start, timed on the rest mesh with our two pins) + precompute + solve; the
  parts and the solve alone are in the note.
- `arap fixed-k` (k = 10, 50): `LocalGlobal(max_steps=k, throw=False, accelerate=False, rtol=0)`,
  exactly k plain iterations, against libigl and SciPy with k iterations.
- `arap per iteration`: (fixed-50 - fixed-10) / 40 for ours, the SciPy loop and libigl.
- `bff`: log edge-length blending + `ji.BFF()`; no libigl/SciPy BFF exists, so the baselines
  are `igl.lscm` (a conformal flattening of the same size) and our `lscm chol`.
- `grad lscm` / `grad arap`: one `jax.grad` of `sum(W * frame)` with respect to `(t, V0, V1)`
  (implicit derivatives: LG-ARAP's is CG on the Hessian of its energy, preconditioned with the
  frame's factor), against the forward pass of the same jitted loss. From
  `--grad-subprocess-faces` (50k) on, in a fresh process limited to `--grad-timeout-s`.
- `batch <r> T=64` (r = lscm, arap and lscm-cg; `--quick`: lscm): one vmapped call `interp(ts)`
  of 64 frames against a Python loop of 64 calls `interp(t)`; per-frame milliseconds (frames per
  second in the note); meshes up to `--batch-max-faces`. The measured times differ
  from the warm-up's and from each other's, and the factor cache is cleared before each
  measurement, so no numeric factorization is reused across measurements (the symbolic
  analyses of the mesh's sparsity patterns are, as in any run past its first frames). The
  note gives the cores busy on average in each (process CPU time over wall time) and the ratio
  of CPU time per frame: with N cores a batch cannot beat the loop by more than N over the
  loop's cores busy, unless it saves CPU work per frame.
- `kernel log`: `ji.blend_jacobians` (jit, ahead of time) on random Jacobians, against the
  closed-form NumPy kernel and `np.linalg.svd` (`bench_blend`).
- `profile factor/solve/assemble ...` (generated meshes): the host factorizations behind the
  default solver on the matrices our frames factor (the pinned LSCM 2V system and the pinned
  Laplacian): QDLDL refactoring a frame's values into the analysis kept for the sparsity pattern
  (`ours`, the steady state of a run) against QDLDL from scratch (AMD ordering, symbolic and
  numeric), cholespy, SciPy's `splu` told the matrix is symmetric (`ji.Cholesky(backend="scipy")`),
  libigl's whole `lscm` / `arap_precomputation`, and CHOLMOD's supernodal refactorization where
  CVXOPT is installed (`backend="cholmod"`); `... T=8`: eight refactorizations in the host thread
  pool against one after another; the back-substitutions of each backend; the assembly.
- `profile host ...`: where a frame's or a gradient's time goes: the time inside the host
  callback of the default solver (factorizations, assembly, the rest: hashing, cache, solves)
  against the whole call, with the number of host solves (for a gradient, the backward ones:
  one per adjoint CG step of LG-ARAP).
- `batch lscm T=64 2dev` (`--devices 2`): the batched LSCM re-run in a subprocess with
  `XLA_FLAGS=--xla_force_host_platform_device_count=2`, `interp(ts, devices="all")` against the
  one-device call in the same subprocess; the frames must be equal.

Timing: ours are medians of `--repeats` steady-state calls (`--repeats-large` at >= 50k faces),
blocked with `block_until_ready`, each at a different t in [0.4, 0.6] with the factor caches
(every live `jaxinterp.solve.HostSolver`) cleared first (numeric factorizations forgotten,
symbolic analyses kept); the first call (t = 0.5: tracing, compilation and
one run) is reported apart as `compile_s` = first call - steady median. Baselines are medians of
the same number of calls after one warm-up.

Memory: `CPU memory_stats()` is not available in JAX, and `tracemalloc` does not see XLA's
buffers, so the process's resident-set high-water mark is read from `/proc/self/status`
(`VmHWM`) after resetting it (`echo 5 > /proc/self/clear_refs`, Linux >= 4.0) at the start of each
case (compile and all its runs included). `peak_MiB` is that high-water mark, `+MiB` its excess
over the resident set at the start of the case (memory already held by the allocator can be
reused, so `+MiB` is a lower bound of what the case needs from scratch). Where the mark cannot be
reset, `getrusage` is used and `+MiB` is the growth of the process maximum (marked `~`).

Goals of the issue "Speed and scale", marked PASS/FAIL below the table:
(a) `arap conv` at 10k faces no slower than the SciPy prefactored pipeline with the same
    stopping rule, and faster than libigl (precompute + solve) with the same iteration count;
(b) `lscm chol` faster than `igl.lscm`; (c) T = 64 batched >= 2x the throughput of the loop;
(d) the blending kernel within 2x of the best NumPy kernel; (e) one gradient through log + LG-ARAP
at most 3x its forward time; (f) 100k faces end to end (lscm, arap, bff frames) completed with a
peak RSS within `--memory-budget-gib` (default: half of the physical memory, the machine being
shared).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import gc
import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse.linalg  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
try:
    import jaxinterp as ji
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(HERE.parent))
    import jaxinterp as ji
sys.path.insert(0, str(HERE))

import bench_arap  # noqa: E402
import bench_blend  # noqa: E402
import bench_lscm  # noqa: E402
from _host_solvers import CACHE  # noqa: E402
from _timing import block, compile_jit, median_time, print_table, write_json  # noqa: E402

GROUPS = ("lscm", "arap", "bff", "grad", "batch", "kernel", "profile")
DATA = HERE.parents[1] / "shared" / "data" / "pairs"
if not DATA.exists():
    DATA = pathlib.Path("/work/shared/data/pairs")
REAL = ("horse", "giraffe", "elephant", "deer")
FIXED = (10, 50)
T_BATCH = 64
COLUMNS = [
    "mesh",
    "case",
    "ours_ms",
    "compile_s",
    "iters",
    "+MiB",
    "peak_MiB",
    "baseline",
    "base_ms",
    "base+MiB",
    "ratio",
    "goal",
    "note",
]


def log(*msg: Any) -> None:
    print(*msg, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------------
# memory: the resident-set high-water mark of one case


def _status_kib(field: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _maxrss_kib() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB on Linux


class Peak:
    """`with Peak() as m: ...`; then `m.peak_mib` (high-water RSS) and `m.plus_mib` (excess)."""

    def __enter__(self) -> Peak:
        gc.collect()
        self.exact = _reset_hwm() and _status_kib("VmHWM") is not None
        self.start = _status_kib("VmRSS") or 0
        self.max_before = _maxrss_kib()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.exact:
            peak = _status_kib("VmHWM") or 0
            self.peak_mib = peak / 1024
            self.plus_mib = max(peak - self.start, 0) / 1024
        else:
            peak = _maxrss_kib()
            self.peak_mib = peak / 1024
            self.plus_mib = max(peak - self.max_before, 0) / 1024

    def fmt(self) -> tuple[float, float | str]:
        return self.peak_mib, (self.plus_mib if self.exact else f"~{self.plus_mib:.4g}")


# --------------------------------------------------------------------------------------------------
# timing


def steady(fn: Callable[[Any], Any], ts: Any, clear: bool = True) -> tuple[float, Any]:
    """Median seconds of `fn(t)` over the times `ts` (cache cleared before each), last result."""
    times, out = [], None
    for t in ts:
        if clear:
            CACHE.clear()
        start = time.perf_counter()
        out = block(fn(t))
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def strong(t: float) -> jax.Array:
    """`t` as a float64 array that is not weakly typed (so warm-up and timed calls share a trace:
    a Python float is weakly typed and a NumPy scalar is not, and `jax.jit` retraces on that)."""
    return jnp.asarray(np.float64(t))


def once(fn: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    out = block(fn())
    return time.perf_counter() - start, out


def baseline(fn: Callable[[Any], Any], ts: Any) -> dict[str, Any]:
    """One warm-up call, then the median over `ts`, in a `Peak` block."""
    with Peak() as mem:
        fn(ts[0])
        s, out = steady(fn, ts, clear=False)
    return {"s": s, "out": out, "mem": mem}


def ours(make: Callable[[], Any], ts: Any) -> dict[str, Any]:
    """Builds the interpolator, first call at t = 0.5 (compile), then the median over `ts`."""
    with Peak() as mem:
        interp = make()
        CACHE.clear()
        first, _ = once(lambda: interp.solve(0.5))
        s, frame = steady(interp.solve, ts)
    return {
        "s": s,
        "compile_s": max(first - s, 0.0),
        "frame": frame,
        "mem": mem,
        "interp": interp,
    }


def error_text(err: BaseException) -> str:
    lines = [m.strip() for m in str(err).split("\n") if m.strip()]
    text = next((m for m in lines if "rror" in m or "did not" in m), lines[0] if lines else "")
    return f"{type(err).__name__}: {text}"[:160]


# --------------------------------------------------------------------------------------------------
# inputs


class Mesh:
    def __init__(self, label: str, V0: np.ndarray, V1: np.ndarray, F: np.ndarray, generated: bool):
        self.label, self.V0, self.V1, self.F, self.generated = label, V0, V1, F, generated
        self.faces = int(F.shape[0])
        self.diag = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0)))
        self.conn = ji.Interpolator(V0, V1, F, "log", ji.LSCM(solver=ji.CG())).conn
        self.pins = np.asarray(self.conn.pins, dtype=np.int64)
        self.F64 = np.asarray(self.conn.F, dtype=np.int64)
        self.results: dict[str, Any] = {}
        self.n_requested = self.faces


def generated_mesh(n_faces: int) -> Mesh:
    m = ji.demo_mesh("blob", n_faces=n_faces)
    V0 = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int32)
    mesh = Mesh(f"blob-{len(F)}", V0, ji.deform.tutte(V0, F), F, generated=True)
    mesh.n_requested = n_faces
    return mesh


def real_meshes(which: str) -> tuple[list[Mesh], list[str]]:
    if which == "none":
        return [], []
    folder = DATA / "coarse" if which == "coarse" else DATA
    meshes, missing = [], []
    for name in REAL:
        rest, deformed = folder / f"{name}_rest.obj", folder / f"{name}_deformed.obj"
        if not (rest.exists() and deformed.exists()):
            missing.append(f"{name} ({rest.parent})")
            continue
        m0 = ji.load_mesh(rest)
        V1, _ = ji.load_mesh_raw(deformed)
        F = np.asarray(m0.faces, dtype=np.int32)
        V0 = np.asarray(m0.vertices, dtype=np.float64)
        meshes.append(Mesh(f"{name}-{len(F)}", V0, np.asarray(V1[:, :2], np.float64), F, False))
    return meshes, missing


# --------------------------------------------------------------------------------------------------
# rows


class Table:
    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def add(self, mesh: str, case: str, **kw: Any) -> dict[str, Any]:
        row = {"mesh": mesh, "case": case, **kw}
        if "ours_s" in row:
            row["ours_ms"] = 1e3 * row.pop("ours_s")
        if "base_s" in row:
            row["base_ms"] = 1e3 * row.pop("base_s")
        if "ratio" not in row and row.get("ours_ms") and row.get("base_ms"):
            row["ratio"] = row["ours_ms"] / row["base_ms"]
        for key in ("mem", "base_mem"):
            mem = row.pop(key, None)
            if mem is not None:
                peak, plus = mem.fmt()
                if key == "mem":
                    row["peak_MiB"], row["+MiB"] = peak, plus
                else:
                    row["base+MiB"] = plus
        self.rows.append(row)
        shown = {k: row[k] for k in ("mesh", "case", "ours_ms", "baseline", "ratio") if k in row}
        log("   ", {k: (round(v, 4) if isinstance(v, float) else v) for k, v in shown.items()})
        return row


def frame_diff(a: Any, b: Any, diag: float) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / diag)


# --------------------------------------------------------------------------------------------------
# SciPy Local/Global with our stopping rule and gauge


def _lumped(P: np.ndarray, F: np.ndarray, n: int) -> np.ndarray:
    u, v = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area = 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    return np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=n)


def _fix_gauge(X: np.ndarray, ref: np.ndarray, w: np.ndarray) -> np.ndarray:
    """`realize._local_global._fix_gauge` in NumPy: weighted mean and rotation to `ref`."""
    X = X - (w @ X) / np.sum(w)
    re = np.sum(w * (ref[:, 0] * X[:, 0] + ref[:, 1] * X[:, 1]))
    im = np.sum(w * (ref[:, 0] * X[:, 1] - ref[:, 1] * X[:, 0]))
    r = np.hypot(re, im)
    c, s = re / r, -im / r
    return np.stack([c * X[:, 0] - s * X[:, 1], s * X[:, 0] + c * X[:, 1]], axis=1)


class ScipyARAP:
    """log blend + LSCM start + Local/Global ARAP + alignment in NumPy/SciPy (prefactored)."""

    def __init__(self, mesh: Mesh):
        self.mesh = mesh
        self.sp = bench_lscm.ScipyLSCM(mesh.V0, mesh.V1, np.asarray(mesh.conn.F), mesh.conn)
        self.F = np.asarray(mesh.conn.F)
        self.n = mesh.V0.shape[0]
        self.pin = int(mesh.conn.pins[0])

    def start(self, t: float):
        P = self.sp.soup(t)
        A, rhs, area = self.sp.system(t, P)
        X0 = self.sp.unpack(scipy.sparse.linalg.splu(A).solve(rhs), area)
        w = _lumped(P, self.F, self.n)
        ref = X0 - (w @ X0) / np.sum(w)
        return P, ref, w

    def frame(
        self, t: float, *, rtol: float = 1e-9, max_steps: int = 1000, n_iter: int | None = None
    ) -> tuple[np.ndarray, int]:
        """With `n_iter`: exactly that many iterations; else until `||dx|| <= rtol ||x||`."""
        P, ref, w = self.start(t)
        lg = bench_arap.ScipyLocalGlobal(P, self.F, self.n, self.pin)  # factorizes once
        X = ref
        steps = n_iter if n_iter is not None else max_steps
        k = 0
        for k in range(1, steps + 1):  # noqa: B007 -- k is returned
            Y = _fix_gauge(lg.iterate(X, 1), ref, w)
            done = n_iter is None and np.max(np.abs(Y - X)) <= rtol * np.max(np.abs(Y))
            X = Y
            if done:
                break
        return self.sp.align(X, t), k


# --------------------------------------------------------------------------------------------------
# groups


def group_lscm(mesh: Mesh, ts: np.ndarray, table: Table, opts: argparse.Namespace) -> None:
    import igl

    M, lab = mesh, mesh.label
    res = M.results
    # libigl: same mesh size, same two pins, factorizes inside every call.
    igl_r = baseline(lambda t: igl.lscm(M.V0, M.F64, M.pins, M.V0[M.pins]), ts)
    res["igl_lscm"] = igl_r
    sp = bench_lscm.ScipyLSCM(M.V0, M.V1, np.asarray(M.conn.F), M.conn)
    sp_r = baseline(sp.frame, ts)
    for name, solver in (("chol", ji.Cholesky()), ("cg", ji.CG(max_steps=opts.cg_max_steps))):
        case = f"lscm {name}"
        try:
            o = ours(
                lambda s=solver: ji.Interpolator(M.V0, M.V1, M.F, "log", ji.LSCM(solver=s)), ts
            )
        except Exception as err:  # noqa: BLE001 -- a failure is a result to report
            table.add(lab, case, note="ERROR " + error_text(err))
            continue
        res[case] = o
        stats = o["frame"].stats
        iters = int(stats["cg_steps"])
        diff = frame_diff(o["frame"].vertices, sp_r["out"], M.diag)
        if isinstance(solver, ji.CG):
            note = f"Jacobi CG rtol {solver.rtol:g}; |ours-scipy|/diag {diff:.1e}"
        else:
            default = type(ji.LSCM().solver).__name__
            note = f"default solver: {default}; |ours-scipy|/diag {diff:.1e}"
        table.add(
            lab,
            case,
            ours_s=o["s"],
            compile_s=o["compile_s"],
            iters=iters,
            mem=o["mem"],
            baseline="igl.lscm",
            base_s=igl_r["s"],
            base_mem=igl_r["mem"],
            note=note,
        )
        table.add(
            lab,
            case,
            ours_s=o["s"],
            iters=iters,
            mem=o["mem"],
            baseline="scipy splu frame",
            base_s=sp_r["s"],
            base_mem=sp_r["mem"],
            note="factor in every frame",
        )


def group_arap(mesh: Mesh, ts: np.ndarray, table: Table, opts: argparse.Namespace) -> None:
    import igl

    M, lab, res = mesh, mesh.label, mesh.results
    spa = ScipyARAP(M)
    lg_default = ji.LocalGlobal()
    # ours, converged (default options) and at fixed iteration counts
    runs: dict[str, Any] = {}
    configs = {"conv": lg_default}
    configs.update(
        {
            f"fixed-{k}": ji.LocalGlobal(max_steps=k, throw=False, accelerate=False, rtol=0.0)
            for k in FIXED
        }
    )
    for name, lg in configs.items():
        try:
            runs[name] = ours(lambda lg=lg: ji.Interpolator(M.V0, M.V1, M.F, "log", lg), ts)
        except Exception as err:  # noqa: BLE001
            table.add(lab, f"arap {name}", note="ERROR " + error_text(err))
    res["arap"] = runs

    # libigl: the precomputation (factorization) once, then arap_solve from the same start.
    _, ref, _ = spa.start(0.5)
    X0 = np.ascontiguousarray(ref)
    b = np.array([spa.pin], dtype=np.int32)
    with Peak() as igl_pre_mem:
        igl_pre_s = []
        for _ in range(max(1, len(ts))):
            start = time.perf_counter()
            data = igl.ARAPData()
            data.energy = igl.ARAP_ENERGY_TYPE_ELEMENTS
            igl.arap_precomputation(M.V0, M.F64, 2, b, data)
            igl_pre_s.append(time.perf_counter() - start)
    igl_pre = statistics.median(igl_pre_s)
    # A frame of libigl's pipeline also needs its start: igl.lscm (of the rest mesh, 2 pins).
    pins = np.asarray(M.pins, dtype=np.int64)
    igl_start = baseline(lambda t: igl.lscm(M.V0, M.F64, pins, M.V0[pins]), ts)["s"]

    def igl_solve(k: int) -> dict[str, Any]:
        data.max_iter = k
        r = baseline(lambda t: igl.arap_solve(X0[b], data, X0), ts)
        r["s_total"] = igl_start + igl_pre + r["s"]
        return r

    igl_k: dict[int, dict[str, Any]] = {}
    sp_k: dict[int, dict[str, Any]] = {}
    for name, o in runs.items():
        stats = o["frame"].stats
        iters = int(stats["iterations"])
        case = f"arap {name}"
        if name == "conv":
            sp_conv = baseline(
                lambda t: spa.frame(t, rtol=lg_default.rtol, max_steps=lg_default.max_steps), ts
            )
            n_sp = sp_conv["out"][1]
            capped = n_sp >= lg_default.max_steps  # the same cap as ours
            diff = frame_diff(o["frame"].vertices, sp_conv["out"][0], M.diag)
            res["arap_scipy_conv"] = sp_conv
            table.add(
                lab,
                case,
                ours_s=o["s"],
                compile_s=o["compile_s"],
                iters=iters,
                mem=o["mem"],
                baseline=f"scipy plain L/G same rule ({n_sp} it{', cap' if capped else ''})",
                base_s=sp_conv["s"],
                base_mem=sp_conv["mem"],
                note=(
                    f"Anderson; rtol {lg_default.rtol:g}; |ours-scipy|/diag {diff:.1e}"
                    + ("; scipy NOT converged at the iteration cap" if capped else "")
                ),
            )
            sp_same = baseline(lambda t, n=iters: spa.frame(t, n_iter=n), ts)
            res["arap_scipy_same"] = sp_same
            table.add(
                lab,
                case,
                ours_s=o["s"],
                iters=iters,
                mem=o["mem"],
                baseline=f"scipy L/G same iterations ({iters} it)",
                base_s=sp_same["s"],
                base_mem=sp_same["mem"],
                note="scipy not converged at this count",
            )
        else:
            k = int(name.split("-")[1])
            sp_k[k] = baseline(lambda t, k=k: spa.frame(t, n_iter=k), ts)
            table.add(
                lab,
                case,
                ours_s=o["s"],
                compile_s=o["compile_s"],
                iters=iters,
                mem=o["mem"],
                baseline=f"scipy L/G ({k} it)",
                base_s=sp_k[k]["s"],
                base_mem=sp_k[k]["mem"],
            )
        if iters not in igl_k:
            igl_k[iters] = igl_solve(iters)
        r = igl_k[iters]
        table.add(
            lab,
            case,
            ours_s=o["s"],
            iters=iters,
            mem=o["mem"],
            baseline=f"igl lscm+pre+arap_solve ({iters} it)",
            base_s=r["s_total"],
            base_mem=r["mem"],
            note=(
                f"igl lscm {1e3 * igl_start:.4g} + pre {1e3 * igl_pre:.4g} "
                f"(+{igl_pre_mem.plus_mib:.0f} MiB) + solve {1e3 * r['s']:.4g} ms; "
                f"vs solve only x{o['s'] / r['s']:.3g}"
            ),
        )
        if name == "conv":
            res["arap_igl_conv"] = r
    # per-iteration cost: (50 - 10) iterations
    if all(f"fixed-{k}" in runs for k in FIXED):
        k0, k1 = FIXED
        per = (runs[f"fixed-{k1}"]["s"] - runs[f"fixed-{k0}"]["s"]) / (k1 - k0)
        for k in FIXED:
            if k not in igl_k:
                igl_k[k] = igl_solve(k)
        base = {
            "scipy L/G per iteration": (sp_k[k1]["s"] - sp_k[k0]["s"]) / (k1 - k0),
            "igl arap_solve per iteration": (igl_k[k1]["s"] - igl_k[k0]["s"]) / (k1 - k0),
        }
        for name, s in base.items():
            table.add(
                lab,
                "arap per iteration",
                ours_s=per,
                baseline=name,
                base_s=s,
                note=f"(fixed-{k1} - fixed-{k0}) / {k1 - k0}",
            )
        res["arap_per_iteration"] = {"ours": per, **base}


def group_bff(mesh: Mesh, ts: np.ndarray, table: Table, opts: argparse.Namespace) -> None:
    import igl

    M, lab, res = mesh, mesh.label, mesh.results
    try:
        o = ours(lambda: ji.Interpolator(M.V0, M.V1, M.F, "log", ji.BFF()), ts)
    except Exception as err:  # noqa: BLE001
        table.add(lab, "bff", note="ERROR " + error_text(err))
        return
    res["bff"] = o
    igl_r = res.get("igl_lscm") or baseline(
        lambda t: igl.lscm(M.V0, M.F64, M.pins, M.V0[M.pins]), ts
    )
    iters = int(o["frame"].stats["cg_steps"])
    table.add(
        lab,
        "bff",
        ours_s=o["s"],
        compile_s=o["compile_s"],
        iters=iters,
        mem=o["mem"],
        baseline="igl.lscm (no BFF baseline)",
        base_s=igl_r["s"],
        base_mem=igl_r["mem"],
    )
    if "lscm chol" in res:
        table.add(
            lab,
            "bff",
            ours_s=o["s"],
            iters=iters,
            mem=o["mem"],
            baseline="ours lscm chol",
            base_s=res["lscm chol"]["s"],
        )


class Mem:
    """A memory record with the interface of `Peak` (for results read back from a worker)."""

    def __init__(self, peak_mib: float, plus_mib: float, exact: bool = True):
        self.peak_mib, self.plus_mib, self.exact = peak_mib, plus_mib, exact

    fmt = Peak.fmt


def measure_grads(
    mesh: Mesh,
    ts: np.ndarray,
    emit: Callable[[dict], None] = lambda _: None,
    names: tuple[str, ...] = ("lscm", "arap"),
) -> dict[str, dict[str, Any]]:
    """One `jax.grad` of `sum(W * frame)` w.r.t. `(t, V0, V1)` and the forward of the same loss,
    for log + LSCM and log + LG-ARAP (default options); `emit` is told of every call."""
    W = jnp.asarray(np.random.default_rng(0).standard_normal(mesh.V0.shape))
    F = np.asarray(mesh.F)
    V0, V1 = jnp.asarray(mesh.V0), jnp.asarray(mesh.V1)
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        realize = {"lscm": ji.LSCM, "arap": ji.LocalGlobal}[name]()

        def loss(t, V0, V1, realize=realize):
            return jnp.sum(W * ji.Interpolator(V0, V1, F, "log", realize)(t))

        fwd = jax.jit(loss)
        grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))
        r: dict[str, Any] = {"fns": (fwd, grad, V0, V1)}
        try:
            for kind, fn in (("forward", fwd), ("grad", grad)):
                times = []
                with Peak() as mem:
                    for k, t in enumerate([0.5, *ts]):
                        CACHE.clear()
                        s, value = once(lambda f=fn, t=t: f(strong(t), V0, V1))
                        if k:
                            times.append(s)
                        else:
                            first = s
                        emit({"name": name, "kind": kind, "t": float(t), "s": s})
                r[kind] = {
                    "s": statistics.median(times),
                    "compile_s": max(first - statistics.median(times), 0.0),
                    "mem": mem,
                }
                if kind == "grad":
                    r["finite"] = all(bool(jnp.all(jnp.isfinite(x))) for x in value)
        except Exception as err:  # noqa: BLE001
            r["error"] = error_text(err)
        out[name] = r
    return out


def grad_worker(n_faces: int, repeats: int) -> None:
    mesh = generated_mesh(n_faces)
    ts = np.linspace(0.4, 0.6, repeats) if repeats > 1 else np.array([0.45])
    emit = lambda d: print("CALL " + json.dumps(d), flush=True)
    for name in ("lscm", "arap"):
        res = measure_grads(mesh, ts, emit, names=(name,))
        for r in res.values():
            r.pop("fns", None)
            for kind in ("forward", "grad"):
                if kind in r:
                    m = r[kind].pop("mem")
                    r[kind]["peak_mib"], r[kind]["plus_mib"] = m.peak_mib, m.plus_mib
        print("RESULT " + json.dumps(res), flush=True)


def grads_in_subprocess(mesh: Mesh, reps: int, timeout: float) -> tuple[dict, str]:
    """`measure_grads` in a fresh process with a time limit: (results, message)."""
    cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--_grad-worker"]
    cmd += ["--sizes", str(mesh.n_requested), "--repeats", str(reps)]
    log(f"    grad worker (limit {timeout:g} s): {' '.join(cmd[1:])}")
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        stdout, message = proc.stdout, "" if proc.returncode == 0 else f"exit {proc.returncode}"
    except subprocess.TimeoutExpired as err:
        raw = err.stdout or b""
        stdout = raw.decode() if isinstance(raw, bytes) else raw
        message = f"TIMEOUT after {time.perf_counter() - start:.0f} s"
    calls = [json.loads(ln[5:]) for ln in stdout.splitlines() if ln.startswith("CALL ")]
    res: dict[str, Any] = {}
    for ln in stdout.splitlines():
        if ln.startswith("RESULT "):
            res.update(json.loads(ln[7:]))
    for r in res.values():
        for kind in ("forward", "grad"):
            if kind in r:
                r[kind]["mem"] = Mem(r[kind].pop("peak_mib"), r[kind].pop("plus_mib"))
    for name in ("lscm", "arap"):
        if name in res:
            continue
        # what finished before the limit
        done = [c for c in calls if c["name"] == name]
        if not done:
            res[name] = {"error": f"{message or 'no result'}: not started"}
            continue
        text = ", ".join(f"{c['kind']} t={c['t']:.2f} {c['s']:.3g} s" for c in done)
        res[name] = {"error": f"{message}; finished: {text}; the next call did not finish"}
    return res, message


def group_grad(mesh: Mesh, ts: np.ndarray, table: Table, opts: argparse.Namespace) -> None:
    M, lab, res = mesh, mesh.label, mesh.results
    if M.faces >= opts.grad_subprocess_faces:
        out, _ = grads_in_subprocess(M, len(ts), opts.grad_timeout_s)
        where = f"fresh process, limit {opts.grad_timeout_s:g} s"
    else:
        out, where = measure_grads(M, ts), "in process"
    for name, r in out.items():
        if "error" in r or "grad" not in r:
            res[f"grad {name}"] = {"error": r.get("error", "?")}
            table.add(lab, f"grad {name}", note="ERROR " + r.get("error", "?"))
            continue
        f, g = r["forward"], r["grad"]
        res[f"grad {name}"] = {
            "s": g["s"],
            "forward_s": f["s"],
            "mem": g["mem"],
            **({"fns": r["fns"]} if "fns" in r else {}),
        }
        table.add(
            lab,
            f"grad {name}",
            ours_s=g["s"],
            compile_s=g["compile_s"],
            mem=g["mem"],
            baseline="forward (same jitted loss)",
            base_s=f["s"],
            base_mem=f["mem"],
            note=(
                "d/d(t, V0, V1); "
                + ("finite" if r.get("finite") else "NON-FINITE gradient")
                + f"; {where}"
            ),
        )


def group_batch(mesh: Mesh, ts: np.ndarray, table: Table, opts: argparse.Namespace) -> None:
    M, lab, res = mesh, mesh.label, mesh.results
    if M.faces > opts.batch_max_faces:
        table.add(lab, "batch", note=f"skipped: > --batch-max-faces {opts.batch_max_faces}")
        return
    realizations = {"lscm": ji.LSCM, "arap": ji.LocalGlobal, "lscm-cg": None}
    for name in opts.batch_realizations:
        make = realizations[name]
        realize = make() if make is not None else ji.LSCM(solver=ji.CG(max_steps=opts.cg_max_steps))
        case = f"batch {name} T={T_BATCH}"
        try:
            with Peak() as mem:
                interp = ji.Interpolator(M.V0, M.V1, M.F, "log", realize)
                warm = jnp.linspace(0.0, 1.0, T_BATCH)
                CACHE.clear()
                b_first, _ = once(lambda f=interp, w=warm: f(w))
                CACHE.clear()
                s_first, _ = once(lambda f=interp: f(0.5))
                b_times, l_times, b_cpu, l_cpu = [], [], [], []
                for k in range(opts.batch_repeats):
                    # times differ from the warm-up's and between measurements
                    tb = np.linspace(0.0, 1.0, T_BATCH) * 0.99 + 0.001 * (2 * k + 1)
                    tl = np.linspace(0.0, 1.0, T_BATCH) * 0.99 + 0.001 * (2 * k + 2)
                    CACHE.clear()
                    c0 = time.process_time()
                    s, Xb = once(lambda f=interp, tb=tb: f(jnp.asarray(tb)))
                    b_times.append(s)
                    b_cpu.append((time.process_time() - c0) / s)
                    CACHE.clear()
                    c0 = time.process_time()
                    s, Xl = once(lambda f=interp, tl=tl: [f(float(t)) for t in tl])
                    l_times.append(s)
                    l_cpu.append((time.process_time() - c0) / s)
                # the batched and the looped frames must agree (same times)
                CACHE.clear()
                Xc = [interp(float(t)) for t in tb[[0, T_BATCH // 2, -1]]]
            bt, lt = statistics.median(b_times), statistics.median(l_times)
            diff = max(
                frame_diff(Xb[i], Xc[j], M.diag) for j, i in enumerate((0, T_BATCH // 2, -1))
            )
        except Exception as err:  # noqa: BLE001
            table.add(lab, case, note="ERROR " + error_text(err))
            continue
        # Cores busy on average (process CPU time / wall time): on a machine of N cores the
        # speedup cannot exceed N / (the loop's), unless batching saves CPU work per frame.
        b_cores, l_cores = statistics.median(b_cpu), statistics.median(l_cpu)
        res[case] = {"batch_s": bt, "loop_s": lt, "batch_cores": b_cores, "loop_cores": l_cores}
        table.add(
            lab,
            case,
            ours_s=bt / T_BATCH,
            compile_s=max(b_first - bt, 0.0),
            mem=mem,
            baseline=f"loop of {T_BATCH} calls",
            base_s=lt / T_BATCH,
            note=(
                f"{T_BATCH / bt:.3g} vs {T_BATCH / lt:.3g} fps; speedup x{lt / bt:.3g}; "
                f"cores busy {b_cores:.2f} vs {l_cores:.2f}, "
                f"CPU s/frame x{(bt * b_cores) / (lt * l_cores):.3g}; "
                f"|batch-loop|/diag {diff:.0e}"
            ),
        )


def group_kernel(sizes: list[int], table: Table, results: dict[str, Any]) -> None:
    for n in sizes:
        J_np = bench_blend.random_jacobians(n)
        J, t = jnp.asarray(J_np), jnp.asarray(bench_blend.T)
        with Peak() as mem:
            compiled, compile_s = compile_jit(ji.blend_jacobians, J, t, blend="log")
            ours_s = median_time(compiled, J, t, repeats=20)["median_s"]
        err = float(
            np.max(np.abs(np.asarray(compiled(J, t)) - bench_blend.numpy_svd(J_np, 0.37, "log")))
        )
        base = {
            "np closed form": median_time(
                bench_blend.numpy_closed_form, J_np, bench_blend.T, "log", repeats=20
            )["median_s"],
            "np.linalg.svd": median_time(
                bench_blend.numpy_svd, J_np, bench_blend.T, "log", repeats=20
            )["median_s"],
        }
        best = min(base.values())
        results[f"kernel-{n}"] = {"ours": ours_s, **base}
        for name, s in base.items():
            table.add(
                f"random-{n}",
                "kernel log",
                ours_s=ours_s,
                compile_s=compile_s,
                mem=mem,
                baseline=name,
                base_s=s,
                note=f"{n / ours_s / 1e6:.3g} Mfaces/s; |ours-svd| {err:.0e}"
                + ("; best NumPy" if s == best else ""),
            )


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
        CACHE.clear()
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


def devices_worker(n_faces: int, n_devices: int, frames: int, hang_s: float) -> None:
    import faulthandler

    # A hang (seen: the host callbacks of the two devices blocking each other) ends the worker
    # with every thread's traceback on stderr instead of waiting forever.
    faulthandler.dump_traceback_later(hang_s, exit=True)
    mesh = generated_mesh(n_faces)
    # The host solver's callbacks on several CPU devices deadlock (the library refuses them).
    interp = ji.Interpolator(mesh.V0, mesh.V1, mesh.F, "log", ji.LSCM(solver=ji.CG(rtol=1e-12)))
    ts = jnp.asarray(np.linspace(0.0, 1.0, frames) * 0.99 + 0.0005)
    warm = jnp.linspace(0.0, 1.0, frames)
    CACHE.clear()
    once(lambda: interp(warm))
    CACHE.clear()
    one_s, X1 = once(lambda: interp(ts))
    log(f"one device: {one_s:.3g} s")
    CACHE.clear()
    once(lambda: interp(warm, devices="all"))
    CACHE.clear()
    many_s, X2 = once(lambda: interp(ts, devices="all"))
    faulthandler.cancel_dump_traceback_later()
    out = {
        "devices": [str(d) for d in jax.devices()],
        "faces": mesh.faces,
        "label": mesh.label,
        "frames": frames,
        "one_s": one_s,
        "many_s": many_s,
        "max_abs_diff": float(np.max(np.abs(np.asarray(X1) - np.asarray(X2)))),
        "diag": mesh.diag,
        "sharding": str(getattr(X2, "sharding", "")),
    }
    print("RESULT " + json.dumps(out), flush=True)


def _worker(n_devices: int, n_faces: int, frames: int, hang_s: float) -> dict[str, Any]:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n_devices}"
    ).strip()
    cmd = [sys.executable, str(pathlib.Path(__file__).resolve()), "--_devices-worker"]
    cmd += [str(n_devices), "--sizes", str(n_faces), "--_frames", str(frames)]
    cmd += ["--_hang-s", str(hang_s)]
    log(f"--- sharded batch: {' '.join(cmd[1:])}")
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=hang_s + 120)
    wall = time.perf_counter() - start
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode == 0 and lines:
        return {**json.loads(lines[-1][len("RESULT ") :]), "wall_s": wall, "ok_run": True}
    err = proc.stderr or proc.stdout
    hang = "Timeout (" in err
    where = [
        ln.strip()
        for ln in err.splitlines()
        if "jaxinterp" in ln and "File" in ln and "benchmarks" not in ln
    ]
    tail = [ln for ln in err.strip().splitlines() if "Warning" not in ln][-3:]
    return {
        "ok_run": False,
        "hang": hang,
        "wall_s": wall,
        "frames": frames,
        "where": sorted(set(where))[:4],
        "tail": tail,
        "stderr": err[-4000:],
    }


def run_devices(
    n_devices: int, n_faces: int, hang_s: float, table: Table, results: dict[str, Any]
) -> None:
    runs = [_worker(n_devices, n_faces, T_BATCH, hang_s)]
    if not runs[0]["ok_run"]:
        runs.append(_worker(n_devices, n_faces, 8, hang_s))  # does a smaller batch work?
    results["devices"] = runs
    for r in runs:
        case = f"batch lscm T={r['frames']} {n_devices}dev"
        if not r["ok_run"]:
            what = f"HANG (no result in {hang_s:g} s) in " if r["hang"] else "ERROR "
            detail = "; ".join(r["where"]) if r["hang"] else " | ".join(r["tail"])
            r["ok"] = False
            table.add(f"blob-~{n_faces}", case, goal="equal FAIL", note=(what + detail)[:200])
            continue
        rel = r["max_abs_diff"] / r["diag"]
        r["ok"] = len(r["devices"]) == n_devices and rel <= 1e-10
        table.add(
            r["label"],
            case,
            ours_s=r["many_s"] / r["frames"],
            baseline="1 device batched (same subprocess)",
            base_s=r["one_s"] / r["frames"],
            goal="equal " + ("PASS" if r["ok"] else "FAIL"),
            note=(
                f"{len(r['devices'])} devices; max|diff|/diag {rel:.1e}; the sharded time "
                "includes a recompilation (seen: every sharded call compiles anew)"
            ),
        )


# --------------------------------------------------------------------------------------------------
# goals


def goals(meshes: list[Mesh], results: dict[str, Any], opts: argparse.Namespace) -> list[dict]:
    gen = [m for m in meshes if m.generated]
    out: list[dict] = []

    def add(goal: str, text: str, status: str, detail: str) -> None:
        out.append({"goal": goal, "text": text, "status": status, "detail": detail})

    # (a) LG-ARAP converged at ~10k faces
    near = [m for m in gen if 5_000 <= m.faces <= 20_000]
    text = "arap conv @10k <= scipy pipeline (same stopping rule) and < igl (same iterations)"
    m = min(near, key=lambda m: abs(m.faces - 10_000)) if near else None
    if m is None or "arap" not in m.results or "conv" not in m.results["arap"]:
        add("a", text, "NOT RUN", "no ~10k-face arap run")
    else:
        o = m.results["arap"]["conv"]["s"]
        sp = m.results["arap_scipy_conv"]
        ig = m.results["arap_igl_conv"]
        it = int(m.results["arap"]["conv"]["frame"].stats["iterations"])
        ok1, ok2 = o <= sp["s"], o < ig["s_total"]
        add(
            "a",
            text,
            "PASS" if ok1 and ok2 else "FAIL",
            f"{m.label}: ours {1e3 * o:.4g} ms ({it} it, Anderson) vs scipy "
            f"{1e3 * sp['s']:.4g} ms ({sp['out'][1]} plain it, same rule): x{o / sp['s']:.3g} "
            f"[{'PASS' if ok1 else 'FAIL'}]; vs igl lscm+pre+solve({it} it) "
            f"{1e3 * ig['s_total']:.4g} ms: x{o / ig['s_total']:.3g} [{'PASS' if ok2 else 'FAIL'}]",
        )

    def per_size(goal: str, text: str, items: list[tuple[str, float, bool]]) -> None:
        if not items:
            add(goal, text, "NOT RUN", "")
            return
        status = "PASS" if all(ok for _, _, ok in items) else "FAIL"
        detail = "; ".join(f"{lab}: {val} [{'PASS' if ok else 'FAIL'}]" for lab, val, ok in items)
        add(goal, text, status, detail)

    # (b) LSCM vs igl.lscm
    items = []
    for m in gen:
        if "lscm chol" in m.results:
            r = m.results["lscm chol"]["s"] / m.results["igl_lscm"]["s"]
            items.append(
                (
                    m.label,
                    f"{1e3 * m.results['lscm chol']['s']:.4g} vs "
                    f"{1e3 * m.results['igl_lscm']['s']:.4g} ms x{r:.3g}",
                    r < 1,
                )
            )
    per_size("b", "lscm chol faster than igl.lscm", items)

    # (c) batched throughput
    items = []
    for m in gen:
        for key, v in m.results.items():
            if key.startswith("batch "):
                sp = v["loop_s"] / v["batch_s"]
                items.append((f"{m.label} {key}", f"x{sp:.3g}", sp >= 2))
    per_size("c", f"T={T_BATCH} batched >= 2x the loop's throughput", items)

    # (d) kernel
    items = []
    for key, v in results.items():
        if key.startswith("kernel-"):
            best = min(v["np closed form"], v["np.linalg.svd"])
            items.append((key, f"x{v['ours'] / best:.3g} of best NumPy", v["ours"] / best <= 2))
    per_size("d", "blending kernel within 2x of the best NumPy kernel", items)

    # (e) gradient through LG-ARAP
    items = []
    for m in gen:
        g = m.results.get("grad arap")
        if g and "error" in g:
            items.append((m.label, g["error"][:160], False))
        elif g:
            r = g["s"] / g["forward_s"]
            items.append(
                (m.label, f"{1e3 * g['s']:.4g} vs {1e3 * g['forward_s']:.4g} ms x{r:.3g}", r <= 3)
            )
    per_size("e", "grad through log + LG-ARAP <= 3x forward", items)

    # --devices: sharded batch equal to the one-device batch
    runs = results.get("devices")
    if runs:
        first = runs[0]
        text = f"--devices: batched LSCM T={T_BATCH} sharded equals one device"
        parts = []
        for r in runs:
            if r["ok_run"]:
                rel = r["max_abs_diff"] / r["diag"]
                parts.append(
                    f"T={r['frames']} on {len(r['devices'])} devices: max|diff|/diag {rel:.1e}, "
                    f"{r['many_s']:.3g} s vs {r['one_s']:.3g} s on one"
                )
            else:
                parts.append(f"T={r['frames']}: " + ("HANG" if r["hang"] else "ERROR"))
        add("dev", text, "PASS" if first.get("ok") else "FAIL", "; ".join(parts))

    # (f) 100k end to end within memory
    big = [m for m in gen if m.faces >= 50_000]
    budget = opts.memory_budget_gib
    text = f"100k faces end to end (lscm, arap, bff), peak RSS <= {budget:.3g} GiB"
    if not big:
        add("f", text, "NOT RUN", "no >= 50k-face mesh in --sizes")
    else:
        for m in big:
            keys = [k for k in ("lscm chol", "bff") if k in m.results]
            done = {k: m.results[k] for k in keys}
            if "arap" in m.results and "conv" in m.results["arap"]:
                done["arap conv"] = m.results["arap"]["conv"]
            wanted = {"lscm chol", "arap conv", "bff"}
            peaks = {k: v["mem"].peak_mib for k, v in done.items()}
            peak = max(peaks.values(), default=0.0)
            ok = wanted <= set(done) and peak / 1024 <= budget
            missing = sorted(wanted - set(done))
            add(
                "f",
                text,
                "PASS" if ok else "FAIL",
                f"{m.label}: "
                + ", ".join(
                    f"{k} {1e3 * v['s']:.4g} ms peak {peaks[k]:.0f} MiB (+{v['mem'].plus_mib:.0f})"
                    for k, v in done.items()
                )
                + (f"; missing/failed: {missing}" if missing else ""),
            )
    return out


# --------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--quick", action="store_true", help="1k and 10k, 3 repeats (< 3 min)")
    parser.add_argument("--json", type=pathlib.Path, default=None)
    parser.add_argument("--only", type=str, default=",".join(GROUPS), help=",".join(GROUPS))
    parser.add_argument("--devices", type=int, default=0, help="re-run the batch sharded on N")
    parser.add_argument("--devices-faces", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--repeats-large", type=int, default=2, help="repeats at >= 50k faces")
    parser.add_argument("--batch-repeats", type=int, default=None)
    parser.add_argument("--batch-max-faces", type=int, default=20_000)
    parser.add_argument(
        "--batch-realizations", type=str, default=None, help="lscm,arap,lscm-cg (default full)"
    )
    parser.add_argument("--real", choices=("full", "coarse", "none"), default=None)
    parser.add_argument("--kernel-sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--cg-max-steps", type=int, default=100_000)
    parser.add_argument("--memory-budget-gib", type=float, default=None)
    parser.add_argument("--devices-hang-s", type=float, default=90.0, help="worker time limit")
    parser.add_argument(
        "--grad-subprocess-faces",
        type=int,
        default=50_000,
        help="from this size on, the gradients run in a fresh process with --grad-timeout-s",
    )
    parser.add_argument("--grad-timeout-s", type=float, default=240.0)
    parser.add_argument("--_grad-worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--_devices-worker", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--_frames", type=int, default=T_BATCH, help=argparse.SUPPRESS)
    parser.add_argument("--_hang-s", type=float, default=150.0, help=argparse.SUPPRESS)
    opts = parser.parse_args(argv)

    if opts._grad_worker:
        grad_worker(opts.sizes[0], opts.repeats)
        return 0
    if opts._devices_worker:
        devices_worker(opts.sizes[0], opts._devices_worker, opts._frames, opts._hang_s)
        return 0

    only = {g.strip() for g in opts.only.split(",") if g.strip()}
    unknown = only - set(GROUPS)
    if unknown:
        parser.error(f"--only: unknown groups {sorted(unknown)}; choose from {GROUPS}")
    sizes = opts.sizes
    if opts.quick:
        sizes = [s for s in sizes if s <= 10_000] or [1_000, 10_000]
        opts.repeats = min(opts.repeats, 3)
        opts.kernel_sizes = opts.kernel_sizes
    opts.batch_repeats = opts.batch_repeats or (1 if opts.quick else 2)
    opts.batch_realizations = (
        opts.batch_realizations or ("lscm" if opts.quick else "lscm,arap,lscm-cg")
    ).split(",")
    real = opts.real or ("none" if opts.quick else "full")
    if opts.memory_budget_gib is None:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
        opts.memory_budget_gib = total / 2**30 / 2
    out_path = opts.json or HERE / "results" / ("run_quick.json" if opts.quick else "run.json")

    t_start = time.perf_counter()
    load0 = os.getloadavg()
    header = (
        f"jaxinterp benchmarks/run.py: JAX {jax.__version__} {jax.default_backend()} "
        f"({jax.devices()[0]}), {os.cpu_count()} CPUs, load {load0[0]:.2f}; float64; "
        f"sizes {sizes}; repeats {opts.repeats} (>=50k: {opts.repeats_large}); "
        f"groups {','.join(g for g in GROUPS if g in only)}"
    )
    log(header)
    table = Table()
    results: dict[str, Any] = {}
    meshes: list[Mesh] = []
    for n in sizes:
        start = time.perf_counter()
        meshes.append(generated_mesh(n))
        log(f"mesh {meshes[-1].label}: {time.perf_counter() - start:.2f} s")
    reals, missing = real_meshes(real)
    skipped = []
    if real == "none":
        skipped.append("real pairs skipped (--quick or --real none)")
    for name in missing:
        skipped.append(f"real pair {name} not found: skipped")
    meshes += reals

    for mesh in meshes:
        reps = opts.repeats if mesh.faces < 50_000 else opts.repeats_large
        ts = np.linspace(0.4, 0.6, reps) if reps > 1 else np.array([0.45])
        log(f"--- {mesh.label}: {mesh.V0.shape[0]} vertices, {mesh.faces} faces, {reps} repeats")
        groups = [("lscm", group_lscm), ("arap", group_arap), ("bff", group_bff)]
        if mesh.generated:
            groups += [("grad", group_grad), ("batch", group_batch)]
        for name, fn in groups:
            if name not in only:
                continue
            start = time.perf_counter()
            try:
                fn(mesh, ts, table, opts)
            except Exception as err:  # noqa: BLE001 -- keep the table going
                traceback.print_exc()
                table.add(mesh.label, name, note="ERROR " + error_text(err))
            log(f"  {name}: {time.perf_counter() - start:.1f} s")
        if "profile" in only and mesh.generated:
            start = time.perf_counter()
            try:
                group_profile(mesh, table, reps)
                group_host_profile(mesh, table, reps)
            except Exception as err:  # noqa: BLE001
                traceback.print_exc()
                table.add(mesh.label, "profile", note="ERROR " + error_text(err))
            log(f"  profile: {time.perf_counter() - start:.1f} s")
        CACHE.clear()
        gc.collect()
    if "kernel" in only:
        start = time.perf_counter()
        group_kernel(opts.kernel_sizes, table, results)
        log(f"  kernel: {time.perf_counter() - start:.1f} s")
    if opts.devices > 1:
        faces = opts.devices_faces if opts.devices_faces else min(sizes)
        run_devices(opts.devices, faces, opts.devices_hang_s, table, results)

    goal_rows = goals(meshes, results, opts)
    _mark_goals(table.rows, meshes, goal_rows)
    elapsed = time.perf_counter() - t_start
    load1 = os.getloadavg()

    print(header)
    print(
        "ratio = ours / baseline (< 1: ours faster); times are medians in ms, compile apart; "
        "+MiB: RSS high-water above the case's start (peak_MiB: absolute)"
    )
    for line in skipped:
        print(line)
    text = print_table(table.rows, COLUMNS)
    print("\nGoals (issue 'Speed and scale'):")
    for g in goal_rows:
        print(f"  ({g['goal']}) {g['status']:7s} {g['text']}")
        if g["detail"]:
            print(f"      {g['detail']}")
    print(
        f"\ntotal {elapsed:.0f} s; load average {load0[0]:.2f} at start, {load1[0]:.2f} at end "
        f"({os.cpu_count()} CPUs, shared)"
    )
    payload = {
        "benchmark": "speed_and_scale",
        "argv": sys.argv[1:] if argv is None else argv,
        "sizes": sizes,
        "repeats": opts.repeats,
        "repeats_large": opts.repeats_large,
        "memory_method": "VmHWM after /proc/self/clear_refs=5 per case (getrusage fallback)",
        "rows": table.rows,
        "goals": goal_rows,
        "skipped": skipped,
        "elapsed_s": elapsed,
        "loadavg": [load0, load1],
        "table": text,
    }
    path = write_json(out_path, payload)
    print(f"wrote {path}")
    return 0


def _mark_goals(rows: list[dict], meshes: list[Mesh], goal_rows: list[dict]) -> None:
    """Marks the rows each goal is judged on with the goal's letter and that row's verdict."""
    near = [m for m in meshes if m.generated and 5_000 <= m.faces <= 20_000]
    m10 = min(near, key=lambda m: abs(m.faces - 10_000)).label if near else None
    big = {m.label for m in meshes if m.generated and m.faces >= 50_000}
    f_status = next((g["status"] for g in goal_rows if g["goal"] == "f"), "")
    f_rows = {
        ("lscm chol", "igl.lscm"),
        ("arap conv", "scipy plain L/G same rule"),
        ("bff", "igl.lscm"),
    }
    for row in rows:
        case, base, ratio = row["case"], str(row.get("baseline", "")), row.get("ratio")
        generated = row["mesh"].startswith("blob-")
        marks = []
        if ratio is not None:
            if (
                row["mesh"] == m10
                and case == "arap conv"
                and ("same rule" in base or "igl" in base)
            ):
                ok = ratio <= 1 if "same rule" in base else ratio < 1
                marks.append(f"(a) {'PASS' if ok else 'FAIL'}")
            elif generated and case == "lscm chol" and base == "igl.lscm":
                marks.append(f"(b) {'PASS' if ratio < 1 else 'FAIL'}")
            elif generated and case.startswith("batch ") and "dev" not in case:
                marks.append(f"(c) {'PASS' if ratio <= 0.5 else 'FAIL'}")
            elif case == "kernel log" and "best NumPy" in str(row.get("note", "")):
                marks.append(f"(d) {'PASS' if ratio <= 2 else 'FAIL'}")
            elif generated and case == "grad arap":
                marks.append(f"(e) {'PASS' if ratio <= 3 else 'FAIL'}")
        if row["mesh"] in big and (case, base.split(" (")[0]) in f_rows:
            marks.append(f"(f) {f_status}")
        if marks:
            row["goal"] = " ".join(marks)


if __name__ == "__main__":
    raise SystemExit(main())
