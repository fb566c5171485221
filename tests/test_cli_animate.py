"""`jaxinterp animate`: frames, report, figures and animation through three keys, `--resume`
after frames are lost, and the refusals (mismatched keys, a resume with other options)."""

import json

import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp._cli._main import main
from jaxinterp._cli._run_record import MANIFEST


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("animate")
    V, F = meshes.grid(4)
    paths = []
    for k in range(3):
        W = V * [1 + 0.1 * k, 1 - 0.07 * k] + 0.03 * k * np.sin(3 * V[:, ::-1])
        paths.append(d / f"key{k}.obj")
        ji.save_mesh(paths[-1], meshes.rotate(W, 0.4 * k), F)
    return d, paths


ARGS = ["--times", "0,0.5,1.5", "--fps", "4", "--spline", "piecewise", "--realize", "lscm"]


def test_animate_writes_and_resumes(keys, capsys):
    d, paths = keys
    out = d / "out"
    assert main(["animate", *map(str, paths), *ARGS, "--no-progress", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    ts = [r["t"] for r in report["frames"]]
    np.testing.assert_allclose(ts, np.arange(7) / 4)  # t0 + k / fps up to the last key
    for name in ("errors.png", "histograms.png", "curves.png", "animation.gif"):
        assert (out / name).stat().st_size > 0
    # piecewise: the frames at the key times are the keys
    for k, i in ((0, 0), (1, 2), (2, 6)):
        X, _ = ji.load_mesh_raw(out / f"frame_{i:03d}.obj")
        K, _ = ji.load_mesh_raw(paths[k])
        np.testing.assert_allclose(X[:, :2], K[:, :2], atol=1e-9)
    first = {i: ji.load_mesh_raw(out / f"frame_{i:03d}.obj")[0] for i in range(7)}
    # an interrupted run: two frames and the report never written, its temporary folder left
    (out / "frame_003.obj").unlink()
    (out / "frame_005.obj").unlink()
    (out / "report.json").unlink()
    manifest = json.loads((out / MANIFEST).read_text())
    leftover = out / f".jaxinterp-tmp-{manifest['runs'][-1]}"
    leftover.mkdir()
    (leftover / "frame_004.obj").write_text("partial")
    argv = ["animate", *map(str, paths), *ARGS, "--no-progress", "--out", str(out), "--resume"]
    assert main(argv) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["resumed_frames"] == [0, 1, 2, 4, 6]
    assert len(report["frames"]) == 7
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [MANIFEST]
    for i in (3, 5):  # recomputed in another batch: equal to rounding
        new = ji.load_mesh_raw(out / f"frame_{i:03d}.obj")[0]
        np.testing.assert_allclose(new, first[i], atol=1e-12)
    # a resume with other times is refused (exit status 1, one line)
    capsys.readouterr()
    bad = [*argv]
    bad[bad.index("0,0.5,1.5")] = "0,1,1.5"
    assert main(bad) == 1
    assert "different run" in capsys.readouterr().err


def test_animate_refusals(keys, tmp_path, capsys):
    d, paths = keys
    V, F = meshes.grid(3)
    other = tmp_path / "other.obj"
    ji.save_mesh(other, V, F)
    assert main(["animate", str(paths[0]), str(other), "--out", str(tmp_path / "o")]) == 1
    assert "error" in capsys.readouterr().err
    argv = ["animate", *map(str, paths), "--times", "0,2,1", "--out", str(tmp_path / "o")]
    assert main(argv) == 1
    assert "strictly increasing" in capsys.readouterr().err


class _PairsOnly(ji.AbstractRealization):
    """A plug-in realization that reads only a pair (neither soup, edge lengths nor Baxter)."""

    def __call__(self, interp, t):
        return (1 - t) * interp.V0 + t * interp.V1, {}


def test_animate_bspline_refuses_a_realization_of_pairs(keys, tmp_path, capsys):
    """`--spline bspline` with a plug-in realization that cannot blend poses: one line, exit 1
    (every built-in one blends poses); the plug-in's name is taken back afterwards."""
    d, paths = keys
    _PairsOnly.names = ("pairs-only-plugin",)  # type: ignore[misc]
    try:
        argv = ["animate", *map(str, paths), "--realize", "pairs-only-plugin"]
        assert main([*argv, "--out", str(tmp_path / "o")]) == 1
    finally:
        del _PairsOnly.names
    err = capsys.readouterr().err
    assert "--realize must be one of" in err and "'baxter'" in err
    assert "pairs-only-plugin" not in ji.realize.registry()


def test_animate_bspline_with_baxter(keys, capsys):
    """`--spline bspline --realize baxter`: Baxter's several-pose blend; the ends are the first
    and last keys, the frames those of `Keyframes(..., realize="baxter")`."""
    d, paths = keys
    out = d / "baxter"
    argv = ["animate", *map(str, paths), "--times", "0,0.5,1.5", "--fps", "2", "--spline"]
    argv += ["bspline", "--realize", "baxter", "--no-figures", "--no-animation"]
    assert main([*argv, "--no-progress", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["realize"] == "baxter" and len(report["frames"]) == 4
    X = np.stack([ji.load_mesh_raw(out / f"frame_{i:03d}.obj")[0][:, :2] for i in range(4)])
    K = [ji.load_mesh_raw(p) for p in paths]
    np.testing.assert_allclose(X[0], K[0][0][:, :2], atol=1e-9)
    np.testing.assert_allclose(X[3], K[2][0][:, :2], atol=1e-9)
    kf = ji.Keyframes([k[0][:, :2] for k in K], [0, 0.5, 1.5], K[0][1], realize="baxter")
    np.testing.assert_allclose(X, np.asarray(kf(np.array([0, 0.5, 1.0, 1.5]))), atol=1e-9)
