"""The `lscm` group of `run.py`: a frame of log blending + LSCM against libigl and SciPy.

`lscm chol` / `lscm cg`: a frame of log blending + LSCM with the default solver
(`ji.Cholesky()`: QDLDL behind `jax.pure_callback`) and with `ji.CG`, against
`igl.lscm(V0, F, pins, V0[pins])` (the same two pins; libigl assembles and factorizes inside
every call) and against the SciPy pipeline of `bench_lscm.ScipyLSCM` (closed-form blend, the
soup's corner Laplacian, the pinned 2V system factorized by `splu`, area normalization and
alignment: a frame's matrix depends on t, so every frame factorizes).
"""

from __future__ import annotations

import argparse

import bench_lscm
import numpy as np
from _suite import Mesh, Table, error_text, frame_diff
from _timing import baseline, ours

import jaxinterp as ji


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
