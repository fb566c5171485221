"""An interrupted `jaxinterp interpolate` run, and `--resume`.

A run is started as a subprocess (`--frames 12 --batch 1`, LSCM on a ~10k-face mesh, so that
frames come out one by one, ~0.1 s apart), killed with SIGKILL once three frame files exist, and
resumed with `--resume` (that run and the others in this process, `conftest.run_cli`, sharing
the compiled program of the reference below). Checks: every frame file present after the kill
loads (frames are never partially written), the resumed run keeps the complete frames and
recomputes the others, its frames equal those of an uninterrupted computation (the same
interpolator, frame by frame, in this process), its report.json covers every frame with the
right errors, and no temporary file is left.
"""

import json
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import run_cli

import jaxinterp as ji
from jaxinterp._cli._run_record import MANIFEST

CLI = [sys.executable, "-m", "jaxinterp._cli"]
N_FRAMES = 12
ARGS = ["--frames", str(N_FRAMES), "--batch", "1", "--realize", "lscm"]
ARGS += ["--no-figures", "--no-animation", "--no-progress"]


run = run_cli  # the runs that are not killed: in this process, sharing its compiled programs


def frame_files(out: pathlib.Path) -> list[pathlib.Path]:
    return sorted(out.glob("frame_*.obj"))


def temp_files(out: pathlib.Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> pathlib.Path:
    d = tmp_path_factory.mktemp("resume")
    mesh = ji.demo_mesh("figure", 10000)
    V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    ji.save_mesh(d / "src.obj", V0, F)
    ji.save_mesh(d / "tgt.obj", ji.deform.tutte(V0, F), F)
    return d


@pytest.fixture(scope="module")
def reference(work) -> dict:
    """The uninterrupted frames and their errors, computed here as the CLI does (LSCM, log
    blending, one frame per call)."""
    import jax

    V0, F_file = ji.load_mesh_raw(work / "src.obj")
    V1, _ = ji.load_mesh_raw(work / "tgt.obj")
    V0, V1, F = ji.check_pair(V0[:, :2], V1[:, :2], F_file)
    interp = ji.Interpolator(V0, V1, F, blend="log", realize="lscm")
    frames = [np.asarray(interp(jax.numpy.asarray([t])))[0] for t in np.linspace(0, 1, N_FRAMES)]
    errors = [[np.abs(np.asarray(e)) for e in ji.distortion_error(V0, V1, X, F)] for X in frames]
    return {"frames": frames, "errors": errors, "F_file": F_file}


def test_killed_run_resumes_to_the_uninterrupted_frames(work, reference):
    out = work / "killed"
    n_vertices = ji.load_mesh_raw(work / "src.obj")[0].shape[0]
    proc = subprocess.Popen(
        [*CLI, "interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "killed"],
        cwd=work,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 240
    try:
        while len(frame_files(out) if out.exists() else []) < 3:
            assert proc.poll() is None, f"the run ended early: {proc.stderr.read().decode()}"
            assert time.monotonic() < deadline, "no frames within 240 s"
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    written = frame_files(out)
    assert 3 <= len(written) < N_FRAMES, [p.name for p in written]
    # Frames are written atomically: each one present is complete.
    for p in written:
        V, _ = ji.load_mesh_raw(p)
        assert V.shape[0] == n_vertices and np.all(np.isfinite(V))
    assert (out / MANIFEST).exists() and not (out / "report.json").exists()
    kept = {p.name: p.stat().st_mtime_ns for p in written}

    # What a crash inside a writer, or a writer that is not atomic, would leave: a temporary file
    # in the run's own temporary folder, and a truncated frame. The first is removed with the
    # folder (the manifest records it), the second recomputed (its content is not the recorded
    # one). A look-alike temporary file that the tool did not write is left alone.
    (tmp_dir,) = [p for p in out.iterdir() if p.name.startswith(".jaxinterp-tmp-")]
    (tmp_dir / ".frame_011.obj.0123456789ab.tmp").write_text("v 0 0 0\n")
    (out / ".frame_011.obj.0123456789ab.tmp").write_text("v 0 0 0\n")
    last = f"frame_{N_FRAMES - 1:03d}.obj"
    ji.save_mesh(out / last, reference["frames"][-1], reference["F_file"])
    (out / last).write_bytes((out / last).read_bytes()[:1000])

    # Without --resume or --force the folder is refused.
    proc = run("interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "killed", cwd=work)
    assert proc.returncode == 1 and "--resume" in proc.stderr

    proc = run("interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "killed", "--resume", cwd=work)
    assert proc.returncode == 0, proc.stderr
    assert f"{len(kept)} kept from the interrupted run" in proc.stdout
    # no temporary folder; the manifest (complete now) and the look-alike stay
    assert temp_files(out) == [".frame_011.obj.0123456789ab.tmp", MANIFEST]
    assert json.loads((out / MANIFEST).read_text())["complete"]
    for name, mtime in kept.items():
        assert (out / name).stat().st_mtime_ns == mtime, f"{name} was recomputed"

    names = [f"frame_{k:03d}.obj" for k in range(N_FRAMES)]
    assert [p.name for p in frame_files(out)] == names
    for name, want in zip(names, reference["frames"], strict=True):
        got = ji.load_mesh_raw(out / name)[0][:, :2]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max(), err_msg=name)

    report = json.loads((out / "report.json").read_text())
    assert report["resumed_frames"] == sorted(names.index(n) for n in kept)
    assert len(report["frames"]) == N_FRAMES
    for row, name, (K, D) in zip(report["frames"], names, reference["errors"], strict=True):
        assert row["file"] == name
        for key, value in (("mean_abs_K_err", K.mean()), ("max_abs_K_err", K.max())):
            assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (name, key)
        for key, value in (("mean_abs_D_err", D.mean()), ("max_abs_D_err", D.max())):
            assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-12), (name, key)
        # frames computed now carry their solver statistics; the kept ones have none (the
        # killed run wrote no report)
        assert (row["stats"] is None) == (name in kept)
    assert report["summary"]["max_abs_D_err"] == max(r["max_abs_D_err"] for r in report["frames"])

    # Resuming a complete run recomputes nothing and keeps the statistics of its report.
    proc = run("interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "killed", "--resume", cwd=work)
    assert proc.returncode == 0, proc.stderr
    again = json.loads((out / "report.json").read_text())
    assert again["resumed_frames"] == list(range(N_FRAMES))
    assert [r["stats"] for r in again["frames"]] == [r["stats"] for r in report["frames"]]


def test_resume_refuses_frames_of_another_run(work, reference):
    # `killed` holds a complete log/lscm run (after the test above): resuming it with another
    # blend is refused.
    if not (work / "killed" / "report.json").exists():
        pytest.skip(
            "needs the completed run of test_killed_run_resumes_to_the_uninterrupted_frames"
        )
    proc = run(
        "interpolate", "src.obj", "tgt.obj", *ARGS, "--blend", "linear", "--out", "killed",
        "--resume", cwd=work,
    )  # fmt: skip
    assert proc.returncode == 1
    assert "come from a different run (blend 'log' -> 'linear')" in proc.stderr
    # Frames with nothing naming their run are refused too.
    (work / "orphan").mkdir()
    (work / "orphan" / "frame_000.obj").write_bytes(
        (work / "killed" / "frame_000.obj").read_bytes()
    )
    proc = run("interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "orphan", "--resume", cwd=work)
    assert proc.returncode == 1 and "cannot tell which run wrote the frames" in proc.stderr
