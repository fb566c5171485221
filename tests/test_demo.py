"""The demo (`jaxinterp._cli._demo.run_demo`), end to end on a small setting."""

import json

import numpy as np
import pytest
from meshes import signed_areas

import jaxinterp as ji
from jaxinterp._cli._demo import DEFORMATIONS, demo_deformation, figure_handles, run_demo

N_FACES = 200


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    lines = []
    result = run_demo(
        out,
        n_faces=N_FACES,
        n_frames=3,
        blends=("linear", "log"),
        realizations=("lscm",),
        progress=lines.append,
    )
    return out, result, lines


def test_demo_writes_frames(demo):
    out, result, _ = demo
    source = ji.load_mesh(out / "source.obj")
    target = ji.load_mesh(out / "target.obj")
    np.testing.assert_array_equal(source.faces, target.faces)
    for name in ("linear_lscm", "log_lscm"):
        folder = out / "frames" / name
        files = sorted(p.name for p in folder.iterdir())
        assert files == ["frame_000.obj", "frame_001.obj", "frame_002.obj"]
        frames = [ji.load_mesh(folder / f) for f in files]
        for m in frames:
            np.testing.assert_array_equal(m.faces, source.faces)
            assert np.all(signed_areas(m.vertices, m.faces) > 0)
        # t = 0 and t = 1 are the source and the target (LSCM reproduces them)
        scale = np.ptp(source.vertices, axis=0).max()
        assert np.abs(frames[0].vertices - source.vertices).max() <= 1e-6 * scale
        assert np.abs(frames[-1].vertices - target.vertices).max() <= 1e-6 * scale


def test_demo_gifs_have_one_frame_per_time(demo):
    from PIL import Image

    out, _, _ = demo
    for name in ("linear_lscm", "log_lscm"):
        with Image.open(out / f"{name}.gif") as im:
            assert im.format == "GIF"
            assert im.n_frames == 3


def test_demo_figures_show_both_errors(demo):
    """Besides the D_err animations, the demo shows K_err and D_err at t = 0.5, their histograms
    and the K(t), D(t) curves, of every method."""
    from PIL import Image

    out, result, _ = demo
    figures = ["errors_K.png", "errors_D.png", "histograms.png", "curves.png"]
    assert result["summary"]["figures"] == figures
    for name in figures:
        with Image.open(out / name) as im:
            pixels = np.asarray(im.convert("L"), dtype=np.float64)
        assert pixels.shape[0] > 100 and pixels.var() > 10, name


def test_summary_matches_the_written_frames(demo):
    out, result, lines = demo
    summary = json.loads((out / "summary.json").read_text())
    assert summary["t"] == 0.5 and summary["n_frames"] == 3
    assert summary["deformation"] == "tutte"
    assert set(summary["methods"]) == {"linear_lscm", "log_lscm"}
    V0 = ji.load_mesh(out / "source.obj").vertices
    target = ji.load_mesh(out / "target.obj")
    V1, F = target.vertices, target.faces
    for name, row in summary["methods"].items():
        assert row["frame"] == f"frames/{name}/frame_001.obj"  # t = 0.5
        Vt = ji.load_mesh(out / row["frame"]).vertices
        K_err, D_err = (np.abs(np.asarray(e)) for e in ji.distortion_error(V0, V1, Vt, F))
        np.testing.assert_allclose(row["mean_abs_K_err"], K_err.mean(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(row["max_abs_K_err"], K_err.max(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(row["mean_abs_D_err"], D_err.mean(), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(row["max_abs_D_err"], D_err.max(), rtol=1e-12, atol=1e-15)
        assert row["flipped_faces"] == 0
        assert result["methods"][name]["mean_abs_D_err"] == row["mean_abs_D_err"]
        assert name in result["table"]
    assert result["table"] in lines  # the table goes to `progress`
    assert summary["mesh"]["n_faces"] == len(F)


def test_even_frame_count_and_no_output(tmp_path):
    # n_frames = 2: t = 0.5 is computed in the same batch and written as frame_mid.obj
    result = run_demo(tmp_path, n_faces=N_FACES, n_frames=2, blends="log", realizations="lscm")
    files = sorted(p.name for p in (tmp_path / "frames" / "log_lscm").iterdir())
    assert files == ["frame_000.obj", "frame_001.obj", "frame_mid.obj"]
    assert result["methods"]["log_lscm"]["frame"] == "frames/log_lscm/frame_mid.obj"
    from PIL import Image

    with Image.open(tmp_path / "log_lscm.gif") as im:
        assert im.n_frames == 2
    # out_dir=None writes nothing and gives the same numbers
    again = run_demo(None, n_faces=N_FACES, n_frames=2, blends=["log"], realizations=["lscm"])
    assert again["out_dir"] is None
    a, b = again["methods"]["log_lscm"], result["methods"]["log_lscm"]
    assert a["mean_abs_D_err"] == pytest.approx(b["mean_abs_D_err"], rel=1e-9)


@pytest.mark.parametrize("kind", DEFORMATIONS)
def test_deformations_are_flip_free(kind):
    mesh = ji.demo_mesh("figure", N_FACES)
    V1 = demo_deformation(mesh.vertices, mesh.faces, kind)
    assert V1.shape == mesh.vertices.shape
    assert np.all(signed_areas(V1, mesh.faces) > 0)
    K, _ = ji.distortion(mesh.vertices, V1, mesh.faces)
    assert float(np.max(K)) > 1.001  # a real deformation


def test_figure_handles_move_the_arm_up_and_keep_the_head():
    mesh = ji.demo_mesh("figure", 600)
    V = mesh.vertices
    h, T = figure_handles(V)
    assert len(np.unique(h)) == len(h)
    moved = np.linalg.norm(T - V[h], axis=1) > 1e-12
    top = V[:, 1].max()
    assert not np.any(moved[V[h, 1] > top - 0.1])  # the head stays
    right_hand = h[V[h, 0] > 0.88 * V[:, 0].max()]
    assert np.all(T[np.isin(h, right_hand), 1] > V[right_hand, 1] + 0.1)  # raised


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_frames": 1}, "n_frames"),
        ({"n_frames": 2.5}, "n_frames"),
        ({"blends": ("cubic",)}, "blend"),
        ({"blends": ("log", "log")}, "repeated"),
        ({"blends": ()}, "at least one"),
        ({"realizations": ("nope",)}, "realize"),
        ({"deformation": "twist"}, "deformation"),
    ],
)
def test_bad_arguments_are_refused_before_work(kwargs, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        run_demo(tmp_path, n_faces=N_FACES, **kwargs)
    assert not any(tmp_path.iterdir())
