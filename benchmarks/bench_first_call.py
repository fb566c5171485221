"""What a new user waits for: import, construction, the first frames and batches, each in a fresh
process, with the compilation cache cold and then warm.

    .venv/bin/python benchmarks/bench_first_call.py [--sizes 1000 9000 50000] [--json PATH]
        [--compiler-options '{"xla_cpu_use_fusion_emitters": false}'] [--package-root ROOT]

For each size a generated pair (`ji.demo_mesh("figure", N)` and its Tutte embedding) is written
to a temporary folder, and a worker process (a fresh interpreter, so nothing is compiled yet)
measures, in this order:

- `import`: `import jax, jaxinterp` and the first use of `ji.Interpolator`;
- `build`: `ji.Interpolator(V0, V1, F, realize="lscm")`;
- `first` / `second`: the first LSCM frame (compilation included) and a frame at another `t`;
- `batch16` / `batch16 again`: the first 16-frame batch (a new batch shape compiles) and the next;
- `other size`: building and the first frame of a pair of about 10% more faces (another shape);
- `arap first` / `arap steady`: the first Local/Global ARAP frame of the pair and the median of
  three more;
- `igl.lscm`: libigl's LSCM of the source with the same two pins (median of 5), the baseline.

Each size runs twice in new processes with the same cache folder (`ji.use_compilation_cache`):
`cold` (the folder empty) and `warm` (filled by the cold run: the compiled programs and, where
the package stores them, the traced ones, `jaxinterp-programs`). The goals of the issue "Fast from
the first call", on the 9k-face pair: build + first LSCM frame <= 100 x `igl.lscm` cold and
<= 20 x warm; the first ARAP frame <= 3 x its steady frame + the LSCM figure; the first batch of
16 <= 2 x the first frame.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time


def _worker(folder: pathlib.Path, cache: pathlib.Path, options: dict | None) -> dict[str, float]:
    rows: dict[str, float] = {}
    tic = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    import jaxinterp as ji

    ji.Interpolator  # noqa: B018  (the lazy import of the pipeline)
    rows["import"] = time.perf_counter() - tic
    if hasattr(ji, "use_compilation_cache"):
        ji.use_compilation_cache(cache)
    else:  # a revision before it (to measure the baseline): JAX's own options
        jax.config.update("jax_compilation_cache_dir", str(cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    import numpy as np

    pair = {k: ji.load_mesh(folder / f"{k}.obj") for k in ("source", "target", "other0", "other1")}
    V0, V1, F = pair["source"].vertices, pair["target"].vertices, pair["source"].faces

    def timed(name, fn):
        start = time.perf_counter()
        out = jax.block_until_ready(fn())
        rows[name] = time.perf_counter() - start
        return out

    # `--compiler-options`: every interpolator's programs compiled with them (else the shared ones)
    kw = {} if options is None else {"programs": ji.Programs(compiler_options=options)}
    interp = timed("build", lambda: ji.Interpolator(V0, V1, F, realize="lscm", **kw))
    timed("first", lambda: interp(0.5))
    timed("second", lambda: interp(0.25))
    timed("batch16", lambda: interp(np.linspace(0, 1, 16)))
    timed("batch16 again", lambda: interp(np.linspace(0.01, 0.99, 16)))
    o0, o1 = pair["other0"], pair["other1"]
    timed("other size", lambda: ji.Interpolator(o0.vertices, o1.vertices, o0.faces, **kw)(0.5))
    arap = ji.Interpolator(V0, V1, F, realize="arap", **kw)
    timed("arap first", lambda: arap(0.5))
    steady = []
    for t in (0.3, 0.6, 0.7):
        start = time.perf_counter()
        jax.block_until_ready(arap(t))
        steady.append(time.perf_counter() - start)
    rows["arap steady"] = statistics.median(steady)
    try:
        import igl

        topo = ji.mesh_topology(F, V0.shape[0])
        loop = np.asarray(max(topo.boundary_loops, key=len))
        b = np.array([loop[0], loop[len(loop) // 2]], dtype=np.int64)
        times = []
        for _ in range(5):
            start = time.perf_counter()
            igl.lscm(V0, F.astype(np.int64), b, V0[b])
            times.append(time.perf_counter() - start)
        rows["igl.lscm"] = statistics.median(times)
    except ImportError:
        pass
    return rows


def _pair(folder: pathlib.Path, n_faces: int) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxinterp as ji

    for names, n in ((("source", "target"), n_faces), (("other0", "other1"), int(n_faces * 1.1))):
        mesh = ji.demo_mesh("figure", n)
        V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        ji.save_mesh(folder / f"{names[0]}.obj", V0, F)
        ji.save_mesh(folder / f"{names[1]}.obj", np.asarray(ji.deform.tutte(V0, F)), F)
    return int(ji.load_mesh(folder / "source.obj").faces.shape[0])


def _run_worker(
    folder: pathlib.Path, cache: pathlib.Path, root: str | None, options: str
) -> dict[str, float]:
    """The worker in a fresh interpreter; `root`: another checkout whose `jaxinterp` it imports
    (to measure an earlier revision against this one in the same session)."""
    import os

    env = dict(os.environ)
    if root is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    cmd = [sys.executable, __file__, "--_worker", str(folder), str(cache), options]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"worker failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 9000, 50000])
    parser.add_argument("--json", type=pathlib.Path, default=None)
    parser.add_argument("--package-root", default=None, help="import jaxinterp from here")
    parser.add_argument(
        "--compiler-options",
        default="null",
        help="XLA options for the frame programs, as JSON (ji.Programs(compiler_options=...)),"
        " e.g. '{\"xla_cpu_use_fusion_emitters\": false}'",
    )
    parser.add_argument("--_worker", nargs=3, default=None, help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts._worker:
        folder, cache, options = opts._worker
        print(json.dumps(_worker(pathlib.Path(folder), pathlib.Path(cache), json.loads(options))))
        return

    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from _timing import print_table, write_json

    results, table = [], []
    for size in opts.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            folder, cache = pathlib.Path(tmp), pathlib.Path(tmp) / "xla"
            n_faces = _pair(folder, size)
            for state in ("cold", "warm"):
                rows = _run_worker(folder, cache, opts.package_root, opts.compiler_options)
                results.append({"faces": n_faces, "cache": state, **rows})
                igl_s = rows.get("igl.lscm", float("nan"))
                first = rows["build"] + rows["first"]
                table.append(
                    {
                        "faces": n_faces,
                        "cache": state,
                        **{k: round(v, 3) for k, v in rows.items()},
                        "build+first / igl": round(first / igl_s, 1),
                        "batch16 / first": round(rows["batch16"] / rows["first"], 2),
                        "arap first / (3 steady + lscm)": round(
                            rows["arap first"] / (3 * rows["arap steady"] + first), 2
                        ),
                    }
                )
    print_table(table)
    if opts.json is not None:
        write_json(opts.json, {"first_call": results})


if __name__ == "__main__":
    main()
