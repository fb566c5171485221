"""Tests of the `jaxinterp` command line on a small generated pair (~100 faces, 3 frames, LSCM).

The runs go through `jaxinterp._cli._main.main` in this process (`conftest.run_cli`), so that
they share the compiled programs instead of each paying the JAX start-up and compilation; one
input error runs as a subprocess (`python -m jaxinterp._cli`: the exit status and stderr of a
process of its own).
"""

import hashlib
import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import run_cli

import jaxinterp as ji

CLI = [sys.executable, "-m", "jaxinterp._cli"]


def run_process(*args, cwd) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*CLI, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600
    )


run = run_cli  # in this process


def error_line(proc: subprocess.CompletedProcess) -> str:
    """The one-line error of a failed run: no traceback, the last stderr line names it."""
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines and lines[-1].startswith("jaxinterp: error: "), proc.stderr
    assert sum(ln.startswith("jaxinterp: error: ") for ln in lines) == 1
    return lines[-1]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> pathlib.Path:
    """A folder with `src.obj`, `tgt.obj` (Tutte embedding of a ~100-face figure) and bad files."""
    d = tmp_path_factory.mktemp("cli")
    mesh = ji.demo_mesh("figure", 100)
    V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    V1 = ji.deform.tutte(V0, F)
    ji.save_mesh(d / "src.obj", V0, F)
    ji.save_mesh(d / "tgt.obj", V1, F)
    (d / "malformed.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")
    F_perm = F.copy()
    F_perm[[0, 1]] = F_perm[[1, 0]]
    ji.save_mesh(d / "permuted.obj", V1, F_perm)
    # reflect one vertex of face 10 across its opposite edge: that face flips in the target
    a, b, c = V1[F[10]]
    e = (c - b) / np.linalg.norm(c - b)
    p = a - b
    V_flip = V1.copy()
    V_flip[F[10, 0]] = b + 2 * np.dot(p, e) * e - p
    ji.save_mesh(d / "flipped.obj", V_flip, F)
    assert np.any(np.asarray(ji.flipped_faces(V_flip, F)))
    return d


@pytest.fixture(scope="module")
def interpolated(work):
    proc = run(
        "interpolate", "src.obj", "tgt.obj", "--frames", 3, "--realize", "lscm",
        "--out", "out", "--progress", cwd=work,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc, work / "out"


def test_interpolate_writes_frames_animation_figures(interpolated, work):
    proc, out = interpolated
    names = sorted(p.name for p in out.iterdir())
    written = ["frame_000.obj", "frame_001.obj", "frame_002.obj", "animation.gif", "errors.png"]
    written += ["histograms.png", "curves.png", "report.json"]
    assert names == sorted(written + [".jaxinterp-run.json"])
    # The run's manifest records every file it wrote, with its content hash, and its inputs.
    manifest = json.loads((out / ".jaxinterp-run.json").read_text())
    assert sorted(manifest["written"]) == sorted(written) and manifest["complete"]
    for name, sha in manifest["written"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == sha
    assert (
        manifest["identity"]["source"]["sha256"]
        == hashlib.sha256((work / "src.obj").read_bytes()).hexdigest()
    )
    assert "wrote 3 frame(s)" in proc.stdout
    assert "3/3 frames" in proc.stderr  # the progress bar
    assert "(compiling and solving the first batch)" in proc.stderr
    from PIL import Image

    with Image.open(out / "animation.gif") as im:
        assert im.n_frames == 3
    for png in ("errors.png", "histograms.png", "curves.png"):
        with Image.open(out / png) as im:
            assert np.asarray(im.convert("L"), dtype=float).var() > 10
    # the frames keep the source file's faces; t = 0 and t = 1 are the source and the target
    V0, F0 = ji.load_mesh_raw(work / "src.obj")
    V1, _ = ji.load_mesh_raw(work / "tgt.obj")
    for k in range(3):
        Vk, Fk = ji.load_mesh_raw(out / f"frame_{k:03d}.obj")
        ji.check_same_faces(F0, Fk)
    np.testing.assert_allclose(ji.load_mesh_raw(out / "frame_000.obj")[0], V0, atol=1e-9)
    np.testing.assert_allclose(ji.load_mesh_raw(out / "frame_002.obj")[0], V1, atol=1e-7)


def test_report_json_matches_distortion_error(interpolated, work):
    _, out = interpolated
    report = json.loads((out / "report.json").read_text())
    assert report["blend"] == "log" and report["realize"] == "lscm"
    assert report["n_frames"] == 3 and len(report["frames"]) == 3
    V0, F = ji.load_mesh_raw(work / "src.obj")
    V1, _ = ji.load_mesh_raw(work / "tgt.obj")
    V0, V1 = V0[:, :2], V1[:, :2]
    F = np.asarray(ji.validate_mesh(V0, F)[1])
    assert report["n_faces"] == len(F)
    for k, row in enumerate(report["frames"]):
        assert row["index"] == k and row["file"] == f"frame_{k:03d}.obj"
        assert row["t"] == pytest.approx(k / 2, abs=1e-15)
        Vt = ji.load_mesh_raw(out / row["file"])[0][:, :2]
        K, D = (np.abs(np.asarray(e)) for e in ji.distortion_error(V0, V1, Vt, F))
        assert row["mean_abs_K_err"] == pytest.approx(K.mean(), abs=1e-10)
        assert row["max_abs_K_err"] == pytest.approx(K.max(), abs=1e-10)
        assert row["mean_abs_D_err"] == pytest.approx(D.mean(), abs=1e-10)
        assert row["max_abs_D_err"] == pytest.approx(D.max(), abs=1e-10)
        assert row["flipped_faces"] == int(np.asarray(ji.flipped_faces(Vt, F)).sum()) == 0
        stats = row["stats"]
        assert stats and all(isinstance(v, bool | int | float) for v in stats.values())
        assert stats["converged"] is True
        assert isinstance(stats["cg_steps"], int)
    assert report["frames"][1]["max_abs_D_err"] > 0  # the middle frame has some area error
    assert report["summary"]["max_abs_D_err"] == max(r["max_abs_D_err"] for r in report["frames"])


def test_report_subcommand(interpolated, work):
    _, out = interpolated
    frames = [f"out/frame_{k:03d}.obj" for k in range(3)]
    proc = run("report", "src.obj", "tgt.obj", *frames, "--json", "r.json", cwd=work)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4 and "max|D_err|" in lines[0]
    mine = json.loads((work / "r.json").read_text())
    theirs = json.loads((out / "report.json").read_text())
    for a, b in zip(mine["frames"], theirs["frames"], strict=True):
        for key in ("mean_abs_K_err", "max_abs_K_err", "mean_abs_D_err", "max_abs_D_err"):
            assert a[key] == pytest.approx(b[key], abs=1e-12)
        assert a["flipped_faces"] == b["flipped_faces"]
    # a frame with other faces is refused
    bad = run("report", "src.obj", "tgt.obj", "out/frame_001.obj", "permuted.obj", cwd=work)
    assert "do not share connectivity" in error_line(bad)


def test_single_frame(work):
    proc = run(
        "interpolate", "src.obj", "tgt.obj", "--t", 0.25, "--realize", "lscm",
        "--out", "single", "--no-figures", cwd=work,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (work / "single").iterdir()) == [
        ".jaxinterp-run.json",
        "frame_000.obj",
        "report.json",
    ]
    report = json.loads((work / "single" / "report.json").read_text())
    assert [r["t"] for r in report["frames"]] == [0.25]


@pytest.mark.parametrize(
    "args, message",
    [
        (["missing.obj", "tgt.obj"], "source file not found: missing.obj"),
        (["src.obj", "missing.obj"], "target file not found: missing.obj"),
        (["malformed.obj", "tgt.obj"], "malformed source file: malformed.obj, line 4"),
        (["src.obj", "permuted.obj"], "src.obj and permuted.obj do not share connectivity"),
        (["src.obj", "flipped.obj"], "flipped.obj: 2 faces are flipped or degenerate"),
    ],
    ids=["missing-source", "missing-target", "malformed", "connectivity", "flipped-target"],
)
def test_bad_inputs(work, args, message):
    runner = run_process if args[0] == "missing.obj" else run  # one in a process of its own
    proc = runner("interpolate", *args, "--out", "never", "--frames", 3, cwd=work)
    line = error_line(proc)
    assert message in line
    assert not (work / "never").exists()  # nothing written


def test_refuses_non_empty_output_folder(work):
    (work / "full").mkdir()
    (work / "full" / "keep.txt").write_text("mine")
    proc = run("interpolate", "src.obj", "tgt.obj", "--out", "full", cwd=work)
    assert "is not empty; pass --force" in error_line(proc)
    assert sorted(p.name for p in (work / "full").iterdir()) == ["keep.txt"]


def test_never_overwrites_an_input(work):
    (work / "inplace").mkdir()
    shutil.copy(work / "src.obj", work / "inplace" / "frame_000.obj")
    before = (work / "inplace" / "frame_000.obj").read_bytes()
    proc = run(
        "interpolate", "inplace/frame_000.obj", "tgt.obj", "--out", "inplace", "--force",
        "--frames", 3, cwd=work,
    )  # fmt: skip
    assert "refusing to overwrite the input file" in error_line(proc)
    assert (work / "inplace" / "frame_000.obj").read_bytes() == before


def test_usage_errors_exit_2(capsys):
    # argparse errors: checked in-process (no JAX start-up needed)
    from jaxinterp._cli._main import main

    for argv, message in [
        (["interpolate", "s.obj", "t.obj", "--out", "x", "--blend", "cubic"], "invalid choice"),
        (["interpolate", "s.obj", "t.obj", "--out", "x", "--frames", "1"], "at least 2"),
        (["interpolate", "s.obj", "t.obj"], "--out"),
        (
            ["interpolate", "s.obj", "t.obj", "--out", "x", "--t", "0.5", "--frames", "3"],
            "not allowed",
        ),
        ([], "COMMAND"),
    ]:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        assert message in capsys.readouterr().err


def test_help_explains_every_option(capsys):
    from jaxinterp._cli._main import main

    with pytest.raises(SystemExit) as exc:
        main(["interpolate", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in (
        "--frames", "--blend", "--realize", "--out", "--t", "--force", "--format",
        "--no-animation", "--no-figures", "--color", "--color-max", "--fps", "--frame-format",
        "--batch", "--progress", "report.json",
    ):  # fmt: skip
        assert option in text
    for sub, options in (
        ("report", ("--json", "FRAME")),
        ("demo", ("--out", "--faces", "--frames")),
    ):
        with pytest.raises(SystemExit) as exc:
            main([sub, "--help"])
        text = capsys.readouterr().out
        assert exc.value.code == 0 and "usage: jaxinterp " + sub in text
        assert all(o in text for o in options)


def test_one_colour_scale_per_run():
    """errors.png and the animation share the run's scale: the largest error over all frames, or
    `--color-max`; an all-zero error has no made-up scale (the colour bar says "all faces 0")."""
    import argparse

    from jaxinterp._cli._figures import _animation_size, _color_max

    E = np.array([[0.0, 0.1], [0.3, np.nan]])
    assert _color_max(E, argparse.Namespace(color_max=None)) == 0.3
    assert _color_max(E, argparse.Namespace(color_max=2.0)) == 2.0
    assert _color_max(np.zeros((3, 4)), argparse.Namespace(color_max=None)) is None
    assert _animation_size(100) == 4.0 and _animation_size(10**6) == 6.0
    assert 4.0 < _animation_size(9000) < 6.0


def test_demo_runs_the_full_demo(tmp_path, monkeypatch, capsys):
    # in-process, with the demo replaced by a recorder: the arguments reach `run_demo`
    import jaxinterp._cli._demo
    from jaxinterp._cli._main import main

    calls = []

    def fake_run_demo(out_dir, *, n_faces=1000, n_frames=9, deformation="tutte", progress=None):
        calls.append((out_dir, n_faces, n_frames, deformation))
        progress("the table")
        return {"table": "the table"}

    monkeypatch.setattr(jaxinterp._cli._demo, "run_demo", fake_run_demo)
    assert main(["demo", "--out", str(tmp_path / "d"), "--faces", "50", "--frames", "3"]) == 0
    assert calls == [(tmp_path / "d", 50, 3, "tutte")]
    assert "the table" in capsys.readouterr().out
    assert main(["demo", "--out", str(tmp_path / "e"), "--deformation", "arap"]) == 0
    assert calls[-1] == (tmp_path / "e", 1000, 9, "arap")  # the demo's own default frame count


def test_commands_run_without_the_garbage_collector_and_leave_it_as_it_was():
    """`collector_off` (around every command but `demo`): no automatic collection within, the
    collector's state restored after, and the cyclic garbage of the block collected by the
    next collection (handed to the oldest generation, not frozen); a caller's own frozen
    objects stay frozen."""
    import gc
    import weakref

    from jaxinterp._cli._collector import collector_off

    class Node:
        pass

    assert gc.isenabled()
    with collector_off():
        assert not gc.isenabled()
        node = Node()
        node.cycle = node
        ref = weakref.ref(node)
        del node
        kept = [[] for _ in range(10**4)]  # enough to trigger automatic collections
        assert ref() is not None
        del kept
    assert gc.isenabled() and gc.get_freeze_count() == 0
    gc.collect()
    assert ref() is None
    gc.disable()
    try:
        with collector_off():
            pass
        assert not gc.isenabled()  # off before, off after
    finally:
        gc.enable()
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        with collector_off():
            pass
        assert gc.get_freeze_count() == frozen
    finally:
        gc.unfreeze()
