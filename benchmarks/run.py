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
mesh, and gives `ratio = ours / baseline` (below 1: ours is faster). The groups (`--only`), one
file each, whose docstrings say what their rows measure against what:

- `lscm` (`run_lscm.py`): a frame of log + LSCM against `igl.lscm` and a SciPy pipeline;
- `arap` (`run_arap.py`): log + Local/Global ARAP, converged and at fixed iteration counts,
  against a prefactored SciPy pipeline and libigl;
- `bff` (`run_bff.py`): log edge-length blending + BFF;
- `grad` (`run_grad.py`): one gradient of a frame against its forward pass;
- `batch` (`run_batch.py`): one vmapped call of 64 frames against a loop of 64 calls;
- `kernel` (`run_kernel.py`): the blending kernel against NumPy;
- `profile` (`run_profile.py`): the host factorizations and where a frame's time goes;
- `--devices N` (`run_devices.py`): the batched LSCM sharded over N virtual CPU devices.

Shared: `_suite.py` (meshes, the table), `_timing.py` (medians, memory, the ours/baseline
convention, JSON), `_goals.py` (the goals below).

Timing: ours are medians of `--repeats` steady-state calls (`--repeats-large` at >= 50k faces),
blocked with `block_until_ready`, each at a different t in [0.4, 0.6] with the factor cache
cleared first (`_timing.clear_factor_cache`) (numeric factorizations forgotten, symbolic analyses
kept); the first call (t = 0.5: tracing, compilation and
one run) is reported apart as `compile_s` = first call - steady median. Baselines are medians of
the same number of calls after one warm-up.

Memory: `CPU memory_stats()` is not available in JAX, and `tracemalloc` does not see XLA's
buffers, so the process's resident-set high-water mark is read from `/proc/self/status`
(`VmHWM`) after resetting it (`echo 5 > /proc/self/clear_refs`, Linux >= 4.0) at the start of each
case (compile and all its runs included). `peak_MiB` is that high-water mark, `+MiB` its excess
over the resident set at the start of the case (memory already held by the allocator can be
reused, so `+MiB` is a lower bound of what the case needs from scratch). Where the mark cannot be
reset, `getrusage` is used and `+MiB` is the growth of the process maximum (marked `~`).

The goals marked PASS/FAIL below the table are those of `_goals.py` (its docstring lists them).
"""

from __future__ import annotations

import argparse
import gc
import os
import pathlib
import sys
import time
import traceback
from typing import Any

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
try:
    import jaxinterp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from _goals import _mark_goals, goals  # noqa: E402
from _suite import (  # noqa: E402
    COLUMNS,
    T_BATCH,
    Mesh,
    Table,
    error_text,
    generated_mesh,
    log,
    real_meshes,  # noqa: E402
)
from _timing import clear_factor_cache, print_table, write_json  # noqa: E402
from run_arap import group_arap  # noqa: E402
from run_batch import group_batch  # noqa: E402
from run_bff import group_bff  # noqa: E402
from run_devices import devices_worker, run_devices  # noqa: E402
from run_grad import grad_worker, group_grad  # noqa: E402
from run_kernel import group_kernel  # noqa: E402
from run_lscm import group_lscm  # noqa: E402
from run_profile import group_host_profile, group_profile  # noqa: E402

#: The groups, by name (`--only`), in the order they run: per mesh (`lscm`, `arap`, `bff`; on the
#: generated meshes also `grad`, `batch`, `profile`), then `kernel` once.
GROUPS = ("lscm", "arap", "bff", "grad", "batch", "kernel", "profile")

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
        clear_factor_cache()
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


if __name__ == "__main__":
    raise SystemExit(main())
