"""Per-frame time of log blending + LSCM realization (Alg. 4, Sec. 6.1.2) against libigl and SciPy.

    .venv/bin/python benchmarks/bench_lscm.py [--sizes 1000 10000 100000] [--repeats 5]
        [--batch 64] [--batch-max-faces 20000] [--quick] [--json out.json]

For each mesh size (a `triangle` quality triangulation of a unit-area disk, about `--sizes` faces,
deformed by a smooth non-conformal map turned by 1 rad):

- ours: `Interpolator(V0, V1, F, blend="log", realize=LSCM(solver=CG(max_steps=--max-steps)))` (the
  default CG options otherwise; Jacobi-preconditioned CG); the first call `interp(0.5)`
  (tracing + compilation + one run) is reported apart as `compile_s`, then `frame_s` is the median
  of `--repeats` steady-state calls `interp(0.37)` blocked with `block_until_ready`. `cg_steps` are
  the conjugate-gradient iterations of that frame.
- chol (when the library has `jaxinterp.Cholesky`): the same frame with `LSCM(solver=Cholesky())`,
  the host sparse direct solver behind `jax.pure_callback`, each timed frame at a new `t` (no
  factor-cache hits); `chol_diff` is its distance to the CG frame.
- batch: `interp(jnp.linspace(0, 1, B))` (one vmapped call, compile apart) against `B` single calls
  `interp(t)` in a Python loop; both as frames per second (meshes up to `--batch-max-faces`).
- igl: `igl.lscm(V0, F, pins, V0[pins])` on the same mesh with the same two pins: the cost of a
  direct LSCM solve of the same size (libigl factorizes inside every call).
- scipy: the same frame in NumPy/SciPy: the closed-form log blend of the Jacobians, the soup's
  cotangents, `Delta_cor` assembled as CSR, the pinned LSCM system `[[L, -C], [C, L]]` factorized by
  `scipy.sparse.linalg.splu` and solved, then the area normalization and the centroid alignment
  (`scipy_frame_s`, factorization included in every frame); `scipy_solve_s` is the solve alone with
  the factor computed beforehand. Its result is checked against ours (`max_diff`, relative to the
  bounding-box diagonal).

Ratios are times, ours / baseline: below 1 means ours is faster. float64 throughout; the device is
JAX's default (CPU unless a GPU build is installed).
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
import scipy.sparse  # noqa: E402
import scipy.sparse.linalg  # noqa: E402

try:
    import jaxinterp  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from jaxinterp._interpolate import Interpolator  # noqa: E402
from jaxinterp.realize._lscm import LSCM  # noqa: E402
from jaxinterp.solve import _linear_solve  # noqa: E402
from jaxinterp.solve._linear_solve import CG  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _timing import first_call_time, median_time, print_table, write_json  # noqa: E402

T = 0.37


# ------------------------------------------------------------------------------------------------
# Meshes


def signed_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    P = V[F]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def area_centroid(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    A = signed_areas(V, F)
    return np.sum(A[:, None] * V[F].mean(axis=1), axis=0) / np.sum(A)


def disk_mesh(n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A `triangle` ('pq30a') triangulation of a unit-area 64-gon with about `n_faces` faces."""
    import triangle

    n_boundary = 64
    phi = 2 * np.pi * np.arange(n_boundary) / n_boundary
    pts = np.stack([np.cos(phi), np.sin(phi)], axis=1) / np.sqrt(np.pi)
    seg = np.stack([np.arange(n_boundary), (np.arange(n_boundary) + 1) % n_boundary], axis=1)

    def build(max_area: float):
        out = triangle.triangulate({"vertices": pts, "segments": seg}, f"pq30a{max_area:.12f}")
        return np.asarray(out["vertices"], float), np.asarray(out["triangles"], np.int32)

    max_area = 1.6 / n_faces
    V, F = build(max_area)
    V, F = build(max_area * F.shape[0] / n_faces)  # one correction step
    cw = signed_areas(V, F) < 0
    F[cw] = F[cw][:, [0, 2, 1]]
    return V, F


def deform(V: np.ndarray) -> np.ndarray:
    """A smooth, non-conformal, flip-free deformation of the unit disk, turned by 1 rad."""
    z = (V[:, 0] + 1j * V[:, 1]) * np.sqrt(np.pi)
    w = z + 0.12 * z**2 + 0.05j * z**2
    x, y = w.real * 1.35 + 0.15 * np.sin(w.imag), w.imag / 1.2
    c, s = np.cos(1.0), np.sin(1.0)
    return np.stack([c * x - s * y, s * x + c * y], axis=1) / np.sqrt(np.pi) + [0.3, -0.1]


# ------------------------------------------------------------------------------------------------
# The SciPy pipeline


class ScipyLSCM:
    """The same frame as `Interpolator(..., "log", "lscm")` in NumPy and SciPy (`splu`)."""

    def __init__(self, V0, V1, F, conn):
        self.V0, self.V1, self.F = V0, V1, F
        self.n = V0.shape[0]
        E0 = np.stack([V0[F[:, 1]] - V0[F[:, 0]], V0[F[:, 2]] - V0[F[:, 0]]], axis=-1)
        E1 = np.stack([V1[F[:, 1]] - V1[F[:, 0]], V1[F[:, 2]] - V1[F[:, 0]]], axis=-1)
        self.J = E1 @ np.linalg.inv(E0)
        b = np.asarray(conn.boundary)
        nxt, prv = np.asarray(conn.boundary_next), np.asarray(conn.boundary_prev)
        n = self.n
        C = scipy.sparse.coo_matrix(
            (
                np.concatenate([np.full(b.size, 0.5), np.full(b.size, -0.5)]),
                (np.concatenate([b, b]), np.concatenate([nxt, prv])),
            ),
            shape=(n, n),
        ).tocsr()
        self.C = C
        self.pins = np.asarray(conn.pins)
        free = np.ones(2 * n, bool)
        free[np.concatenate([self.pins, self.pins + n])] = False
        self.free = np.flatnonzero(free)
        self.fixed = np.flatnonzero(~free)
        self.u_fixed = np.concatenate([V0[self.pins, 0], V0[self.pins, 1]])
        # Centroid alignment: lumped source areas and the target's rotation.
        A0 = signed_areas(V0, F) / 3
        self.w = np.bincount(F.ravel(), weights=np.repeat(A0, 3), minlength=n)
        self.c0, self.c1 = area_centroid(V0, F), area_centroid(V1, F)
        self.theta = self.angle(V1)

    def angle(self, X):
        p = (self.V0 - self.c0) @ np.array([1, 1j])
        q = (X - area_centroid(X, self.F)) @ np.array([1, 1j])
        return np.angle(np.sum(self.w * np.conj(p) * q))

    def blend(self, t):
        """Closed-form `U Sigma^t V^T` with the `|b| -> 0` limit (an SVD has NaN gradients)."""
        J = self.J
        a = 0.5 * ((J[:, 0, 0] + J[:, 1, 1]) + 1j * (J[:, 1, 0] - J[:, 0, 1]))
        b = 0.5 * ((J[:, 0, 0] - J[:, 1, 1]) + 1j * (J[:, 1, 0] + J[:, 0, 1]))
        ma, mb = np.abs(a), np.abs(b)
        s1, s2 = ma + mb, ma - mb
        f1, f2 = s1**t, s2**t
        small = mb < 1e-8 * ma
        dd = np.where(small, t * ma ** (t - 1), (f1 - f2) / np.where(small, 1.0, s1 - s2))
        at, bt = a / ma * (f1 + f2) / 2, b * dd
        return np.stack(
            [
                np.stack([(at + bt).real, (bt - at).imag], -1),
                np.stack([(at + bt).imag, (at - bt).real], -1),
            ],
            -2,
        )

    def soup(self, t):
        """The soup triangles at `t`: each source triangle mapped by its blended Jacobian."""
        P = self.V0[self.F] - self.V0[self.F][:, :1]
        return np.einsum("fij,fcj->fci", self.blend(t), P)

    def system(self, t, P=None):
        """The pinned LSCM matrix and right-hand side, and the soup's area (`P`: the soup)."""
        F, n = self.F, self.n
        P = self.soup(t) if P is None else P
        u, v = np.roll(P, -1, axis=1) - P, np.roll(P, 1, axis=1) - P
        cross = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
        w = 0.5 * np.sum(u * v, axis=-1) / cross  # (F, 3): weight of the edge opposite corner c
        i = F[:, [1, 2, 0]].ravel()
        j = F[:, [2, 0, 1]].ravel()
        w = w.ravel()
        W = scipy.sparse.coo_matrix(
            (np.concatenate([w, w]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n)
        ).tocsr()
        L = scipy.sparse.diags(np.asarray(W.sum(axis=1)).ravel()) - W
        H = scipy.sparse.bmat([[L, -self.C], [self.C, L]], format="csc")
        A = H[self.free][:, self.free]
        rhs = -H[self.free][:, self.fixed] @ self.u_fixed
        return A.tocsc(), rhs, 0.5 * np.sum(cross[:, 0])

    def unpack(self, x, area):
        """The solution `x` of the free unknowns as `(V, 2)`, scaled to the soup's `area`."""
        n = self.n
        u = np.empty(2 * n)
        u[self.free], u[self.fixed] = x, self.u_fixed
        X = np.stack([u[:n], u[n:]], axis=1)
        c = area_centroid(X, self.F)
        return c + np.sqrt(area / np.sum(signed_areas(X, self.F))) * (X - c)

    def align(self, X, t):
        """The global rigid motion of the `Centroid` rule (Alg. 4 line 12)."""
        c = area_centroid(X, self.F)
        a = t * self.theta - self.angle(X)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return (X - c) @ R.T + (1 - t) * self.c0 + t * self.c1

    def finish(self, x, area, t):
        return self.align(self.unpack(x, area), t)

    def frame(self, t):
        A, rhs, area = self.system(t)
        return self.finish(scipy.sparse.linalg.splu(A).solve(rhs), area, t)


# ------------------------------------------------------------------------------------------------


def bench(n_faces: int, repeats: int, batch: int, batch_max_faces: int, max_steps: int) -> dict:
    import igl

    V0, F = disk_mesh(n_faces)
    V1 = deform(V0)
    size = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0)))
    row: dict = {"faces": int(F.shape[0]), "vertices": int(V0.shape[0])}
    print(f"-- {F.shape[0]} faces, {V0.shape[0]} vertices", flush=True)

    start = time.perf_counter()
    realize = LSCM(solver=CG(max_steps=max_steps))
    interp = Interpolator(V0, V1, F, blend="log", realize=realize)
    row["setup_s"] = time.perf_counter() - start
    row["compile_s"] = first_call_time(interp, 0.5)
    ours = median_time(interp, T, repeats=repeats, warmup=1)
    row["frame_s"] = ours["median_s"]
    frame = interp.solve(T)
    row["cg_steps"] = int(frame.stats["cg_steps"])
    row["converged"] = bool(frame.stats["converged"])
    X = np.asarray(frame.vertices)

    # Ours with the host sparse direct solver, where the library has one (jaxinterp.Cholesky).
    if hasattr(_linear_solve, "Cholesky"):
        chol = Interpolator(V0, V1, F, blend="log", realize=LSCM(solver=_linear_solve.Cholesky()))
        first_call_time(chol, 0.5)
        # Distinct times, so that no frame hits the factor cache of an earlier one.
        times = iter(np.linspace(0.2, 0.8, 4 * repeats + 8))
        row["chol_frame_s"] = median_time(lambda: chol(next(times)), repeats=repeats, warmup=1)[
            "median_s"
        ]
        row["chol_diff"] = float(np.max(np.abs(np.asarray(chol(T)) - X)) / size)

    # Baseline 1: igl.lscm on the same mesh, same pins (factorizes inside every call).
    pins = np.asarray(interp.conn.pins, dtype=np.int64)
    F64 = F.astype(np.int64)
    igl_t = median_time(lambda: igl.lscm(V0, F64, pins, V0[pins]), repeats=repeats, warmup=1)
    row["igl_s"] = igl_t["median_s"]

    # Baseline 2: the SciPy pipeline, per frame with the factorization, and the solve alone.
    sp = ScipyLSCM(V0, V1, F, interp.conn)
    row["scipy_frame_s"] = median_time(sp.frame, T, repeats=repeats, warmup=1)["median_s"]
    A, rhs, area = sp.system(T)
    lu = scipy.sparse.linalg.splu(A)
    row["scipy_solve_s"] = median_time(lu.solve, rhs, repeats=repeats, warmup=1)["median_s"]
    row["max_diff"] = float(np.max(np.abs(sp.finish(lu.solve(rhs), area, T) - X)) / size)

    row["ours/igl"] = row["frame_s"] / row["igl_s"]
    row["ours/scipy"] = row["frame_s"] / row["scipy_frame_s"]
    row["ours/scipy_solve"] = row["frame_s"] / row["scipy_solve_s"]
    if "chol_frame_s" in row:
        row["chol/scipy"] = row["chol_frame_s"] / row["scipy_frame_s"]

    # Batches: one vmapped call against a Python loop of single calls.
    if batch > 0 and F.shape[0] <= batch_max_faces:
        ts = jnp.linspace(0.0, 1.0, batch)
        row["batch_compile_s"] = first_call_time(interp, ts)
        bt = median_time(interp, ts, repeats=max(1, repeats // 2), warmup=0)["median_s"]
        singles = [jnp.asarray(t) for t in np.linspace(0.0, 1.0, batch)]

        def loop():
            return [interp(t) for t in singles]

        lt = median_time(loop, repeats=max(1, repeats // 2), warmup=0)["median_s"]
        row[f"batch{batch}_fps"] = batch / bt
        row[f"single{batch}_fps"] = batch / lt
        row["batch_speedup"] = lt / bt
    print_table([row])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=5, help="steady-state runs per timing")
    parser.add_argument("--batch", type=int, default=64, help="frames per batch (0: skip)")
    parser.add_argument(
        "--batch-max-faces",
        type=int,
        default=20_000,
        help="skip the batch comparison above this many faces (a 100k-face batch of 64 frames"
        " takes minutes on a CPU)",
    )
    parser.add_argument(
        "--max-steps",
        type=int,
        default=50_000,
        help="CG iteration cap (the library's default, 5000, is too few at 100k faces)",
    )
    parser.add_argument("--quick", action="store_true", help="sizes 1000 10000, 3 repeats")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the results here")
    args = parser.parse_args()
    sizes, repeats = args.sizes, args.repeats
    if args.quick:
        sizes = [s for s in sizes if s <= 10_000] or [1_000]
        repeats = min(repeats, 3)
    print(f"JAX backend: {jax.default_backend()} ({jax.devices()[0]}); t = {T}; log + LSCM")
    rows = [bench(n, repeats, args.batch, args.batch_max_faces, args.max_steps) for n in sizes]
    columns = [
        "faces",
        "vertices",
        "compile_s",
        "frame_s",
        "cg_steps",
        "igl_s",
        "scipy_frame_s",
        "scipy_solve_s",
        "ours/igl",
        "ours/scipy",
        "ours/scipy_solve",
        "max_diff",
    ]
    if any("chol_frame_s" in r for r in rows):
        columns += ["chol_frame_s", "chol/scipy", "chol_diff"]
    print("\nPer frame (seconds; ratios are ours / baseline, < 1 means ours is faster):")
    print_table(rows, columns)
    if args.batch > 0:
        print(f"\nBatches of {args.batch} frames (frames per second):")
        print_table(
            rows,
            [
                "faces",
                "batch_compile_s",
                f"batch{args.batch}_fps",
                f"single{args.batch}_fps",
                "batch_speedup",
            ],
        )
    if args.json is not None:
        path = write_json(
            args.json,
            {
                "benchmark": "lscm",
                "t": T,
                "blend": "log",
                "repeats": repeats,
                "batch": args.batch,
                "results": rows,
            },
        )
        print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
