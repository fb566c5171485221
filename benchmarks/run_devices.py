"""`run.py --devices N`: the batched LSCM sharded over N (virtual) CPU devices.

`batch lscm T=64 2dev` (`--devices 2`): the batched LSCM re-run in a subprocess with
`XLA_FLAGS=--xla_force_host_platform_device_count=2`, `interp(ts, devices="all")` against the
one-device call in the same subprocess; the frames must be equal.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from _suite import RUN, T_BATCH, Table, generated_mesh, log
from _timing import clear_factor_cache, once

import jaxinterp as ji


def devices_worker(n_faces: int, n_devices: int, frames: int, hang_s: float) -> None:
    import faulthandler

    # A hang (seen: the host callbacks of the two devices blocking each other) ends the worker
    # with every thread's traceback on stderr instead of waiting forever.
    faulthandler.dump_traceback_later(hang_s, exit=True)
    mesh = generated_mesh(n_faces)
    # The host solver's callbacks on several CPU devices deadlock (the library refuses them).
    interp = ji.Interpolator(mesh.V0, mesh.V1, mesh.F, "log", ji.LSCM(solver=ji.CG(rtol=1e-12)))
    ts = jnp.asarray(np.linspace(0.0, 1.0, frames) * 0.99 + 0.0005)
    warm = jnp.linspace(0.0, 1.0, frames)
    clear_factor_cache()
    once(lambda: interp(warm))
    clear_factor_cache()
    one_s, X1 = once(lambda: interp(ts))
    log(f"one device: {one_s:.3g} s")
    clear_factor_cache()
    once(lambda: interp(warm, devices="all"))
    clear_factor_cache()
    many_s, X2 = once(lambda: interp(ts, devices="all"))
    faulthandler.cancel_dump_traceback_later()
    out = {
        "devices": [str(d) for d in jax.devices()],
        "faces": mesh.faces,
        "label": mesh.label,
        "frames": frames,
        "one_s": one_s,
        "many_s": many_s,
        "max_abs_diff": float(np.max(np.abs(np.asarray(X1) - np.asarray(X2)))),
        "diag": mesh.diag,
        "sharding": str(getattr(X2, "sharding", "")),
    }
    print("RESULT " + json.dumps(out), flush=True)


def _worker(n_devices: int, n_faces: int, frames: int, hang_s: float) -> dict[str, Any]:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n_devices}"
    ).strip()
    cmd = [sys.executable, str(RUN), "--_devices-worker"]
    cmd += [str(n_devices), "--sizes", str(n_faces), "--_frames", str(frames)]
    cmd += ["--_hang-s", str(hang_s)]
    log(f"--- sharded batch: {' '.join(cmd[1:])}")
    start = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=hang_s + 120)
    wall = time.perf_counter() - start
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode == 0 and lines:
        return {**json.loads(lines[-1][len("RESULT ") :]), "wall_s": wall, "ok_run": True}
    err = proc.stderr or proc.stdout
    hang = "Timeout (" in err
    where = [
        ln.strip()
        for ln in err.splitlines()
        if "jaxinterp" in ln and "File" in ln and "benchmarks" not in ln
    ]
    tail = [ln for ln in err.strip().splitlines() if "Warning" not in ln][-3:]
    return {
        "ok_run": False,
        "hang": hang,
        "wall_s": wall,
        "frames": frames,
        "where": sorted(set(where))[:4],
        "tail": tail,
        "stderr": err[-4000:],
    }


def run_devices(
    n_devices: int, n_faces: int, hang_s: float, table: Table, results: dict[str, Any]
) -> None:
    runs = [_worker(n_devices, n_faces, T_BATCH, hang_s)]
    if not runs[0]["ok_run"]:
        runs.append(_worker(n_devices, n_faces, 8, hang_s))  # does a smaller batch work?
    results["devices"] = runs
    for r in runs:
        case = f"batch lscm T={r['frames']} {n_devices}dev"
        if not r["ok_run"]:
            what = f"HANG (no result in {hang_s:g} s) in " if r["hang"] else "ERROR "
            detail = "; ".join(r["where"]) if r["hang"] else " | ".join(r["tail"])
            r["ok"] = False
            table.add(f"blob-~{n_faces}", case, goal="equal FAIL", note=(what + detail)[:200])
            continue
        rel = r["max_abs_diff"] / r["diag"]
        r["ok"] = len(r["devices"]) == n_devices and rel <= 1e-10
        table.add(
            r["label"],
            case,
            ours_s=r["many_s"] / r["frames"],
            baseline="1 device batched (same subprocess)",
            base_s=r["one_s"] / r["frames"],
            goal="equal " + ("PASS" if r["ok"] else "FAIL"),
            note=(
                f"{len(r['devices'])} devices; max|diff|/diag {rel:.1e}; the sharded time "
                "includes a recompilation (seen: every sharded call compiles anew)"
            ),
        )


# --------------------------------------------------------------------------------------------------
# goals
