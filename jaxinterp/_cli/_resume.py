"""Opening a run in its output folder, and `--resume`: which earlier frames a run may keep.

A run's output folder holds its manifest (`_run_record`): the inputs' content hashes, the options
and every file written with its content hash. `--resume` refuses a folder that another run (other
inputs or options) wrote, saying what differs, and keeps exactly the frames whose content is the
recorded one and that load as complete meshes of the source's size; the others are computed.
`--force` (without `--resume`) first deletes the files the manifest records, and nothing else.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

from . import _run_record
from ._inputs import InputError

# The run's record in its output folder: the inputs' content hashes, the options, and every file
# the run wrote with its content hash.
MANIFEST = _run_record.MANIFEST


def _run_identity(args, ts, n_vertices: int, n_faces: int) -> dict[str, Any]:
    """The options of `interpolate` that a resumed run must share with the run it finishes."""
    return {
        "blend": args.blend,
        "realize": args.realize,
        "frame_format": args.frame_format,
        "t": [float(t) for t in ts],
        "n_vertices": n_vertices,
        "n_faces": n_faces,
    }


def _check_resumable(
    out: pathlib.Path, mine: dict[str, Any], frame_names, manifest: dict[str, Any] | None
) -> tuple[dict | None, dict[str, str]]:
    """Refuse to resume into a folder whose frames another run (other inputs, times, blend,
    ...) wrote, saying what differs. Returns `(report, kept)`: the earlier report.json when the
    recorded run completed (its solver statistics are kept for the frames not recomputed), and
    the files the manifest records with their current content."""
    has_frames = any((out / n).exists() for n in frame_names)
    if manifest is None:
        if has_frames:
            raise InputError(
                f"--resume: cannot tell which run wrote the frames in {out} (no {MANIFEST} of"
                " this version of jaxinterp records them); rerun with --force into an empty"
                " folder, or remove them"
            )
        return None, {}
    diff = _run_record.differences(manifest["identity"], mine)
    if diff and (has_frames or manifest["written"]):
        raise InputError(
            f"--resume: the frames in {out} come from a different run ({'; '.join(diff)});"
            " resume with the same inputs and options, or rerun with --force to recompute them"
        )
    kept = _run_record.recorded_files(out, manifest)
    report = None
    if manifest.get("complete") and "report.json" in kept:
        try:
            report = json.loads((out / "report.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            report = None
    return report, kept


def _complete_frame(path: pathlib.Path, n_vertices: int, F_file):
    """The vertices `(V, 2)` of a frame file that is complete (loads, the source's vertex count
    and faces, finite), else `None`."""
    import numpy as np

    import jaxinterp as ji

    if not path.is_file():
        return None
    try:
        V, F = ji.load_mesh_raw(path)
    except (OSError, ValueError):
        return None
    if V.shape[0] != n_vertices or F.shape != F_file.shape or not np.array_equal(F, F_file):
        return None
    if V.shape[1] == 3:
        if np.any(V[:, 2] != 0):
            return None
        V = V[:, :2]
    if not np.all(np.isfinite(V)):
        return None
    return np.ascontiguousarray(V, dtype=np.float64)


def _start_run(args, out, identity, manifest, kept, inputs, frame_names, n_vertices, F_file):
    """Opens the run's record in `out` (`_run_record.RunRecord`) after removing the temporary
    files of recorded runs and, with `--force` (not `--resume`), the files they recorded.
    Returns `(record, X, done, created)`: the frames `X` `(T, V, 2)` with the rows `done`
    filled from the complete frames that `--resume` keeps (recorded with their content), and
    whether `out` was created (for `record.abandon`)."""
    import numpy as np

    X = np.zeros((len(frame_names), n_vertices, 2), dtype=np.float64)
    done = []
    created = not out.exists()
    if out.is_dir():
        _run_record.remove_temp_folders(out, manifest, inputs)
        if args.force and not args.resume:
            _run_record.remove_recorded(out, manifest, inputs)
    if args.resume:
        for i, name in enumerate(frame_names):
            Vt = _complete_frame(out / name, n_vertices, F_file) if name in kept else None
            if Vt is not None:
                X[i] = Vt
                done.append(i)
    out.mkdir(parents=True, exist_ok=True)
    record = _run_record.RunRecord(out, identity, previous=manifest, kept=kept)
    record.start()
    return record, X, done, created
