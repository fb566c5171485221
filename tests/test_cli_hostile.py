"""Hostile and careless uses of the command line (issue "Nothing silent"), run in this process
through `jaxinterp._cli._main.main` on an 18-face grid: strict JSON, a resume that knows its inputs,
a `--force` that deletes only what the tool recorded writing, one-line errors for unwritable
outputs, absurd sizes refused up front, and no manifest left by a failed run."""

import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp._cli import _batches
from jaxinterp._cli._main import main

ARGS = ["--frames", "3", "--realize", "lscm", "--no-figures", "--no-animation", "--no-progress"]


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> pathlib.Path:
    d = tmp_path_factory.mktemp("hostile")
    V, F = meshes.grid(4)
    V1 = meshes.smooth_deformation(V, F, strength=0.5)
    ji.save_mesh(d / "src.obj", V, F)
    ji.save_mesh(d / "tgt.obj", V1, F)
    other = V1.copy()
    other[5] += 0.01  # another target with the same faces
    ji.save_mesh(d / "other.obj", other, F)
    return d


def cli(work, *args, capsys) -> tuple[int, str]:
    old = os.getcwd()
    os.chdir(work)
    try:
        rc = main([str(a) for a in args])
    finally:
        os.chdir(old)
    return rc, capsys.readouterr().err


def test_resume_with_another_target_is_refused_naming_it(work, capsys):
    rc, _ = cli(work, "interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "r", capsys=capsys)
    assert rc == 0
    rc, err = cli(
        work, "interpolate", "src.obj", "other.obj", *ARGS, "--out", "r", "--resume",
        capsys=capsys,
    )  # fmt: skip
    assert rc == 1
    assert "come from a different run (the target's content differs (sha256" in err
    assert "of tgt.obj in the run's manifest" in err and "of other.obj now" in err


def test_force_removes_only_what_the_tool_recorded_writing(work, capsys):
    out = work / "f"
    rc, _ = cli(work, "interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "f", capsys=capsys)
    assert rc == 0
    strangers = ["frame_123.obj", "frame_0001.off", "notes.txt", ".frame_000.0123abcd.tmp.obj"]
    for name in strangers:
        (out / name).write_text("not mine\n")
    ji.save_mesh(out / ".frame_000.0123abcd.tmp.obj", *ji.load_mesh_raw(work / "src.obj"))
    # what a run killed while it rewrote its manifest leaves (the atomic writer's temporary
    # file, `.NAME.HEX.tmp`, 12 hexadecimal digits): removed; a near look-alike is not
    (out / "..jaxinterp-run.json.0123456789ab.tmp").write_text("{}\n")
    strangers.append("..jaxinterp-run.json.0123456789.tmp")
    (out / strangers[-1]).write_text("not mine\n")
    # a source inside --out, named like a temporary file of the atomic writers
    rc, _ = cli(
        out, "interpolate", ".frame_000.0123abcd.tmp.obj", "../tgt.obj", "--t", "0.5",
        "--realize", "lscm", "--no-figures", "--no-progress", "--out", ".", "--force",
        capsys=capsys,
    )  # fmt: skip
    assert rc == 0
    names = {p.name for p in out.iterdir()}
    # the earlier run's frames 1, 2 (recorded) are gone; every file it did not write stays,
    # the source (named like a temporary file) included
    assert "frame_001.obj" not in names and "frame_002.obj" not in names
    assert set(strangers) <= names
    assert "..jaxinterp-run.json.0123456789ab.tmp" not in names
    assert ji.load_mesh_raw(out / ".frame_000.0123abcd.tmp.obj")[1].shape[0] == 18


def test_log_extrapolation_past_its_range_is_one_line_and_leaves_no_manifest(work, capsys):
    rc, err = cli(
        work, "interpolate", "src.obj", "tgt.obj", "--t", "1000", "--realize", "lscm",
        "--out", "far", capsys=capsys,
    )  # fmt: skip
    assert rc == 1 and err.count("\n") == 1
    assert "t = 1000 is outside (-" in err and "log blending is representable" in err
    assert not (work / "far").exists() or not any((work / "far").iterdir())


def test_a_failed_run_leaves_no_manifest_behind(work, capsys, monkeypatch):
    def fail(*args, **kwargs):
        raise RuntimeError("EquinoxRuntimeError: did not converge ----------")

    monkeypatch.setattr(_batches, "_solve_frames", fail)
    (work / "failed").mkdir()
    rc, err = cli(
        work, "interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "failed", capsys=capsys
    )
    assert rc == 1 and "the interpolation failed: did not converge" in err
    assert list((work / "failed").iterdir()) == []  # the next run is not refused
    monkeypatch.undo()
    rc, _ = cli(work, "interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "failed", capsys=capsys)
    assert rc == 0


def test_report_json_is_strict_with_null_and_a_reason(work, capsys):
    V, F = ji.load_mesh_raw(work / "src.obj")
    collapsed = V.copy()
    collapsed[F[0, 1]] = collapsed[F[0, 0]]  # face 0 has zero area: K_err is infinite
    ji.save_mesh(work / "collapsed.obj", collapsed, F)
    rc, _ = cli(work, "report", "src.obj", "tgt.obj", "collapsed.obj", "--json", "-", capsys=capsys)
    assert rc == 0
    # the report went to stdout; capsys was read in `cli`, so rerun with capture
    old = os.getcwd()
    os.chdir(work)
    try:
        main(["report", "src.obj", "tgt.obj", "collapsed.obj", "--json", "-"])
    finally:
        os.chdir(old)
    row = _strict(capsys.readouterr().out)["frames"][0]
    assert row["max_abs_K_err"] is None and "not finite" in row["null_reason"]


def test_unwritable_outputs_are_one_line_errors(work, capsys):
    (work / "afile").write_text("x")
    rc, err = cli(
        work, "interpolate", "src.obj", "tgt.obj", *ARGS, "--out", "afile/sub", capsys=capsys
    )
    assert rc == 1 and err.count("\n") == 1 and err.startswith("jaxinterp: error:")
    rc, err = cli(
        work, "report", "src.obj", "tgt.obj", "tgt.obj", "--json", "afile/r.json", capsys=capsys
    )
    assert rc == 1 and err.count("\n") == 1 and "cannot use afile" in err


def test_absurd_frame_counts_are_refused_up_front(work, capsys):
    start = time.perf_counter()
    rc, err = cli(
        work, "interpolate", "src.obj", "tgt.obj", "--frames", "20000000", "--out", "huge",
        capsys=capsys,
    )  # fmt: skip
    assert rc == 1 and time.perf_counter() - start < 5
    assert "20000000 frames" in err and "--frames" in err and "Cholesky" not in err
    assert not (work / "huge").exists()


def test_a_single_ctrl_c_stops_the_run_with_130_leaving_complete_frames(work):
    """One SIGINT at a random moment of a frame's cycle (computing, writing, recording it):
    exit 130, complete frames only. Before `jaxinterp._cli._interrupts`, one landing while a
    frame was written was often lost in a gc callback (exit 0), and one landing just after a
    frame's dispatch left its host solve running into the interpreter's shutdown (SIGABRT)."""
    mesh = ji.demo_mesh("figure", 3000)
    V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    ji.save_mesh(work / "big.obj", V0, F)
    ji.save_mesh(work / "big_t.obj", ji.deform.tutte(V0, F), F)
    out = work / "int"
    args = ["interpolate", "big.obj", "big_t.obj", "--frames", "40", "--batch", "1", "--out"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxinterp._cli", *args, "int", "--realize", "lscm"],
        cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip

    def wait_for_frames(n: int) -> float:
        deadline = time.monotonic() + 120
        while not (out.exists() and len(list(out.glob("frame_*.obj"))) >= n):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.002)
        return time.monotonic()

    try:
        first = wait_for_frames(1)
        cycle = wait_for_frames(2) - first  # one frame computed, written and recorded
        delay = random.uniform(0.0, cycle)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = proc.stderr.read().decode()
    proc.stderr.close()
    assert proc.returncode == 130, f"SIGINT {delay:.3f} s into a {cycle:.3f} s cycle: {err}"
    assert not [p for p in out.iterdir() if p.name.startswith(".jaxinterp-tmp-")]
    for p in out.glob("frame_*.obj"):
        assert ji.load_mesh_raw(p)[0].shape == (V0.shape[0], 3)


def test_a_mesh_too_large_is_refused_before_it_is_parsed(work, capsys, monkeypatch):
    V, F = meshes.grid(30)
    ji.save_mesh(work / "large.obj", V, F)
    with open(work / "large.obj", "a") as f:
        f.write("f 1 2 x\n")  # malformed at the end: a parse would say so
    monkeypatch.setenv("JAXINTERP_MEMORY_LIMIT", "1M")
    rc, err = cli(
        work, "interpolate", "large.obj", "large.obj", "--t", "0.5", "--out", "large",
        capsys=capsys,
    )  # fmt: skip
    assert rc == 1 and "faces" in err and "needs about" in err
    # advice in the command line's own options (one frame: no --batch to lower)
    assert "malformed" not in err and "Cholesky" not in err and "--realize" in err
