"""The `kernel` group of `run.py`: the blending kernel against NumPy.

`kernel log`: `ji.blend_jacobians` (jit, ahead of time) on random Jacobians, against the
closed-form NumPy kernel and `np.linalg.svd` (`bench_blend`).
"""

from __future__ import annotations

from typing import Any

import bench_blend
import jax.numpy as jnp
import numpy as np
from _suite import Table
from _timing import Peak, compile_jit, median_time

import jaxinterp as ji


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
