"""Tests of `jaxinterp.plot`: each figure has the expected artists, colour limits that match the
data, and renders to a PNG that is not blank. NumPy inputs only (no JAX compilation)."""

import subprocess
import sys

import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp import plot

matplotlib = pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def pair():
    mesh = ji.demo_mesh("figure", 120)
    V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    V1 = ji.deform.tutte(V0, F)
    return V0, V1, F


@pytest.fixture(scope="module")
def frames(pair):
    """Frames by linear vertex interpolation (plotting does not care how they were made)."""
    V0, V1, _ = pair
    ts = np.linspace(0.0, 1.0, 5)
    return ts, (1 - ts)[:, None, None] * V0 + ts[:, None, None] * V1


def png_variance(fig, path) -> float:
    from PIL import Image

    fig.savefig(path, dpi=60)
    img = np.asarray(Image.open(path).convert("L"), dtype=np.float64)
    assert img.shape[0] > 50 and img.shape[1] > 50
    return float(img.var())


def the_collection(ax):
    from matplotlib.collections import PolyCollection

    colls = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(colls) == 1
    return colls[0]


def test_import_does_not_draw_or_load_pyplot():
    code = (
        "import sys, jaxinterp, jaxinterp.plot; "
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported at import time'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_frame_errors_colours_every_face(pair, tmp_path):
    V0, V1, F = pair
    values = np.linspace(0.1, 2.0, len(F))
    fig = plot.frame_errors(V1, F, values, title="errors")
    assert isinstance(fig, matplotlib.figure.Figure)
    ax = fig.axes[0]
    coll = the_collection(ax)
    assert len(coll.get_paths()) == len(F)
    np.testing.assert_array_equal(np.asarray(coll.get_array()), values)
    assert coll.get_clim() == (0.0, 2.0)  # non-negative data: [0, max]
    assert len(fig.axes) == 2  # the colour bar
    assert ax.get_title() == "errors"
    coll.update_scalarmappable()
    assert len(coll.get_facecolors()) == len(F)
    # every polygon is its face
    np.testing.assert_allclose(coll.get_paths()[7].vertices[:3], V1[F[7]])
    assert png_variance(fig, tmp_path / "errors.png") > 10


def test_frame_errors_limits(pair):
    V0, _, F = pair
    signed = np.linspace(-0.5, 0.25, len(F))
    coll = the_collection(plot.frame_errors(V0, F, signed).axes[0])
    assert coll.get_clim() == (-0.5, 0.5)  # signed data: symmetric
    coll = the_collection(plot.frame_errors(V0, F, signed, vmin=-1, vmax=3).axes[0])
    assert coll.get_clim() == (-1.0, 3.0)
    fig = plot.frame_errors(V0, F, np.zeros(len(F)), colorbar=False)
    assert the_collection(fig.axes[0]).get_clim() == (0.0, 1.0)  # constant data: a unit range
    assert len(fig.axes) == 1
    with pytest.raises(ValueError, match="one value per face"):
        plot.frame_errors(V0, F, np.zeros(len(F) + 1))


def test_frame_errors_checkerboard(pair, tmp_path):
    V0, V1, F = pair
    parity = plot.checkerboard(V0, F)
    assert set(np.unique(parity)) == {0, 1}
    fig = plot.frame_errors(V1, F, texture_from=V0)
    coll = the_collection(fig.axes[0])
    colors = coll.get_facecolors()
    assert len(colors) == len(F)
    tones = np.unique(colors, axis=0)
    assert len(tones) == 2
    # the tone follows the parity of the source cell
    dark = np.all(colors == tones[np.argmin(tones[:, :3].sum(1))], axis=1)
    np.testing.assert_array_equal(dark, parity == 1)
    assert len(fig.axes) == 1  # nothing to put a colour bar on
    assert png_variance(fig, tmp_path / "texture.png") > 10
    # `checkerboard=True` and `texture="checkerboard"` use the frame's own coordinates
    c1 = the_collection(plot.frame_errors(V1, F, checkerboard=True).axes[0]).get_facecolors()
    c2 = the_collection(plot.frame_errors(V1, F, texture="checkerboard").axes[0]).get_facecolors()
    np.testing.assert_array_equal(c1, c2)
    # values and texture: darkened odd cells, and a colour bar with the values' limits
    values = np.linspace(0, 1, len(F))
    fig = plot.frame_errors(V1, F, values, texture=V0)
    assert len(the_collection(fig.axes[0]).get_facecolors()) == len(F)
    assert len(fig.axes) == 2
    assert fig.axes[1].get_ylim() == (0.0, 1.0)  # the colour bar spans the values' limits


def test_frame_errors_on_given_axes(pair):
    V0, _, F = pair
    from matplotlib.figure import Figure

    fig = Figure()
    axes = fig.subplots(1, 2)
    out = plot.frame_errors(V0, F, np.ones(len(F)), ax=axes[1], colorbar=False)
    assert out is fig
    assert len(axes[1].collections) == 1 and not axes[0].collections


def test_error_histograms(pair, tmp_path):
    V0, _, F = pair
    rng = np.random.default_rng(0)
    K, D = rng.normal(size=len(F)), rng.normal(size=len(F))
    fig = plot.error_histograms(K, D, bins=20)
    assert len(fig.axes) == 2
    for ax, x in zip(fig.axes, (K, D), strict=True):
        assert len(ax.patches) == 20
        assert sum(p.get_height() for p in ax.patches) == len(F)
        lo, hi = ax.patches[0].get_x(), ax.patches[-1].get_x() + ax.patches[-1].get_width()
        np.testing.assert_allclose([lo, hi], [np.abs(x).min(), np.abs(x).max()])
    assert png_variance(fig, tmp_path / "hist.png") > 10
    for ax in fig.axes:  # counts on a log axis; ticks that do not run together
        assert ax.get_yscale() == "log"
        assert len(ax.get_xticks()) <= 7


def test_error_histograms_of_small_and_constant_errors(pair, tmp_path):
    """Errors of 1e-4 are labelled with a common power of ten (no "0.00050.0010..."), and an
    error that is zero on every face says so instead of drawing one bar of made-up width."""
    V0, _, F = pair
    D = np.random.default_rng(1).uniform(0, 3e-3, size=len(F))
    fig = plot.error_histograms(np.zeros(len(F)), D)
    axK, axD = fig.axes
    assert not axK.patches
    assert [t.get_text() for t in axK.texts] == [f"all {len(F)} faces: 0"]
    fig.canvas.draw()
    labels = [t.get_text() for t in axD.get_xticklabels() if t.get_text()]
    assert labels and all(len(text) <= 6 for text in labels), labels
    assert axD.xaxis.get_offset_text().get_text().replace("\u2212", "-") == "1e-3"


def test_constant_errors_say_so_on_the_colour_bar(pair, tmp_path):
    V0, _, F = pair
    fig = plot.frame_errors(V0, F, np.zeros(len(F)), label="|K_err|")
    cbar_ax = fig.axes[1]
    assert "(all faces 0)" in cbar_ax.get_ylabel()
    assert list(cbar_ax.get_yticks()) == [0.0]
    fig = plot.frame_errors(V0, F, np.linspace(0, 1, len(F)), label="|K_err|")
    assert fig.axes[1].get_ylabel() == "|K_err|"


def test_distortion_curves(pair, frames, tmp_path):
    V0, V1, F = pair
    ts, X = frames
    fig = plot.distortion_curves(V0, V1, X, ts, F)
    axK, axD = fig.axes[:2]
    assert len(axK.lines) == 50 and len(axD.lines) == 75
    K1, D1 = (np.asarray(x) for x in ji.distortion(V0, V1, F))
    groups = plot.select_faces(V0, V1, F)
    colors = [matplotlib.colors.to_hex(line.get_color()) for line in axK.lines]
    assert set(colors) == {"#800080", "#ff0000"}  # purple, red
    # the curves end (t = 1) at the target's distortions, in log scale
    endsK = np.array([line.get_ydata()[-1] for line in axK.lines])
    np.testing.assert_allclose(
        endsK, np.log(K1[np.r_[groups["K_least"], groups["K_most"]]]), atol=1e-12
    )
    endsD = np.array([line.get_ydata()[-1] for line in axD.lines])
    order = np.r_[groups["D_least"], groups["D_down"], groups["D_up"]]
    np.testing.assert_allclose(endsD, np.log(D1[order]), atol=1e-12)
    np.testing.assert_allclose([line.get_ydata()[0] for line in axD.lines], 0, atol=1e-12)
    # the selections are the extremes
    assert K1[groups["K_most"]].min() >= K1[groups["K_least"]].max()
    assert D1[groups["D_up"]].min() >= D1[groups["D_down"]].max()
    assert np.abs(np.log(D1[groups["D_least"]])).max() <= np.abs(np.log(D1)).max()
    assert png_variance(fig, tmp_path / "curves.png") > 10


def test_select_faces_small_mesh():
    V = np.array([[0.0, 0], [1, 0], [0, 1], [1, 1]])
    F = np.array([[0, 1, 2], [1, 3, 2]])
    g = plot.select_faces(V, V * [2.0, 1.0], F, n=25)
    assert len(g["K_least"]) == len(g["K_most"]) == 1
    assert len(g["D_up"]) == 0


def test_curvature_curves(tmp_path):
    ts = np.linspace(0, 1, 7)
    per_vertex = np.abs(np.random.default_rng(1).normal(size=(7, 30)))
    per_vertex[3, :5] = np.nan
    fig = plot.curvature_curves(ts, {"linear": ts**2, "sqrt": ts / 2, "log": per_vertex})
    ax = fig.axes[0]
    assert [line.get_label() for line in ax.lines] == ["linear", "sqrt", "log"]
    np.testing.assert_allclose(ax.lines[0].get_ydata(), ts**2)
    np.testing.assert_allclose(ax.lines[2].get_ydata(), np.nanmean(per_vertex, axis=1))
    assert png_variance(fig, tmp_path / "curv.png") > 10
    with pytest.raises(ValueError, match="shape"):
        plot.curvature_curves(ts, {"log": ts[:3]})


def test_comparison_grid_shares_limits(pair, frames, tmp_path):
    V0, V1, F = pair
    _, X = frames
    fr = {("linear", "arap"): X[1], ("log", "arap"): X[2], ("log", "baxter"): X[3]}
    fig = plot.comparison_grid(V0, V1, F, fr, error="D")
    panels = [ax for ax in fig.axes if ax.collections and len(ax.collections[0].get_paths()) > 1]
    assert len(panels) == 3
    worst = max(
        np.abs(np.asarray(ji.distortion_error(V0, V1, Vt, F)[1])).max() for Vt in fr.values()
    )
    for ax in panels:
        coll = the_collection(ax)
        assert len(coll.get_paths()) == len(F)
        np.testing.assert_allclose(coll.get_clim(), (0.0, worst), rtol=1e-12)
    # the panel of (log, arap) shows that frame's errors
    ax = next(a for a in panels if a.get_title().startswith("log / arap"))
    np.testing.assert_allclose(
        the_collection(ax).get_array(),
        np.abs(np.asarray(ji.distortion_error(V0, V1, X[2], F)[1])),
        atol=1e-12,
    )
    # 2 x 2 grid, one empty cell removed, plus one colour bar
    assert len(fig.axes) == 4
    assert png_variance(fig, tmp_path / "grid.png") > 10
    with pytest.raises(ValueError, match="error"):
        plot.comparison_grid(V0, V1, F, fr, error="X")


def test_save_animation_gif(pair, frames, tmp_path):
    from PIL import Image

    V0, V1, F = pair
    ts, X = frames
    values = np.abs(np.random.default_rng(2).normal(size=(len(ts), len(F))))
    path = plot.save_animation(X, F, tmp_path / "anim.gif", values=values, fps=5, dpi=40)
    assert path == tmp_path / "anim.gif"
    with Image.open(path) as im:
        assert im.n_frames == len(ts)
        im.seek(2)
        assert np.asarray(im.convert("L"), dtype=float).var() > 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.gif"]  # no temporary left
    plot.save_animation(X, F, tmp_path / "tex.gif", texture_from=V0, dpi=30)
    with Image.open(tmp_path / "tex.gif") as im:
        assert im.n_frames == len(ts)


def test_each_animation_frame_is_the_frame_drawn_alone(pair, tmp_path):
    """The frames after the first restore the shared parts (the colour bar) and draw their own
    faces and title: each is the image of that frame drawn alone, nothing left of the one
    before. The frames share their bounding box (the source and its mirror image), so that the
    frame drawn alone has the animation's limits."""
    from PIL import Image

    V0, _, F = pair
    V0 = np.asarray(V0)
    mirror = V0.copy()
    mirror[:, 0] = V0[:, 0].min() + V0[:, 0].max() - V0[:, 0]
    X = np.stack([V0, mirror, V0])
    values = np.abs(np.random.default_rng(3).normal(size=(3, len(F))))
    kwargs = dict(vmin=0.0, vmax=float(values.max()), dpi=40)
    titles = ["first", "second", "third"]
    plot.save_animation(X, F, tmp_path / "all.gif", values=values, titles=titles, **kwargs)

    def rgb(path, i):
        with Image.open(path) as im:
            im.seek(i)
            return np.asarray(im.convert("RGB"))

    for i in (1, 2):
        alone = tmp_path / f"alone{i}.gif"
        plot.save_animation(X[i : i + 1], F, alone, values=values[i : i + 1],
                            titles=titles[i : i + 1], **kwargs)  # fmt: skip
        np.testing.assert_array_equal(rgb(tmp_path / "all.gif", i), rgb(alone, 0))
    assert not np.array_equal(rgb(tmp_path / "all.gif", 0), rgb(tmp_path / "all.gif", 1))


def test_save_animation_errors(pair, frames, tmp_path, monkeypatch):
    _, _, F = pair
    _, X = frames
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="ffmpeg not found.*gif"):
        plot.save_animation(X, F, tmp_path / "anim.mp4")
    with pytest.raises(ValueError, match="use .gif or .mp4"):
        plot.save_animation(X, F, tmp_path / "anim.avi")
    with pytest.raises(ValueError, match="values"):
        plot.save_animation(X, F, tmp_path / "a.gif", values=np.zeros((2, len(F))))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(__import__("shutil").which("ffmpeg") is None, reason="ffmpeg not installed")
def test_save_animation_mp4(pair, frames, tmp_path):
    _, _, F = pair
    _, X = frames
    path = plot.save_animation(X, F, tmp_path / "anim.mp4", dpi=40)
    assert path.stat().st_size > 0
