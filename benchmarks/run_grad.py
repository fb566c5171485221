"""The `grad` group of `run.py`: one gradient of a frame against its forward pass.

`grad lscm` / `grad arap`: one `jax.grad` of `sum(W * frame)` with respect to `(t, V0, V1)`
(implicit derivatives: LG-ARAP's is CG on the Hessian of its energy, preconditioned with the
frame's factor), against the forward pass of the same jitted loss. From
`--grad-subprocess-faces` (50k) on, in a fresh process limited to `--grad-timeout-s`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from _suite import RUN, Mesh, Table, error_text, generated_mesh, log
from _timing import Peak, clear_factor_cache, once, strong

import jaxinterp as ji


class Mem:
    """A memory record with the interface of `Peak` (for results read back from a worker)."""

    def __init__(self, peak_mib: float, plus_mib: float, exact: bool = True):
        self.peak_mib, self.plus_mib, self.exact = peak_mib, plus_mib, exact

    fmt = Peak.fmt


def measure_grads(
    mesh: Mesh,
    ts: np.ndarray,
    emit: Callable[[dict], None] = lambda _: None,
    names: tuple[str, ...] = ("lscm", "arap"),
) -> dict[str, dict[str, Any]]:
    """One `jax.grad` of `sum(W * frame)` w.r.t. `(t, V0, V1)` and the forward of the same loss,
    for log + LSCM and log + LG-ARAP (default options); `emit` is told of every call."""
    W = jnp.asarray(np.random.default_rng(0).standard_normal(mesh.V0.shape))
    F = np.asarray(mesh.F)
    V0, V1 = jnp.asarray(mesh.V0), jnp.asarray(mesh.V1)
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        realize = {"lscm": ji.LSCM, "arap": ji.LocalGlobal}[name]()

        def loss(t, V0, V1, realize=realize):
            return jnp.sum(W * ji.Interpolator(V0, V1, F, "log", realize)(t))

        fwd = jax.jit(loss)
        grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))
        r: dict[str, Any] = {"fns": (fwd, grad, V0, V1)}
        try:
            for kind, fn in (("forward", fwd), ("grad", grad)):
                times = []
                with Peak() as mem:
                    for k, t in enumerate([0.5, *ts]):
                        clear_factor_cache()
                        s, value = once(lambda f=fn, t=t: f(strong(t), V0, V1))
                        if k:
                            times.append(s)
                        else:
                            first = s
                        emit({"name": name, "kind": kind, "t": float(t), "s": s})
                r[kind] = {
                    "s": statistics.median(times),
                    "compile_s": max(first - statistics.median(times), 0.0),
                    "mem": mem,
                }
                if kind == "grad":
                    r["finite"] = all(bool(jnp.all(jnp.isfinite(x))) for x in value)
        except Exception as err:  # noqa: BLE001
            r["error"] = error_text(err)
        out[name] = r
    return out


def grad_worker(n_faces: int, repeats: int) -> None:
    mesh = generated_mesh(n_faces)
    ts = np.linspace(0.4, 0.6, repeats) if repeats > 1 else np.array([0.45])
    emit = lambda d: print("CALL " + json.dumps(d), flush=True)
    for name in ("lscm", "arap"):
        res = measure_grads(mesh, ts, emit, names=(name,))
        for r in res.values():
            r.pop("fns", None)
            for kind in ("forward", "grad"):
                if kind in r:
                    m = r[kind].pop("mem")
                    r[kind]["peak_mib"], r[kind]["plus_mib"] = m.peak_mib, m.plus_mib
        print("RESULT " + json.dumps(res), flush=True)


def grads_in_subprocess(mesh: Mesh, reps: int, timeout: float) -> tuple[dict, str]:
    """`measure_grads` in a fresh process with a time limit: (results, message)."""
    cmd = [sys.executable, str(RUN), "--_grad-worker"]
    cmd += ["--sizes", str(mesh.n_requested), "--repeats", str(reps)]
    log(f"    grad worker (limit {timeout:g} s): {' '.join(cmd[1:])}")
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        stdout, message = proc.stdout, "" if proc.returncode == 0 else f"exit {proc.returncode}"
    except subprocess.TimeoutExpired as err:
        raw = err.stdout or b""
        stdout = raw.decode() if isinstance(raw, bytes) else raw
        message = f"TIMEOUT after {time.perf_counter() - start:.0f} s"
    calls = [json.loads(ln[5:]) for ln in stdout.splitlines() if ln.startswith("CALL ")]
    res: dict[str, Any] = {}
    for ln in stdout.splitlines():
        if ln.startswith("RESULT "):
            res.update(json.loads(ln[7:]))
    for r in res.values():
        for kind in ("forward", "grad"):
            if kind in r:
                r[kind]["mem"] = Mem(r[kind].pop("peak_mib"), r[kind].pop("plus_mib"))
    for name in ("lscm", "arap"):
        if name in res:
            continue
        # what finished before the limit
        done = [c for c in calls if c["name"] == name]
        if not done:
            res[name] = {"error": f"{message or 'no result'}: not started"}
            continue
        text = ", ".join(f"{c['kind']} t={c['t']:.2f} {c['s']:.3g} s" for c in done)
        res[name] = {"error": f"{message}; finished: {text}; the next call did not finish"}
    return res, message


def group_grad(mesh: Mesh, ts: np.ndarray, table: Table, opts: argparse.Namespace) -> None:
    M, lab, res = mesh, mesh.label, mesh.results
    if M.faces >= opts.grad_subprocess_faces:
        out, _ = grads_in_subprocess(M, len(ts), opts.grad_timeout_s)
        where = f"fresh process, limit {opts.grad_timeout_s:g} s"
    else:
        out, where = measure_grads(M, ts), "in process"
    for name, r in out.items():
        if "error" in r or "grad" not in r:
            res[f"grad {name}"] = {"error": r.get("error", "?")}
            table.add(lab, f"grad {name}", note="ERROR " + r.get("error", "?"))
            continue
        f, g = r["forward"], r["grad"]
        res[f"grad {name}"] = {
            "s": g["s"],
            "forward_s": f["s"],
            "mem": g["mem"],
            **({"fns": r["fns"]} if "fns" in r else {}),
        }
        table.add(
            lab,
            f"grad {name}",
            ours_s=g["s"],
            compile_s=g["compile_s"],
            mem=g["mem"],
            baseline="forward (same jitted loss)",
            base_s=f["s"],
            base_mem=f["mem"],
            note=(
                "d/d(t, V0, V1); "
                + ("finite" if r.get("finite") else "NON-FINITE gradient")
                + f"; {where}"
            ),
        )
