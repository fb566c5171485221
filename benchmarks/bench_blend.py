"""Times `jaxinterp.blend_jacobians` (Alg. 2) against two NumPy implementations.

    .venv/bin/python benchmarks/bench_blend.py [--sizes 10000 100000] [--repeats 20]
        [--json out.json]

For each number of faces and each blend ("log", "linear", "sqrt"):

- jax: `ji.blend_jacobians` jit-compiled ahead of time (the compile time is reported apart), then
  the median of `--repeats` steady-state runs, each blocked with `block_until_ready`;
- np-svd: `numpy.linalg.svd` batched, `U f(Sigma) V^T` (Eq. 12-14);
- np-closed: the same complex closed form as the kernel (`J z = a z + b conj(z)`), vectorized NumPy.

The ratios are times, ours / baseline: below 1 means the JAX kernel is faster. The inputs are random
Jacobians with det > 0 (condition number up to 1e2) and t = 0.37; the three results are checked to
agree before timing. float64 throughout.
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
    import jaxinterp as ji
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
    import jaxinterp as ji

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _timing import compile_jit, median_time, print_table, write_json  # noqa: E402

BLENDS = ("log", "linear", "sqrt")
T = 0.37


def random_jacobians(n: int, seed: int = 0) -> np.ndarray:
    """`R(theta) diag(s1, s2) R(phi)^T` with det > 0, s in [0.1, 10], condition number <= 1e2."""
    rng = np.random.default_rng(seed)
    th, ph = rng.uniform(-np.pi, np.pi, (2, n))
    log_s1 = rng.uniform(-1.0, 2.3, n)
    log_s2 = np.maximum(log_s1 - rng.uniform(0.0, np.log(1e2), n), -2.3)

    def rot(a: np.ndarray) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)

    S = np.zeros((n, 2, 2))
    S[:, 0, 0], S[:, 1, 1] = np.exp(log_s1), np.exp(log_s2)
    return rot(th) @ S @ np.swapaxes(rot(ph), -1, -2)


def _f(s: np.ndarray, t: float, blend: str) -> np.ndarray:
    if blend == "log":
        return s**t
    if blend == "linear":
        return np.sqrt((1 - t) + t * s**2)
    return (1 - t) + t * s


def _f_prime(s: np.ndarray, t: float, blend: str) -> np.ndarray:
    if blend == "log":
        return t * s ** (t - 1)
    if blend == "linear":
        return t * s / np.sqrt((1 - t) + t * s**2)
    return np.full_like(s, t)


def numpy_svd(J: np.ndarray, t: float, blend: str) -> np.ndarray:
    """`U f(Sigma) V^T` with a batched `numpy.linalg.svd`."""
    U, S, Vh = np.linalg.svd(J)
    return (U * _f(S, t, blend)[..., None, :]) @ Vh


def numpy_closed_form(J: np.ndarray, t: float, blend: str) -> np.ndarray:
    """`a/|a| (f(s1)+f(s2))/2 z + b (f(s1)-f(s2))/(s1-s2) conj(z)`, vectorized NumPy."""
    a_re = (J[:, 0, 0] + J[:, 1, 1]) / 2
    a_im = (J[:, 1, 0] - J[:, 0, 1]) / 2
    b_re = (J[:, 0, 0] - J[:, 1, 1]) / 2
    b_im = (J[:, 1, 0] + J[:, 0, 1]) / 2
    m = np.hypot(a_re, a_im)
    nb = np.hypot(b_re, b_im)
    f1, f2 = _f(m + nb, t, blend), _f(m - nb, t, blend)
    p = (f1 + f2) / 2
    conformal = nb <= 1e-8 * m
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(conformal, _f_prime(m, t, blend), (f1 - f2) / np.where(conformal, 1, 2 * nb))
    at_re, at_im = p * a_re / m, p * a_im / m
    bt_re, bt_im = g * b_re, g * b_im
    out = np.empty_like(J)
    out[:, 0, 0] = at_re + bt_re
    out[:, 0, 1] = bt_im - at_im
    out[:, 1, 0] = at_im + bt_im
    out[:, 1, 1] = at_re - bt_re
    return out


def run(sizes: list[int], repeats: int) -> list[dict]:
    rows = []
    for n in sizes:
        J_np = random_jacobians(n)
        J = jnp.asarray(J_np)
        t = jnp.asarray(T)
        for blend in BLENDS:
            compiled, compile_s = compile_jit(ji.blend_jacobians, J, t, blend=blend)
            ours = np.asarray(compiled(J, t))
            svd = numpy_svd(J_np, T, blend)
            closed = numpy_closed_form(J_np, T, blend)
            err_svd = float(np.max(np.abs(ours - svd)))
            err_closed = float(np.max(np.abs(ours - closed)))
            if max(err_svd, err_closed) > 1e-10:
                raise AssertionError(f"{blend}: results disagree ({err_svd:.2e}, {err_closed:.2e})")
            t_jax = median_time(compiled, J, t, repeats=repeats)["median_s"]
            t_svd = median_time(numpy_svd, J_np, T, blend, repeats=repeats)["median_s"]
            t_closed = median_time(numpy_closed_form, J_np, T, blend, repeats=repeats)["median_s"]
            rows.append(
                {
                    "faces": n,
                    "blend": blend,
                    "jax_compile_s": compile_s,
                    "jax_ms": 1e3 * t_jax,
                    "np_svd_ms": 1e3 * t_svd,
                    "np_closed_ms": 1e3 * t_closed,
                    "jax_Mfaces/s": n / t_jax / 1e6,
                    "np_svd_Mfaces/s": n / t_svd / 1e6,
                    "np_closed_Mfaces/s": n / t_closed / 1e6,
                    "ours/np_svd": t_jax / t_svd,
                    "ours/np_closed": t_jax / t_closed,
                    "max_abs_diff_svd": err_svd,
                }
            )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--repeats", type=int, default=20, help="steady-state runs (>= 20)")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.repeats < 20:
        parser.error("--repeats must be >= 20")
    start = time.perf_counter()
    rows = run(args.sizes, args.repeats)
    print(
        f"blend_jacobians at t = {T}, float64, backend {jax.default_backend()}, times ours/baseline"
    )
    print_table(rows)
    print(f"total {time.perf_counter() - start:.1f} s")
    if args.json is not None:
        path = write_json(
            args.json,
            {"benchmark": "blend_jacobians", "t": T, "repeats": args.repeats, "rows": rows},
        )
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
