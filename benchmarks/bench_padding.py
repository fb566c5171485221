"""What padding to size buckets costs a frame, and what it saves on a second mesh.

    .venv/bin/python benchmarks/bench_padding.py [--sizes 1000 9000] [--realize lscm] [--json PATH]

`--realize` takes any realization that pads (`lscm`, `baxter`, `arap`, `aeap`).

For each size, in a fresh process (nothing compiled yet), with a pair `ji.demo_mesh("figure",
N)` -> its Tutte embedding and a second pair of a different size in the same bucket (the
smallest `N' > N` whose padded sizes are the first's):

- `first A`: after a warm-up on a 100-face pair, the first frame of the first pair
  (compilation included), padded and unpadded (`ji.Programs()` and
  `ji.Programs(padding=None)`), with the backend compilations counted through `jax.monitoring`;
- `steady`: the median frame time over 31 distinct `t` (each a new factorization), padded and
  unpadded calls interleaved, in the same run: wall time and the process's CPU time (all
  threads; steadier than wall time on a loaded machine);
- `first B`: the first frame of the second pair (construction included): padded, it reuses
  the program of the first (no backend compilation); unpadded, it compiles again.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time


def _worker(n_faces: int, realize: str) -> dict:
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.monitoring
    import numpy as np

    import jaxinterp as ji
    from jaxinterp._padding import pad_connectivity
    from jaxinterp.geometry._connectivity import connectivity

    compiles: list[float] = []
    event = "/jax/core/compile/backend_compile_duration"
    jax.monitoring.register_event_duration_secs_listener(
        lambda name, secs, **kw: compiles.append(secs) if name == event else None
    )

    def pair(n):
        mesh = ji.demo_mesh("figure", n)
        V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        return V0, np.asarray(ji.deform.tutte(V0, F)), F

    def shape(V, F):
        c = pad_connectivity(connectivity(F, V.shape[0], V), ji.Buckets()).conn
        return (c.n_vertices, *(x.shape for x in jax.tree.leaves(c)))

    A = pair(n_faces)
    key = shape(A[0], A[2])
    B = None
    for n in range(int(n_faces * 1.03), int(n_faces * 1.3), max(1, n_faces // 100)):
        cand = pair(n)
        if cand[2].shape[0] != A[2].shape[0] and shape(cand[0], cand[2]) == key:
            B = cand
            break
    rows: dict = {"faces A": int(A[2].shape[0]), "faces B": None if B is None else len(B[2])}
    rows["padded vertices, faces"] = [key[0], key[1][0]]
    programs = {"padded": ji.Programs(), "unpadded": ji.Programs(padding=None)}
    small = pair(100)  # warm-up: the one-time costs of a process, apart from the measurements
    for progs in programs.values():
        jax.block_until_ready(ji.Interpolator(*small, realize=realize, programs=progs)(0.5))
    interps = {}
    for name, progs in programs.items():
        interps[name] = ji.Interpolator(*A, realize=realize, programs=progs)
        compiles.clear()
        tic = time.perf_counter()
        jax.block_until_ready(interps[name](0.5))
        rows[f"first A {name} s"] = time.perf_counter() - tic
        rows[f"first A {name} compiles"] = len(compiles)
    steady: dict[str, list[float]] = {name: [] for name in interps}
    cpu: dict[str, list[float]] = {name: [] for name in interps}
    for t in np.linspace(0.05, 0.95, 31):
        for name, interp in interps.items():
            tic, tic_cpu = time.perf_counter(), time.process_time()
            jax.block_until_ready(interp(float(t)))
            steady[name].append(time.perf_counter() - tic)
            cpu[name].append(time.process_time() - tic_cpu)
    for name in interps:
        rows[f"steady {name} ms"] = 1e3 * statistics.median(steady[name])
        rows[f"steady {name} cpu ms"] = 1e3 * statistics.median(cpu[name])
    if B is not None:
        for name, progs in programs.items():
            compiles.clear()
            tic = time.perf_counter()
            jax.block_until_ready(ji.Interpolator(*B, realize=realize, programs=progs)(0.5))
            rows[f"first B {name} s"] = time.perf_counter() - tic
            rows[f"first B {name} compiles"] = len(compiles)
            rows[f"first B {name} compile s"] = sum(compiles)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 9000])
    parser.add_argument("--realize", default="lscm")
    parser.add_argument("--json", default=None)
    parser.add_argument("--_worker", type=int, default=None, help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts._worker is not None:
        print(json.dumps(_worker(opts._worker, opts.realize)))
        return
    results = {}
    for n in opts.sizes:
        cmd = [sys.executable, __file__, "--_worker", str(n), "--realize", opts.realize]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr[-3000:])
        results[n] = json.loads(proc.stdout.strip().splitlines()[-1])
        print(n, json.dumps(results[n], indent=1), flush=True)
    if opts.json:
        with open(opts.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
