"""Times log blending + Local/Global ARAP (Sec. 6.1.3) against libigl and a SciPy Local/Global.

    .venv/bin/python benchmarks/bench_arap.py [--sizes 1000 10000 100000] [--no-real]
        [--repeats 5] [--batch 64] [--json out.json]

Per mesh (generated `ji.demo_mesh("figure", n_faces=N)` with target `ji.deform.tutte`, and the
coarse real pairs horse, giraffe, elephant with their deformed pose), at t = 0.5, float64:

- ours, whole frame (`Interpolator(..., blend="log", realize=...).solve(0.5)`: blend, soup, the
  LSCM start, the iterations and the alignment, with the library's default linear solver, which
  is printed: a host Cholesky factorization on the CPU, CG elsewhere), for
  - `anderson`: `LocalGlobal(max_steps=5000, throw=False)` (safeguarded Anderson, the default
    rtol) to convergence (the `converged` column says whether it got there),
  - `plain`: the same with `accelerate=False` (the same stopping rule),
  - `fixed-10`, `fixed-50`: `LocalGlobal(max_steps=N, throw=False, accelerate=False, rtol=0)`,
    exactly N plain iterations;
- ours, iterations only: N jitted `LocalGlobal.step`s (`lax.fori_loop`) from the LSCM start,
  the part that the baselines compute, for N = 10, 50 and the plain iteration's count;
- libigl: `igl.arap_precomputation` (timed apart) + `igl.arap_solve` with `max_iter = N` from the
  same start and the same pinned vertex. libigl cannot take a triangle soup, so its rest shape is
  the source mesh: a same-size ARAP problem with the same per-iteration work (one rotation per
  triangle, one prefactored cotan-Laplacian solve), not the same problem;
- scipy: the same Local/Global as ours on the same soup (closed-form 2x2 rotations in NumPy, the
  pinned cotan Laplacian of the soup prefactored once by `scipy.sparse.linalg.splu`, timed apart);
  its result after 10 iterations is checked against ours (up to the rigid motion of our gauge);
- `grad`: one `jax.grad` of `sum(W * frame)` with respect to `(t, V0, V1)` (implicit adjoint),
  against the forward frame;
- `batch`: frames per second of one `solve` of `--batch` times in [0, 1] (one vmapped call).

Compile times (first call minus a steady call, or ahead-of-time `compile_jit`) are reported apart
from the steady-state medians. Ratios are times, ours / baseline: below 1 means ours is faster.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse  # noqa: E402
import scipy.sparse.linalg  # noqa: E402

try:
    import jaxinterp as ji
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
    import jaxinterp as ji

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _timing import (  # noqa: E402
    block,
    compile_jit,
    first_call_time,
    median_time,
    print_table,
    write_json,
)

T = 0.5
FIXED = (10, 50)
MAX_STEPS = 5000  # "to convergence": the default rtol, a cap high enough for plain iteration
DATA = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data"
REAL = ("horse", "giraffe", "elephant")


# --------------------------------------------------------------------------------------------------
# inputs


def generated(n_faces: int) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    mesh = ji.demo_mesh("figure", n_faces=n_faces)
    V0 = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int32)
    return f"figure-{len(F)}", V0, ji.deform.tutte(V0, F), F


def real_pair(name: str) -> tuple[str, np.ndarray, np.ndarray, np.ndarray] | None:
    rest = DATA / "pairs" / "coarse" / f"{name}_rest.obj"
    deformed = DATA / "pairs" / "coarse" / f"{name}_deformed.obj"
    if not (rest.exists() and deformed.exists()):
        return None
    m0 = ji.load_mesh(rest)
    V1, _ = ji.load_mesh_raw(deformed)
    F = np.asarray(m0.faces, dtype=np.int32)
    return f"{name}-{len(F)}", np.asarray(m0.vertices), np.asarray(V1[:, :2], dtype=np.float64), F


# --------------------------------------------------------------------------------------------------
# the SciPy Local/Global baseline (the same iteration as `LocalGlobal.step`, on the same soup)


class ScipyLocalGlobal:
    """Local/Global ARAP of a triangle soup `P` `(F, 3, 2)` with one pinned vertex, in NumPy/SciPy.

    Local step: `J_f = E_x E_p^{-1}`, rotation `a / |a|` with `a = ((J00 + J11) + i (J10 - J01))/2`.
    Global step: `L x = B (w T_f (p_i - p_j))`, `L` the cotan Laplacian of the soup's corner
    weights `w = cot / 2`, the pinned row and column removed, `splu`-factored once.
    """

    def __init__(self, P: np.ndarray, F: np.ndarray, n: int, pin: int):
        self.F, self.n, self.pin = F, n, pin
        e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
        Ep = np.stack([e1, e2], axis=-1)
        self.Ep_inv = np.linalg.inv(Ep)
        # cotangent of the angle at corner c, from its two edges.
        u = np.roll(P, -1, axis=1) - P
        v = np.roll(P, 1, axis=1) - P
        cross = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
        cot = np.sum(u * v, axis=-1) / cross
        w = 0.5 * cot  # (F, 3): the weight of the edge opposite corner c
        i = np.roll(F, -1, axis=1).ravel()
        j = np.roll(F, 1, axis=1).ravel()
        d = (np.roll(P, -1, axis=1) - np.roll(P, 1, axis=1)).reshape(-1, 2)  # p_i - p_j
        self.wd = (w.ravel()[:, None] * d).reshape(-1, 3, 2)
        m = 3 * len(F)
        self.B = scipy.sparse.csr_matrix(
            (np.r_[np.ones(m), -np.ones(m)], (np.r_[i, j], np.r_[np.arange(m), np.arange(m)])),
            shape=(n, m),
        )
        wr = w.ravel()
        L = scipy.sparse.coo_matrix(
            (np.r_[wr, wr, -wr, -wr], (np.r_[i, j, i, j], np.r_[i, j, j, i])), shape=(n, n)
        ).tocsr()
        self.free = np.flatnonzero(np.arange(n) != pin)
        self.L_fp = L[self.free][:, [pin]]
        start = time.perf_counter()
        self.lu = scipy.sparse.linalg.splu(L[self.free][:, self.free].tocsc())
        self.factor_s = time.perf_counter() - start

    def iterate(self, X: np.ndarray, n_iter: int) -> np.ndarray:
        X = np.array(X, dtype=np.float64)
        F = self.F
        for _ in range(n_iter):
            Q = X[F]
            Ex = np.stack([Q[:, 1] - Q[:, 0], Q[:, 2] - Q[:, 0]], axis=-1)
            J = Ex @ self.Ep_inv
            re = 0.5 * (J[:, 0, 0] + J[:, 1, 1])
            im = 0.5 * (J[:, 1, 0] - J[:, 0, 1])
            r = np.hypot(re, im)
            c, s = re / r, im / r
            flux = np.empty_like(self.wd)  # T_f (w (p_i - p_j))
            flux[..., 0] = c[:, None] * self.wd[..., 0] - s[:, None] * self.wd[..., 1]
            flux[..., 1] = s[:, None] * self.wd[..., 0] + c[:, None] * self.wd[..., 1]
            b = self.B @ flux.reshape(-1, 2)
            rhs = b[self.free] - self.L_fp @ X[[self.pin]]
            X[self.free] = self.lu.solve(rhs)
        return X


# --------------------------------------------------------------------------------------------------
# helpers


def rigid_fit(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """`A` moved by the rotation and translation that best fit it to `B`."""
    a, b = A - A.mean(axis=0), B - B.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    return a @ (U @ D @ Vt) + B.mean(axis=0)


def timed(fn, *args, repeats: int):
    """`(first call seconds, steady median seconds, result)`."""
    first = first_call_time(fn, *args)
    steady = median_time(fn, *args, repeats=repeats, warmup=0)["median_s"]
    return first, steady, block(fn(*args))


def frame_fn(interp):
    return lambda t: interp.solve(t)


def bench_mesh(label, V0, V1, F, *, repeats: int, batch: int, do_grad: bool) -> list[dict]:
    import igl

    rows: list[dict] = []
    diag = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0)))
    t = jnp.asarray(T)

    def row(method, **kw):
        r = {"mesh": label, "faces": len(F), "method": method, **kw}
        rows.append(r)
        return r

    # ours, whole frames
    configs = {
        "anderson": ji.LocalGlobal(max_steps=MAX_STEPS, throw=False),
        "plain": ji.LocalGlobal(max_steps=MAX_STEPS, throw=False, accelerate=False),
        **{
            f"fixed-{n}": ji.LocalGlobal(max_steps=n, throw=False, accelerate=False, rtol=0.0)
            for n in FIXED
        },
    }
    print(
        f"{label}: linear solver {type(configs['anderson'].solver).__name__}, rtol "
        f"{configs['anderson'].rtol}"
    )
    frames = {}
    for name, lg in configs.items():
        interp = ji.Interpolator(V0, V1, F, blend="log", realize=lg)
        first, steady, frame = timed(frame_fn(interp), t, repeats=repeats)
        frames[name] = frame
        its = int(frame.stats["iterations"])
        row(
            f"ours {name}",
            iterations=its,
            time_s=steady,
            compile_s=max(first - steady, 0.0),
            energy=float(frame.stats["energy"]),
            converged=bool(frame.stats["converged"]),
        )
    n_plain = int(frames["plain"].stats["iterations"])
    n_anderson = int(frames["anderson"].stats["iterations"])
    print(
        f"{label}: Anderson {n_anderson} iterations in {rows[0]['time_s']:.3g} s, plain "
        f"{n_plain} in {rows[1]['time_s']:.3g} s (energies {rows[0]['energy']:.6e} / "
        f"{rows[1]['energy']:.6e})"
    )

    # the common start and the fixed arguments of the iteration
    lg = ji.LocalGlobal(accelerate=False)
    interp = ji.Interpolator(V0, V1, F, blend="log", realize=lg)
    X0, args, _ = eqx.filter_jit(lg.initial)(interp, t)
    X0 = block(X0)
    X0_np = np.asarray(X0)
    pin = int(args.conn.pins[0])
    counts = sorted({*FIXED, n_plain})

    # libigl: precomputation once (the factorization does not depend on max_iter)
    Fi = np.asarray(F, dtype=np.int64)
    b = np.array([pin], dtype=np.int32)
    start = time.perf_counter()
    data = igl.ARAPData()
    data.energy = igl.ARAP_ENERGY_TYPE_ELEMENTS
    igl.arap_precomputation(np.asarray(V0), Fi, 2, b, data)
    igl_pre = time.perf_counter() - start

    # scipy: factor once
    start = time.perf_counter()
    sp = ScipyLocalGlobal(np.asarray(args.P), np.asarray(F), V0.shape[0], pin)
    sp_pre = time.perf_counter() - start

    for n in counts:
        steps = lambda X, args, n=n: jax.lax.fori_loop(0, n, lambda _, Y: lg.step(Y, args), X)
        compiled, compile_s = compile_jit(steps, X0, args)
        ours_s = median_time(compiled, X0, args, repeats=repeats, warmup=1)["median_s"]
        X_ours = np.asarray(compiled(X0, args))

        data.max_iter = n
        igl_s = median_time(
            lambda: igl.arap_solve(X0_np[b], data, X0_np), repeats=repeats, warmup=1
        )["median_s"]
        sp_s = median_time(lambda n=n: sp.iterate(X0_np, n), repeats=repeats, warmup=1)["median_s"]
        X_sp = sp.iterate(X0_np, n)
        agree = float(np.max(np.linalg.norm(rigid_fit(X_ours, X_sp) - X_sp, axis=1)) / diag)
        row(
            f"iterations-{n}",
            iterations=n,
            time_s=ours_s,
            compile_s=compile_s,
            igl_s=igl_s,
            igl_pre_s=igl_pre,
            scipy_s=sp_s,
            scipy_pre_s=sp_pre,
            vs_igl=ours_s / igl_s,
            vs_scipy=ours_s / sp_s,
            ours_vs_scipy_err=agree,
        )

    # one gradient (implicit adjoint) against the forward frame
    if do_grad:
        W = jnp.asarray(np.random.default_rng(0).standard_normal(V0.shape))
        Fj = np.asarray(F)

        def loss(t, V0, V1):
            return jnp.sum(W * ji.Interpolator(V0, V1, Fj, blend="log", realize="arap")(t))

        grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))
        fwd = jax.jit(loss)
        a = (t, jnp.asarray(V0), jnp.asarray(V1))
        f_first, f_s, _ = timed(fwd, *a, repeats=repeats)
        try:
            g_first, g_s, g = timed(grad, *a, repeats=repeats)
        except Exception as err:  # noqa: BLE001 -- a failed gradient is a result to report
            message = str(err).split("\n")
            reason = next((m for m in message if "Error" in m and "Traceback" not in m), message[0])
            print(f"{label}: jax.grad failed: {reason.strip()[:200]}")
            row("grad (implicit)", forward_s=f_s, error=reason.strip()[:120])
        else:
            finite = all(bool(jnp.all(jnp.isfinite(x))) for x in g)
            row(
                "grad (implicit)",
                time_s=g_s,
                compile_s=max(g_first - g_s, 0.0),
                forward_s=f_s,
                grad_over_forward=g_s / f_s,
                error="" if finite else "non-finite gradient",
            )

    # a batch of frames in one vmapped call
    if batch:
        interp = ji.Interpolator(V0, V1, F, blend="log", realize="arap")
        ts = jnp.linspace(0.0, 1.0, batch)
        first, steady, frame = timed(frame_fn(interp), ts, repeats=max(1, repeats // 2))
        row(
            f"batch-{batch}",
            time_s=steady,
            compile_s=max(first - steady, 0.0),
            fps=batch / steady,
            per_frame_s=steady / batch,
            iterations=int(np.max(frame.stats["iterations"])),
        )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--no-real", action="store_true", help="skip the coarse real pairs")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, default=64, help="frames in the batch (0: skip)")
    parser.add_argument("--no-grad", action="store_true")
    parser.add_argument("--json", type=pathlib.Path)
    opts = parser.parse_args(argv)

    inputs = [generated(n) for n in opts.sizes]
    if not opts.no_real:
        inputs += [p for p in (real_pair(name) for name in REAL) if p is not None]
    rows = []
    for label, V0, V1, F in inputs:
        print(f"--- {label}: {V0.shape[0]} vertices, {len(F)} faces", flush=True)
        rows += bench_mesh(
            label, V0, V1, F, repeats=opts.repeats, batch=opts.batch, do_grad=not opts.no_grad
        )

    print("\nwhole frames (log blending, LG-ARAP, t = 0.5; compile apart):")
    print_table(
        [r for r in rows if r["method"].startswith("ours")],
        ["mesh", "method", "iterations", "converged", "time_s", "compile_s", "energy"],
    )
    print("\niterations only, from the same LSCM start (ratios: ours / baseline):")
    print_table(
        [r for r in rows if r["method"].startswith("iterations")],
        [
            "mesh",
            "iterations",
            "time_s",
            "igl_s",
            "scipy_s",
            "vs_igl",
            "vs_scipy",
            "compile_s",
            "igl_pre_s",
            "scipy_pre_s",
            "ours_vs_scipy_err",
        ],
    )
    extra = [r for r in rows if r["method"].startswith(("grad", "batch"))]
    if extra:
        print("\ngradient and batch:")
        print_table(
            extra,
            [
                "mesh",
                "method",
                "time_s",
                "compile_s",
                "forward_s",
                "grad_over_forward",
                "fps",
                "per_frame_s",
                "iterations",
                "error",
            ],
        )
    if opts.json:
        write_json(opts.json, {"t": T, "rows": rows})
        print(f"\nwrote {opts.json}")


if __name__ == "__main__":
    main()
