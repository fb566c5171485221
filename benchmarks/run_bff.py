"""The `bff` group of `run.py`: log edge-length blending + BFF.

`bff`: log edge-length blending + `ji.BFF()`; no libigl/SciPy BFF exists, so the baselines
are `igl.lscm` (a conformal flattening of the same size) and our `lscm chol`.
"""

from __future__ import annotations

import argparse

import numpy as np
from _suite import Mesh, Table, error_text
from _timing import baseline, ours

import jaxinterp as ji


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
