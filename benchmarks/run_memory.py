"""Peak memory of a frame against the memory model (`jaxinterp.solve.estimate_memory`).

    .venv/bin/python benchmarks/run_memory.py [--realize lscm,arap] [--sizes 10000 100000]
        [--frames 1 8] [--sequential] [--mesh figure|grid] [--max-gib 6] [--json PATH]
    .venv/bin/python benchmarks/run_memory.py --table PATH   # a --json file against the model

Every case runs in a fresh process (`--_worker`): it imports JAX and jaxinterp, loads the mesh
pair, resets the resident-set high-water mark (`echo 5 > /proc/self/clear_refs`, Linux >= 4.0)
and reads the resident set `base`; it then builds `ji.Interpolator(V0, V1, F, "log", realize,
check_memory=False)` and solves `frames` frames in one call (`t = 0.5` for one frame, else
`linspace(0.3, 0.7, frames)`; `--sequential`: one call per frame), and reads the high-water mark
`VmHWM` of `/proc/self/status`. `growth = VmHWM - base` is what the model predicts (`estimate`,
with `n_frames = frames` and `batch = frames`, or `batch = 1` with `--sequential`); the table
gives both and `ratio = estimate / growth` (below 1: the model under-estimates). Where the mark
cannot be reset, the growth of `getrusage`'s maximum is used (marked `~`).

Meshes: `ji.demo_mesh("figure", N)` (`--mesh figure`, a disk-like outline) or a square grid of
about N faces (`--mesh grid`), each with a smooth non-conformal target (`smooth_target`: a
holomorphic quadratic, an anisotropic stretch and a shear, then a rotation); made once per size
and kept as `.npz` files under `--cache` (default `benchmarks/results/memory_meshes`).

A case whose estimate exceeds `--max-gib` is skipped (so that a run stays within a shared
machine's memory), and every case has a time limit (`--timeout-s`). Cases run one after another,
never two at once. float64, JAX's default device (CPU), the default host solver.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import subprocess
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
try:
    import jaxinterp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(HERE.parent))

REALIZATIONS = ("lscm", "arap", "aeap", "baxter", "bff", "cetm")


def _status(field: str) -> int | None:
    """A `/proc/self/status` field in bytes (`VmHWM`, `VmRSS`), or `None` off Linux."""
    try:
        for line in pathlib.Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def _reset_peak() -> bool:
    try:
        pathlib.Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def smooth_target(V: np.ndarray) -> np.ndarray:
    """A smooth non-conformal deformation of `V` `(n, 2)`: no face flips for a mesh inside the
    unit disk about its centroid (the quadratic's derivative stays away from 0 there)."""
    c = V.mean(axis=0)
    size = np.sqrt(np.mean(np.sum((V - c) ** 2, axis=1))) * 1.5
    z = ((V[:, 0] - c[0]) + 1j * (V[:, 1] - c[1])) / size
    w = z + 0.12 * z**2 + 0.05j * z**2
    x, y = w.real * 1.35 + 0.15 * np.sin(w.imag), w.imag / 1.2
    angle = 2.0
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return np.stack([x, y], axis=1) @ R.T * size + c


def _grid(n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A square grid of about `n_faces` faces (each cell split along alternating diagonals)."""
    k = max(2, round(np.sqrt(n_faces / 2))) + 1  # vertices per side
    s = np.linspace(-1.0, 1.0, k)
    X, Y = np.meshgrid(s, s, indexing="xy")
    V = np.stack([X.ravel(), Y.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(k - 1), np.arange(k - 1), indexing="xy")
    i, j = i.ravel(), j.ravel()
    a, b, c, d = j * k + i, j * k + i + 1, (j + 1) * k + i + 1, (j + 1) * k + i
    even = (i + j) % 2 == 0
    F1 = np.where(even[:, None], np.stack([a, b, c], 1), np.stack([a, b, d], 1))
    F2 = np.where(even[:, None], np.stack([a, c, d], 1), np.stack([b, c, d], 1))
    return V, np.concatenate([F1, F2]).astype(np.int64)


def mesh_pair(kind: str, n_faces: int, cache: pathlib.Path) -> pathlib.Path:
    """The `.npz` file (`V0`, `V1`, `F`) of the pair of about `n_faces` faces, made if missing."""
    path = cache / f"{kind}_{n_faces}.npz"
    if not path.exists():
        import jaxinterp as ji

        if kind == "figure":
            mesh = ji.demo_mesh("figure", n_faces)
            V0, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
        else:
            V0, F = _grid(n_faces)
        V1 = smooth_target(V0)
        e1, e2 = V1[F[:, 1]] - V1[F[:, 0]], V1[F[:, 2]] - V1[F[:, 0]]
        if not np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0):
            raise RuntimeError("the smooth target flipped a face")
        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, V0=V0, V1=V1, F=F)
        tmp.replace(path)
    return path


def worker(path: str, realize: str, frames: int, sequential: bool) -> dict:
    """One case, in this (fresh) process; returns its figures."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import jaxinterp as ji

    data = np.load(path)
    V0, V1, F = data["V0"], data["V1"], data["F"]
    exact = _reset_peak() and _status("VmHWM") is not None
    base = _status("VmRSS") if exact else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    start = time.perf_counter()
    interp = ji.Interpolator(V0, V1, F, "log", realize, check_memory=False)
    if frames == 1:
        ts = [0.5]
    else:
        ts = list(np.linspace(0.3, 0.7, frames))
    if sequential or frames == 1:
        X = [np.asarray(interp(jnp.asarray(t))) for t in ts]
    else:
        X = [np.asarray(interp(jnp.asarray(ts)))]
    seconds = time.perf_counter() - start
    peak = _status("VmHWM") if exact else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {
        "V": int(len(V0)),
        "F": int(len(F)),
        "base": int(base or 0),
        "peak": int(peak or 0),
        "exact": exact,
        "seconds": seconds,
        "finite": bool(all(np.isfinite(x).all() for x in X)),
    }


def run_case(path: pathlib.Path, realize: str, frames: int, sequential: bool, timeout: float):
    cmd = [sys.executable, __file__, "--_worker", str(path), realize, str(frames)]
    if sequential:
        cmd.append("--sequential")
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)  # the default optimization level, as a user's process
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def print_table(rows: list[dict]) -> None:
    """The rows (of `--json` files) as a Markdown table against the model as it is now: the
    measured growth, the estimate and their ratio, by realization, size and frames."""
    from jaxinterp.solve import estimate_memory

    print(
        "| realize | mesh | faces | vertices | frames | measured MB | model MB | model / measured |"
    )
    print("|---|---|---:|---:|---|---:|---:|---:|")
    key = lambda r: (REALIZATIONS.index(r["realize"]), r["mesh"], r["F"], r["batch"], r["frames"])
    for r in sorted(rows, key=key):
        est = estimate_memory(r["V"], r["F"], r["realize"], r["frames"], batch=r["batch"])
        frames = f"{r['frames']}" + (" (1 per call)" if r["batch"] < r["frames"] else "")
        print(
            f"| {r['realize']} | {r['mesh']} | {r['F']} | {r['V']} | {frames} |"
            f" {r['growth'] / 1e6:.0f} | {est / 1e6:.0f} | {est / r['growth']:.2f} |"
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--realize", default="lscm", help=",".join(REALIZATIONS))
    p.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 3e5, 1e6])
    p.add_argument("--frames", type=int, nargs="+", default=[1, 8])
    p.add_argument("--sequential", action="store_true", help="one call per frame")
    p.add_argument("--mesh", choices=("figure", "grid"), default="figure")
    p.add_argument("--max-gib", type=float, default=6.0, help="skip cases estimated above this")
    p.add_argument("--timeout-s", type=float, default=900.0)
    p.add_argument("--cache", type=pathlib.Path, default=HERE / "results" / "memory_meshes")
    p.add_argument("--json", type=pathlib.Path, default=None, help="append the rows (JSON lines)")
    p.add_argument(
        "--table", type=pathlib.Path, default=None, help="only print the rows of a --json file"
    )
    p.add_argument("--_worker", nargs=3, default=None, help=argparse.SUPPRESS)
    opts = p.parse_args(argv)
    if opts._worker:
        path, realize, frames = opts._worker
        print(json.dumps(worker(path, realize, int(frames), opts.sequential)))
        return 0
    if opts.table is not None:
        print_table([json.loads(line) for line in opts.table.read_text().splitlines() if line])
        return 0

    from jaxinterp.solve import estimate_memory

    print("realize  mesh     faces  vertices  frames  growth_MB  estimate_MB  ratio  seconds")
    for realize in opts.realize.split(","):
        for size in opts.sizes:
            path = mesh_pair(opts.mesh, int(size), opts.cache)
            with np.load(path) as data:
                nv, nf = len(data["V0"]), len(data["F"])
            for frames in opts.frames:
                batch = 1 if opts.sequential else frames
                estimate = estimate_memory(nv, nf, realize, frames, batch=batch)
                label = f"{frames}" + (" seq" if opts.sequential and frames > 1 else "")
                head = f"{realize:7s}  {opts.mesh:6s} {nf:8d}  {nv:8d}  {label:>6s}"
                if estimate > opts.max_gib * 2**30:
                    print(f"{head}  skipped: estimate {estimate / 1e6:.0f} MB > --max-gib")
                    continue
                try:
                    r = run_case(path, realize, frames, opts.sequential, opts.timeout_s)
                except (RuntimeError, subprocess.TimeoutExpired) as err:
                    print(f"{head}  ERROR {err}")
                    continue
                growth = r["peak"] - r["base"]
                mark = "" if r["exact"] else "~"
                print(
                    f"{head}  {mark}{growth / 1e6:8.0f}  {estimate / 1e6:11.0f}"
                    f"  {estimate / growth:5.2f}  {r['seconds']:7.1f}",
                    flush=True,
                )
                row = dict(r, realize=realize, mesh=opts.mesh, frames=frames, batch=batch)
                row.update(growth=growth, estimate=estimate)
                if opts.json is not None:
                    opts.json.parent.mkdir(parents=True, exist_ok=True)
                    with opts.json.open("a") as f:
                        f.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
