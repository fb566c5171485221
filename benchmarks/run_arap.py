"""The `arap` group of `run.py`: log blending + Local/Global ARAP against SciPy and libigl.

`arap conv`: log + `ji.LocalGlobal()` (default: Anderson, rtol 1e-9) to convergence, against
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

`arap fixed-k` (k = 10, 50): `LocalGlobal(max_steps=k, throw=False, accelerate=False, rtol=0)`,
exactly k plain iterations, against libigl and SciPy with k iterations.

`arap per iteration`: (fixed-50 - fixed-10) / 40 for ours, the SciPy loop and libigl.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import bench_arap
import bench_lscm
import numpy as np
import scipy.sparse.linalg
from _suite import FIXED, Mesh, Table, error_text, frame_diff
from _timing import Peak, baseline, ours

import jaxinterp as ji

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
