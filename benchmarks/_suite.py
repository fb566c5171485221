"""What the groups of `run.py` share: the meshes, the rows of the table, and the log.

The inputs: generated meshes `ji.demo_mesh("blob", n_faces=N)` with the high-distortion target
`ji.deform.tutte(V0, F)`, and the real pairs of `shared/data/pairs` (`real_meshes`). Every row of
the table (`Table.add`) pairs one of our computations with one baseline measured in the same run,
on the same mesh, and gets `ratio = ours / baseline` (below 1: ours is faster).
"""

from __future__ import annotations

import pathlib
import sys
from typing import Any

import jax
import numpy as np

import jaxinterp as ji

jax.config.update("jax_enable_x64", True)

HERE = pathlib.Path(__file__).resolve().parent
#: The entry of the benchmark groups (the subprocess workers are started through it).
RUN = HERE / "run.py"
DATA = HERE.parents[1] / "shared" / "data" / "pairs"
if not DATA.exists():
    DATA = pathlib.Path("/work/shared/data/pairs")
REAL = ("horse", "giraffe", "elephant", "deer")
FIXED = (10, 50)
T_BATCH = 64
COLUMNS = [
    "mesh",
    "case",
    "ours_ms",
    "compile_s",
    "iters",
    "+MiB",
    "peak_MiB",
    "baseline",
    "base_ms",
    "base+MiB",
    "ratio",
    "goal",
    "note",
]


def log(*msg: Any) -> None:
    print(*msg, file=sys.stderr, flush=True)


def error_text(err: BaseException) -> str:
    lines = [m.strip() for m in str(err).split("\n") if m.strip()]
    text = next((m for m in lines if "rror" in m or "did not" in m), lines[0] if lines else "")
    return f"{type(err).__name__}: {text}"[:160]


# --------------------------------------------------------------------------------------------------
# inputs


class Mesh:
    def __init__(self, label: str, V0: np.ndarray, V1: np.ndarray, F: np.ndarray, generated: bool):
        self.label, self.V0, self.V1, self.F, self.generated = label, V0, V1, F, generated
        self.faces = int(F.shape[0])
        self.diag = float(np.linalg.norm(V0.max(axis=0) - V0.min(axis=0)))
        self.conn = ji.Interpolator(V0, V1, F, "log", ji.LSCM(solver=ji.CG())).conn
        self.pins = np.asarray(self.conn.pins, dtype=np.int64)
        self.F64 = np.asarray(self.conn.F, dtype=np.int64)
        self.results: dict[str, Any] = {}
        self.n_requested = self.faces


def generated_mesh(n_faces: int) -> Mesh:
    m = ji.demo_mesh("blob", n_faces=n_faces)
    V0 = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int32)
    mesh = Mesh(f"blob-{len(F)}", V0, ji.deform.tutte(V0, F), F, generated=True)
    mesh.n_requested = n_faces
    return mesh


def real_meshes(which: str) -> tuple[list[Mesh], list[str]]:
    if which == "none":
        return [], []
    folder = DATA / "coarse" if which == "coarse" else DATA
    meshes, missing = [], []
    for name in REAL:
        rest, deformed = folder / f"{name}_rest.obj", folder / f"{name}_deformed.obj"
        if not (rest.exists() and deformed.exists()):
            missing.append(f"{name} ({rest.parent})")
            continue
        m0 = ji.load_mesh(rest)
        V1, _ = ji.load_mesh_raw(deformed)
        F = np.asarray(m0.faces, dtype=np.int32)
        V0 = np.asarray(m0.vertices, dtype=np.float64)
        meshes.append(Mesh(f"{name}-{len(F)}", V0, np.asarray(V1[:, :2], np.float64), F, False))
    return meshes, missing


# --------------------------------------------------------------------------------------------------
# rows


class Table:
    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def add(self, mesh: str, case: str, **kw: Any) -> dict[str, Any]:
        row = {"mesh": mesh, "case": case, **kw}
        if "ours_s" in row:
            row["ours_ms"] = 1e3 * row.pop("ours_s")
        if "base_s" in row:
            row["base_ms"] = 1e3 * row.pop("base_s")
        if "ratio" not in row and row.get("ours_ms") and row.get("base_ms"):
            row["ratio"] = row["ours_ms"] / row["base_ms"]
        for key in ("mem", "base_mem"):
            mem = row.pop(key, None)
            if mem is not None:
                peak, plus = mem.fmt()
                if key == "mem":
                    row["peak_MiB"], row["+MiB"] = peak, plus
                else:
                    row["base+MiB"] = plus
        self.rows.append(row)
        shown = {k: row[k] for k in ("mesh", "case", "ours_ms", "baseline", "ratio") if k in row}
        log("   ", {k: (round(v, 4) if isinstance(v, float) else v) for k, v in shown.items()})
        return row


def frame_diff(a: Any, b: Any, diag: float) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / diag)
