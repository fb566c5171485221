"""Forward vs gradient along an optimization trajectory (LG-ARAP's implicit derivative).

    .venv/bin/python benchmarks/bench_trajectory.py [--pair horse] [--steps 12] [--lr 5e-4]
        [--t 0.5] [--repeats 3] [--json out.json]
    .venv/bin/python benchmarks/bench_trajectory.py --compare ROOT_BEFORE ROOT_AFTER [--rounds 1]

The target pose of a coarse real pair (`shared/data/pairs/coarse/NAME_{rest,deformed}.obj`, ~1.5k
faces) is optimized with Adam (hand-written: `lr`, betas 0.9 / 0.999) so that the frame at `t`
through log blending + `ji.LocalGlobal()` (default options, default solver) matches a goal: the
frame at `t` of the same pair with the target stretched by 1.15 / 0.87 about its centroid. The
unknown is an offset `delta` `(V, 2)` of the target, starting at 0, `lr` relative to the
bounding-box diagonal. The iterates move the target away from the pair it started from, so the
forward Local/Global iteration and the adjoint CG both have other work at every iterate.

At every iterate `k` the jitted loss (forward: the frame and its statistics) and the jitted
`jax.value_and_grad` of the loss (forward + adjoint) are timed `repeats` times each, in turn, and
their medians taken (wall and process CPU time apart), the host factor caches
(every live `jaxinterp.solve.HostSolver`) cleared before each call so the gradient does not reuse
the forward's factorization; the gradient's value drives Adam. Printed per iterate: the forward's
Local/Global iteration count, its time, the gradient's time and their ratio (gradient /
forward, the goal being at most 2), the same ratio of process CPU time (less sensitive to other
processes on a shared machine), and the frame's `adjoint_rtol` statistic where the library has
it; at the end the median and the largest ratios. Compile times (the first call of each) are
reported apart. The run stops early, saying so, at an iterate whose frame fails (Adam's steps
can flip a target face: past 11 steps at `lr = 5e-4` on the horse).

`--compare ROOT ...` runs the same trajectory once per package root (a checkout whose
`jaxinterp/` is imported, e.g. the main branch and a work tree), each in its own process with
`PYTHONPATH=ROOT`, `rounds` times in turn, and prints per iterate the median ratios of each root
over its rounds side by side (before/after in one run on the same machine).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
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
from _host_solvers import CACHE  # noqa: E402
from _timing import block, environment, print_table, write_json  # noqa: E402

DATA = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / "pairs" / "coarse"


def load_pair(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rest = ji.load_mesh(DATA / f"{name}_rest.obj")
    target = ji.load_mesh(DATA / f"{name}_deformed.obj")
    return np.asarray(rest.vertices), np.asarray(target.vertices), np.asarray(rest.faces)


def timed(fn, *args) -> tuple[float, float, object]:
    """`(wall seconds, process CPU seconds, result)` of one blocked call, factor cache cleared."""
    CACHE.clear()
    start, cpu = time.perf_counter(), time.process_time()
    out = block(fn(*args))
    return time.perf_counter() - start, time.process_time() - cpu, out


def timed_pair(forward, gradient, x, repeats: int):
    """Median `(wall, CPU)` seconds of `forward(x)` and of `gradient(x)` over `repeats` calls of
    each in turn, and the last results."""
    runs: dict[str, list] = {"fw": [], "fc": [], "gw": [], "gc": []}
    for _ in range(repeats):
        t_fwd, c_fwd, fwd_out = timed(forward, x)
        t_grad, c_grad, grad_out = timed(gradient, x)
        for key, value in zip(runs, (t_fwd, c_fwd, t_grad, c_grad), strict=True):
            runs[key].append(value)
    med = {key: statistics.median(values) for key, values in runs.items()}
    return med, fwd_out, grad_out


def run(name: str, steps: int, lr: float, t: float, repeats: int = 3) -> dict:
    V0, V1, F = load_pair(name)
    diag = float(np.linalg.norm(V0.max(0) - V0.min(0)))
    c = V1.mean(0)
    V_goal = c + (V1 - c) * np.array([1.15, 0.87])
    goal = ji.Interpolator(V0, V_goal, F, "log", "arap")(t)

    def loss(delta):
        frame = ji.Interpolator(V0, V1 + delta, F, "log", "arap").solve(t)
        return jnp.sum((frame.vertices - goal) ** 2), frame.stats

    forward = jax.jit(loss)
    gradient = jax.jit(jax.value_and_grad(loss, has_aux=True))
    delta = jnp.zeros_like(jnp.asarray(V1))
    compile_fwd, _, _ = timed(forward, delta)
    compile_grad, _, _ = timed(gradient, delta)
    m = jnp.zeros_like(delta)
    v = jnp.zeros_like(delta)
    rows = []
    stopped = None
    for k in range(steps):
        try:
            med, (value, stats), (_, g) = timed_pair(forward, gradient, delta, repeats)
        except Exception as error:  # a flipped target face ends the trajectory
            stopped = f"step {k}: {type(error).__name__}: {str(error).splitlines()[0][:200]}"
            print(f"stopped at {stopped}", flush=True)
            break
        t_fwd, c_fwd, t_grad, c_grad = med["fw"], med["fc"], med["gw"], med["gc"]
        rows.append(
            {
                "step": k,
                "loss": float(value),
                "iters": int(stats["iterations"]),
                "fwd_ms": 1e3 * t_fwd,
                "grad_ms": 1e3 * t_grad,
                "ratio": t_grad / t_fwd,
                "cpu_ratio": c_grad / c_fwd,
                "adjoint_rtol": float(stats.get("adjoint_rtol", float("nan"))),
            }
        )
        print(
            f"step {k:2d} loss {float(value):.4e} iters {rows[-1]['iters']:4d} "
            f"fwd {1e3 * t_fwd:8.1f} ms grad {1e3 * t_grad:8.1f} ms ratio {t_grad / t_fwd:5.2f} "
            f"(CPU time {c_grad / c_fwd:5.2f})",
            flush=True,
        )
        m = 0.9 * m + 0.1 * g
        v = 0.999 * v + 0.001 * g**2
        m_hat = m / (1 - 0.9 ** (k + 1))
        v_hat = v / (1 - 0.999 ** (k + 1))
        delta = delta - lr * diag * m_hat / (jnp.sqrt(v_hat) + 1e-12)
    ratios = [r["ratio"] for r in rows]
    cpu_ratios = [r["cpu_ratio"] for r in rows]
    summary = {
        "pair": name,
        "faces": int(F.shape[0]),
        "t": t,
        "lr": lr,
        "repeats": repeats,
        "steps_run": len(rows),
        "stopped": stopped,
        "compile_forward_s": compile_fwd,
        "compile_gradient_s": compile_grad,
        "median_ratio": statistics.median(ratios),
        "max_ratio": max(ratios),
        "median_cpu_ratio": statistics.median(cpu_ratios),
        "max_cpu_ratio": max(cpu_ratios),
        "total_forward_s": sum(r["fwd_ms"] for r in rows) / 1e3,
        "total_gradient_s": sum(r["grad_ms"] for r in rows) / 1e3,
        "goal_ratio_le_2": max(ratios) <= 2.0,
    }
    columns = ["step", "loss", "iters", "fwd_ms", "grad_ms", "ratio", "cpu_ratio", "adjoint_rtol"]
    print_table(rows, columns)
    print(summary)
    return {"rows": rows, "summary": summary}


def compare(roots: list[str], rounds: int, passed: list[str]) -> dict:
    """Runs this benchmark once per root and round (`PYTHONPATH=root`, a process each, roots in
    turn) and prints the per-iterate median ratios of every root side by side."""
    results: dict[str, list[dict]] = {root: [] for root in roots}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for i, root in enumerate(roots):
                out = pathlib.Path(tmp) / f"{i}_{r}.json"
                env = {**os.environ, "PYTHONPATH": str(pathlib.Path(root).resolve())}
                cmd = [sys.executable, __file__, *passed, "--json", str(out)]
                print(f"round {r}: {root}", flush=True)
                subprocess.run(cmd, env=env, check=True)
                results[root].append(json.loads(out.read_text()))
    n = min(len(run["rows"]) for runs in results.values() for run in runs)
    rows = []
    for k in range(n):
        row: dict = {"step": k}
        for i, root in enumerate(roots):
            runs = [run["rows"][k] for run in results[root]]
            row[f"iters_{i}"] = runs[0]["iters"]
            for key in ("ratio", "cpu_ratio"):
                row[f"{key}_{i}"] = statistics.median(x[key] for x in runs)
        rows.append(row)
    print({i: root for i, root in enumerate(roots)})
    columns = ["step"] + [
        f"{c}_{i}" for i in range(len(roots)) for c in ("iters", "ratio", "cpu_ratio")
    ]
    print_table(rows, columns)
    summary = {
        root: {
            "max_ratio": max(row[f"ratio_{i}"] for row in rows),
            "median_ratio": statistics.median(row[f"ratio_{i}"] for row in rows),
            "max_cpu_ratio": max(row[f"cpu_ratio_{i}"] for row in rows),
            "median_cpu_ratio": statistics.median(row[f"cpu_ratio_{i}"] for row in rows),
        }
        for i, root in enumerate(roots)
    }
    print(summary)
    return {"rows": rows, "summary": summary, "runs": results}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", default="horse")
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--t", type=float, default=0.5)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=pathlib.Path)
    parser.add_argument("--compare", nargs="+", metavar="ROOT")
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args(argv)
    if not DATA.exists():
        print(f"skipped: the real pairs are not at {DATA}")
        return
    if args.compare:
        passed = ["--pair", args.pair, "--steps", str(args.steps), "--lr", str(args.lr)]
        passed += ["--t", str(args.t), "--repeats", str(args.repeats)]
        result = compare(args.compare, args.rounds, passed)
    else:
        result = run(args.pair, args.steps, args.lr, args.t, args.repeats)
    if args.json:
        write_json(args.json, {"environment": environment(), **result})


if __name__ == "__main__":
    main()
