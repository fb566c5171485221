"""Per-frame time of edge-length blending + BFF / CETM (Alg. 5, Sec. 6.2) next to log + LSCM.

    .venv/bin/python benchmarks/bench_edge.py [--sizes 1000 10000 100000] [--repeats 5]
        [--json out.json]

For each mesh size (a `triangle` quality triangulation of a smooth blob of area pi with about
`--sizes` faces, deformed by a smooth low-distortion map turned by 1 rad: the setting of Sec. 7.2
/ Fig. 8, where BFF is offered as the faster alternative to LSCM), and each of

- `log + lscm`: `Interpolator(V0, V1, F, blend="log", realize="lscm")` (metric blending, Alg. 4),
- `log + bff`: `realize="bff"` (edge-length blending, Alg. 3 + BFF with u_B = 0),
- `log + cetm`: `realize="cetm"` (edge-length blending + CETM Newton + LSCM layout),

the first call `interp(0.5)` (tracing + compilation + one run) is reported apart as `compile_s`,
then `frame_ms` is the median of `--repeats` steady-state calls `interp(0.37)`, blocked with
`block_until_ready`. All in one run, on the same mesh and device. `cg_steps` (and CETM's Newton
`iterations`) are those of the timed frame; `vs_lscm` is the ratio of frame times (below 1: faster
than LSCM). The realizations run with their default options (the `solver` column names the linear
solver type). float64 throughout.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

try:
    import jaxinterp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from jaxinterp._interpolate import Interpolator  # noqa: E402
from jaxinterp.blend._lengths import triangle_inequality_violations  # noqa: E402
from jaxinterp.solve._linear_solve import CG  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _timing import first_call_time, median_time, print_table, write_json  # noqa: E402

T = 0.37
REALIZATIONS = ("lscm", "bff", "cetm")


def blob_mesh(n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A `triangle` ('pq30a') triangulation of a smooth star-shaped outline of area pi with about
    `n_faces` faces (boundary sampled at the mean edge length), counter-clockwise."""
    import triangle

    h = np.sqrt(4 * np.pi / (np.sqrt(3) * n_faces))
    n_boundary = max(24, int(round(2.3 * np.pi / h)))
    phi = 2 * np.pi * np.arange(n_boundary) / n_boundary
    r = 1 + 0.2 * np.cos(3 * phi) + 0.08 * np.sin(5 * phi)
    pts = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    pts *= np.sqrt(
        np.pi
        / (0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1]))
    )
    seg = np.stack([np.arange(n_boundary), (np.arange(n_boundary) + 1) % n_boundary], axis=1)

    def build(max_area: float):
        out = triangle.triangulate({"vertices": pts, "segments": seg}, f"pq30a{max_area:.12f}")
        return np.asarray(out["vertices"], float), np.asarray(out["triangles"], np.int32)

    max_area = 1.6 * np.pi / n_faces
    V, F = build(max_area)
    V, F = build(max_area * F.shape[0] / n_faces)  # one correction step
    P = V[F]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[cw] = F[cw][:, [0, 2, 1]]
    return V, F


def deform(V: np.ndarray) -> np.ndarray:
    """A smooth, low-distortion, flip-free deformation of the area-pi mesh, turned by 1 rad."""
    z = V[:, 0] + 1j * V[:, 1]
    w = z + 0.08 * z**2 + 0.03j * z**2
    x, y = w.real * 1.15 + 0.05 * np.sin(w.imag), w.imag / 1.1
    c, s = np.cos(1.0), np.sin(1.0)
    return np.stack([c * x - s * y, s * x + c * y], axis=1) + [0.3, -0.1]


def _solver_name(realization) -> str:
    opts = getattr(realization, "cg", None)
    return type(opts).__name__ if opts is not None else "?"


def realizations(max_steps: int, rtol: float | None) -> dict[str, object]:
    """The three realizations with their default options, CG's `max_steps` raised (Jacobi CG needs
    O(sqrt(n)) iterations: LSCM's default 5000 is not enough at 100k faces), and optionally one
    common `rtol` (defaults: LSCM 1e-10, BFF 1e-12, CETM's implicit step and layout 1e-12)."""
    from jaxinterp.realize._bff import BFF
    from jaxinterp.realize._cetm import CETM
    from jaxinterp.realize._lscm import LSCM

    def cg(default: float) -> CG:
        return CG(rtol=default if rtol is None else rtol, max_steps=max_steps)

    newton = CG(rtol=1e-8, max_steps=max_steps, throw=False)
    return {
        "lscm": LSCM(solver=cg(1e-10)),
        "bff": BFF(solver=cg(1e-12)),
        "cetm": CETM(solver=cg(1e-12), newton_solver=newton),
    }


def run(sizes: list[int], repeats: int, max_steps: int, rtol: float | None) -> list[dict]:
    rows = []
    methods = realizations(max_steps, rtol)
    for n in sizes:
        V0, F = blob_mesh(n)
        V1 = deform(V0)
        bad = triangle_inequality_violations(V0, V1, F, T, "log")
        if bad.size:
            raise AssertionError(f"log edge blending breaks the triangle inequality on {bad.size}")
        lscm_ms = None
        for realize in REALIZATIONS:
            interp = Interpolator(V0, V1, F, blend="log", realize=methods[realize])
            compile_s = first_call_time(interp, 0.5)
            t = jnp.asarray(T)
            frame_s = median_time(interp, t, repeats=repeats, warmup=1)["median_s"]
            stats = interp.solve(t).stats
            if not bool(stats["converged"]):
                raise AssertionError(f"{realize}: the frame did not converge at n = {n}")
            ms = 1e3 * frame_s
            if realize == "lscm":
                lscm_ms = ms
            rows.append(
                {
                    "faces": F.shape[0],
                    "vertices": V0.shape[0],
                    "method": f"log + {realize}",
                    "solver": _solver_name(interp.realization),
                    "rtol": float(interp.realization.cg.rtol),
                    "compile_s": compile_s,
                    "frame_ms": ms,
                    "vs_lscm": ms / lscm_ms,
                    "cg_steps": int(stats.get("cg_steps", -1)),
                    "iterations": int(stats.get("iterations", 0)),
                }
            )
            print(
                {k: rows[-1][k] for k in ("faces", "method", "compile_s", "frame_ms")}, flush=True
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000])
    parser.add_argument("--repeats", type=int, default=5, help="steady-state frames timed")
    parser.add_argument("--max-steps", type=int, default=100_000, help="CG iteration cap")
    parser.add_argument("--rtol", type=float, default=None, help="one CG rtol for all three")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    rows = run(args.sizes, args.repeats, args.max_steps, args.rtol)
    print(f"per-frame time at t = {T}, float64, backend {jax.default_backend()}")
    print_table(rows)
    print(f"total {time.perf_counter() - start:.1f} s")
    if args.json is not None:
        path = write_json(
            args.json, {"benchmark": "edge_blending", "t": T, "repeats": args.repeats, "rows": rows}
        )
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
