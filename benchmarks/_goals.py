"""The goals of the issue "Speed and scale", judged on `run.py`'s results and marked PASS/FAIL
below its table:

(a) `arap conv` at 10k faces no slower than the SciPy prefactored pipeline with the same
    stopping rule, and faster than libigl (precompute + solve) with the same iteration count;
(b) `lscm chol` faster than `igl.lscm`; (c) T = 64 batched >= 2x the throughput of the loop;
(d) the blending kernel within 2x of the best NumPy kernel; (e) one gradient through log + LG-ARAP
at most 3x its forward time; (f) 100k faces end to end (lscm, arap, bff frames) completed with a
peak RSS within `--memory-budget-gib` (default: half of the physical memory, the machine being
shared).
"""

from __future__ import annotations

import argparse
from typing import Any

from _suite import T_BATCH, Mesh


def goals(meshes: list[Mesh], results: dict[str, Any], opts: argparse.Namespace) -> list[dict]:
    gen = [m for m in meshes if m.generated]
    out: list[dict] = []

    def add(goal: str, text: str, status: str, detail: str) -> None:
        out.append({"goal": goal, "text": text, "status": status, "detail": detail})

    # (a) LG-ARAP converged at ~10k faces
    near = [m for m in gen if 5_000 <= m.faces <= 20_000]
    text = "arap conv @10k <= scipy pipeline (same stopping rule) and < igl (same iterations)"
    m = min(near, key=lambda m: abs(m.faces - 10_000)) if near else None
    if m is None or "arap" not in m.results or "conv" not in m.results["arap"]:
        add("a", text, "NOT RUN", "no ~10k-face arap run")
    else:
        o = m.results["arap"]["conv"]["s"]
        sp = m.results["arap_scipy_conv"]
        ig = m.results["arap_igl_conv"]
        it = int(m.results["arap"]["conv"]["frame"].stats["iterations"])
        ok1, ok2 = o <= sp["s"], o < ig["s_total"]
        add(
            "a",
            text,
            "PASS" if ok1 and ok2 else "FAIL",
            f"{m.label}: ours {1e3 * o:.4g} ms ({it} it, Anderson) vs scipy "
            f"{1e3 * sp['s']:.4g} ms ({sp['out'][1]} plain it, same rule): x{o / sp['s']:.3g} "
            f"[{'PASS' if ok1 else 'FAIL'}]; vs igl lscm+pre+solve({it} it) "
            f"{1e3 * ig['s_total']:.4g} ms: x{o / ig['s_total']:.3g} [{'PASS' if ok2 else 'FAIL'}]",
        )

    def per_size(goal: str, text: str, items: list[tuple[str, float, bool]]) -> None:
        if not items:
            add(goal, text, "NOT RUN", "")
            return
        status = "PASS" if all(ok for _, _, ok in items) else "FAIL"
        detail = "; ".join(f"{lab}: {val} [{'PASS' if ok else 'FAIL'}]" for lab, val, ok in items)
        add(goal, text, status, detail)

    # (b) LSCM vs igl.lscm
    items = []
    for m in gen:
        if "lscm chol" in m.results:
            r = m.results["lscm chol"]["s"] / m.results["igl_lscm"]["s"]
            items.append(
                (
                    m.label,
                    f"{1e3 * m.results['lscm chol']['s']:.4g} vs "
                    f"{1e3 * m.results['igl_lscm']['s']:.4g} ms x{r:.3g}",
                    r < 1,
                )
            )
    per_size("b", "lscm chol faster than igl.lscm", items)

    # (c) batched throughput
    items = []
    for m in gen:
        for key, v in m.results.items():
            if key.startswith("batch "):
                sp = v["loop_s"] / v["batch_s"]
                items.append((f"{m.label} {key}", f"x{sp:.3g}", sp >= 2))
    per_size("c", f"T={T_BATCH} batched >= 2x the loop's throughput", items)

    # (d) kernel
    items = []
    for key, v in results.items():
        if key.startswith("kernel-"):
            best = min(v["np closed form"], v["np.linalg.svd"])
            items.append((key, f"x{v['ours'] / best:.3g} of best NumPy", v["ours"] / best <= 2))
    per_size("d", "blending kernel within 2x of the best NumPy kernel", items)

    # (e) gradient through LG-ARAP
    items = []
    for m in gen:
        g = m.results.get("grad arap")
        if g and "error" in g:
            items.append((m.label, g["error"][:160], False))
        elif g:
            r = g["s"] / g["forward_s"]
            items.append(
                (m.label, f"{1e3 * g['s']:.4g} vs {1e3 * g['forward_s']:.4g} ms x{r:.3g}", r <= 3)
            )
    per_size("e", "grad through log + LG-ARAP <= 3x forward", items)

    # --devices: sharded batch equal to the one-device batch
    runs = results.get("devices")
    if runs:
        first = runs[0]
        text = f"--devices: batched LSCM T={T_BATCH} sharded equals one device"
        parts = []
        for r in runs:
            if r["ok_run"]:
                rel = r["max_abs_diff"] / r["diag"]
                parts.append(
                    f"T={r['frames']} on {len(r['devices'])} devices: max|diff|/diag {rel:.1e}, "
                    f"{r['many_s']:.3g} s vs {r['one_s']:.3g} s on one"
                )
            else:
                parts.append(f"T={r['frames']}: " + ("HANG" if r["hang"] else "ERROR"))
        add("dev", text, "PASS" if first.get("ok") else "FAIL", "; ".join(parts))

    # (f) 100k end to end within memory
    big = [m for m in gen if m.faces >= 50_000]
    budget = opts.memory_budget_gib
    text = f"100k faces end to end (lscm, arap, bff), peak RSS <= {budget:.3g} GiB"
    if not big:
        add("f", text, "NOT RUN", "no >= 50k-face mesh in --sizes")
    else:
        for m in big:
            keys = [k for k in ("lscm chol", "bff") if k in m.results]
            done = {k: m.results[k] for k in keys}
            if "arap" in m.results and "conv" in m.results["arap"]:
                done["arap conv"] = m.results["arap"]["conv"]
            wanted = {"lscm chol", "arap conv", "bff"}
            peaks = {k: v["mem"].peak_mib for k, v in done.items()}
            peak = max(peaks.values(), default=0.0)
            ok = wanted <= set(done) and peak / 1024 <= budget
            missing = sorted(wanted - set(done))
            add(
                "f",
                text,
                "PASS" if ok else "FAIL",
                f"{m.label}: "
                + ", ".join(
                    f"{k} {1e3 * v['s']:.4g} ms peak {peaks[k]:.0f} MiB (+{v['mem'].plus_mib:.0f})"
                    for k, v in done.items()
                )
                + (f"; missing/failed: {missing}" if missing else ""),
            )
    return out


def _mark_goals(rows: list[dict], meshes: list[Mesh], goal_rows: list[dict]) -> None:
    """Marks the rows each goal is judged on with the goal's letter and that row's verdict."""
    near = [m for m in meshes if m.generated and 5_000 <= m.faces <= 20_000]
    m10 = min(near, key=lambda m: abs(m.faces - 10_000)).label if near else None
    big = {m.label for m in meshes if m.generated and m.faces >= 50_000}
    f_status = next((g["status"] for g in goal_rows if g["goal"] == "f"), "")
    f_rows = {
        ("lscm chol", "igl.lscm"),
        ("arap conv", "scipy plain L/G same rule"),
        ("bff", "igl.lscm"),
    }
    for row in rows:
        case, base, ratio = row["case"], str(row.get("baseline", "")), row.get("ratio")
        generated = row["mesh"].startswith("blob-")
        marks = []
        if ratio is not None:
            if (
                row["mesh"] == m10
                and case == "arap conv"
                and ("same rule" in base or "igl" in base)
            ):
                ok = ratio <= 1 if "same rule" in base else ratio < 1
                marks.append(f"(a) {'PASS' if ok else 'FAIL'}")
            elif generated and case == "lscm chol" and base == "igl.lscm":
                marks.append(f"(b) {'PASS' if ratio < 1 else 'FAIL'}")
            elif generated and case.startswith("batch ") and "dev" not in case:
                marks.append(f"(c) {'PASS' if ratio <= 0.5 else 'FAIL'}")
            elif case == "kernel log" and "best NumPy" in str(row.get("note", "")):
                marks.append(f"(d) {'PASS' if ratio <= 2 else 'FAIL'}")
            elif generated and case == "grad arap":
                marks.append(f"(e) {'PASS' if ratio <= 3 else 'FAIL'}")
        if row["mesh"] in big and (case, base.split(" (")[0]) in f_rows:
            marks.append(f"(f) {f_status}")
        if marks:
            row["goal"] = " ".join(marks)
