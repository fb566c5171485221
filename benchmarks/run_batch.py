"""The `batch` group of `run.py`: one vmapped call of 64 frames against a loop of calls.

`batch <r> T=64` (r = lscm, arap and lscm-cg; `--quick`: lscm): one vmapped call `interp(ts)`
of 64 frames against a Python loop of 64 calls `interp(t)`; per-frame milliseconds (frames per
second in the note); meshes up to `--batch-max-faces`. The measured times differ
from the warm-up's and from each other's, and the factor cache is cleared before each
measurement, so no numeric factorization is reused across measurements (the symbolic
analyses of the mesh's sparsity patterns are, as in any run past its first frames). The
note gives the cores busy on average in each (process CPU time over wall time) and the ratio
of CPU time per frame: with N cores a batch cannot beat the loop by more than N over the
loop's cores busy, unless it saves CPU work per frame.
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax.numpy as jnp
import numpy as np
from _suite import T_BATCH, Mesh, Table, error_text, frame_diff
from _timing import Peak, clear_factor_cache, once

import jaxinterp as ji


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
                clear_factor_cache()
                b_first, _ = once(lambda f=interp, w=warm: f(w))
                clear_factor_cache()
                s_first, _ = once(lambda f=interp: f(0.5))
                b_times, l_times, b_cpu, l_cpu = [], [], [], []
                for k in range(opts.batch_repeats):
                    # times differ from the warm-up's and between measurements
                    tb = np.linspace(0.0, 1.0, T_BATCH) * 0.99 + 0.001 * (2 * k + 1)
                    tl = np.linspace(0.0, 1.0, T_BATCH) * 0.99 + 0.001 * (2 * k + 2)
                    clear_factor_cache()
                    c0 = time.process_time()
                    s, Xb = once(lambda f=interp, tb=tb: f(jnp.asarray(tb)))
                    b_times.append(s)
                    b_cpu.append((time.process_time() - c0) / s)
                    clear_factor_cache()
                    c0 = time.process_time()
                    s, Xl = once(lambda f=interp, tl=tl: [f(float(t)) for t in tl])
                    l_times.append(s)
                    l_cpu.append((time.process_time() - c0) / s)
                # the batched and the looped frames must agree (same times)
                clear_factor_cache()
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
