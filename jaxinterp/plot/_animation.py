r"""Animations of a sequence of frames (GIF through Pillow, MP4 through ffmpeg), optionally coloured
by per-face values or the checkerboard texture; written atomically (`jaxinterp.inputs._atomic`).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
from collections.abc import Sequence
from typing import Any, cast

import numpy as np

from . import _colors, _common


def save_animation(
    frames: Any,
    F: Any,
    path: str | os.PathLike,
    *,
    values: Any = None,
    fps: float = 10,
    cmap: Any = None,
    vmin: float | None = None,
    vmax: float | None = None,
    texture_from: Any = None,
    cell: float | None = None,
    titles: Sequence[str] | None = None,
    dpi: int = 100,
    size: float = 4.0,
    colorbar: bool = True,
    label: str | None = None,
) -> pathlib.Path:
    r"""Render frames `(T, V, 2)` to an animated GIF (Pillow) or MP4 (ffmpeg).

    Every frame is drawn with Agg in fixed limits (the bounding box of all frames), faces
    coloured by `values` with colour limits shared by all frames, and/or the checkerboard of
    `texture_from` (see `frame_errors`); with neither, a flat mesh. The file is written
    atomically: to a temporary file in the same folder, then renamed over `path`.

    **Arguments:**

    - `frames`: `(T, V, 2)`; `F`: faces `(F, 3)`.
    - `path`: `*.gif` or `*.mp4` (the suffix picks the format). MP4 needs `ffmpeg` on the `PATH`.
    - `values`: `(T, F)` per-frame, per-face values, or `(F,)` for all frames, or `None`.
    - `fps`: frames per second. `cmap`, `vmin`, `vmax`, `label`, `colorbar`: as in
      `frame_errors` (limits over all frames). `titles`: one title per frame (default `t` index).
    - `dpi`, `size`: the resolution and the size in inches of the square frame.

    **Returns:** the path written.

    **Raises:** `ValueError` for bad shapes or an unsupported suffix; `RuntimeError` when MP4 is
    asked for and ffmpeg is not found (before anything is rendered).
    """
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: unsupported animation type {path.suffix!r}; use .gif or .mp4")
    ffmpeg: str = ""
    if suffix == ".mp4":
        found = shutil.which("ffmpeg")
        if found is None:
            raise RuntimeError(
                f"ffmpeg not found on the PATH, needed to write {path}; install ffmpeg or use .gif"
            )
        ffmpeg = found
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    X = np.asarray(frames, dtype=np.float64)
    if X.ndim != 3 or X.shape[2] < 2 or X.shape[0] < 1:
        raise ValueError(f"frames must have shape (T, V, 2) with T >= 1, got {X.shape}")
    X = X[..., :2]
    T = X.shape[0]
    Fi = _common.as_faces(F, X.shape[1])
    n_faces = Fi.shape[0]
    vals = None
    if values is not None:
        vals = np.asarray(values, dtype=np.float64)
        if vals.shape == (n_faces,):
            vals = np.broadcast_to(vals, (T, n_faces))
        if vals.shape != (T, n_faces):
            raise ValueError(
                f"values must have shape ({T}, {n_faces}) or ({n_faces},), got {vals.shape}"
            )
    if titles is not None and len(titles) != T:
        raise ValueError(f"titles must have one entry per frame ({T}), got {len(titles)}")
    parity = None if texture_from is None else _colors.checkerboard(texture_from, Fi, cell=cell)

    fig = _common.figure(
        figsize=(size + (0.9 if vals is not None and colorbar else 0.0), size), dpi=dpi
    )
    ax = fig.add_axes((0.02, 0.02, size / (fig.get_figwidth()) - 0.04, 0.9))
    _common.set_extent(ax, X.reshape(-1, 2))
    edge = (0.1, 0.1, 0.1, 0.35) if n_faces < 3000 else "face"
    coll = PolyCollection(X[0][Fi], edgecolors=edge, linewidths=0.3 if n_faces < 3000 else 0.0)
    ax.add_collection(coll, autolim=False)  # the limits are fixed: no polygon measured
    cm = norm = None
    if vals is not None:
        lo, hi = _colors.limits(vals.ravel(), vmin, vmax)
        cm = colormaps[cmap or _colors.default_cmap(lo)] if not hasattr(cmap, "N") else cmap
        norm = Normalize(lo, hi)
        if colorbar:
            from matplotlib.cm import ScalarMappable

            cax = fig.add_axes((size / fig.get_figwidth() - 0.02, 0.1, 0.035, 0.75))
            sm = ScalarMappable(norm=norm, cmap=cm)
            _colors.colorbar(fig, sm, vals.ravel(), label, vmin is None or vmax is None, cax=cax)
    title = ax.set_title("", y=1.0)  # at the top of the Axes (switched off: no ticks to avoid)
    canvas = cast(Any, fig.canvas)
    background: list[Any] = []  # what every frame shares: the colour bar, drawn once

    def render(i: int) -> np.ndarray:
        if i:  # frame 0's faces are the collection's own
            coll.set_verts(X[i][Fi])
        colors = _colors.face_colors(None if vals is None else vals[i], parity, cm, norm, n_faces)
        coll.set_facecolor(cast(Any, colors))
        if not background:  # the figure without the faces and the title, kept for every frame
            coll.set_visible(False)
            canvas.draw()
            coll.set_visible(True)
            background.append(canvas.copy_from_bbox(fig.bbox))
        else:
            canvas.restore_region(background[0])
        title.set_text(titles[i] if titles is not None else f"frame {i + 1}/{T}")
        ax.draw_artist(coll)
        ax.draw_artist(title)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    from ..inputs._atomic import atomic_path  # (`jaxinterp.inputs` imports JAX: only now)

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:  # complete under its name, or not there
        if suffix == ".gif":
            from PIL import Image

            images = [Image.fromarray(render(i)) for i in range(T)]
            # a palette of 255 colours per frame (fast octree: a smoother colour bar than
            # median cut, at a fraction of its time)
            images = [im.quantize(colors=255, method=Image.Quantize.FASTOCTREE) for im in images]
            images[0].save(
                tmp,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=max(1, round(1000 / fps)),
                loop=0,
                disposal=1,
            )
        else:
            first = render(0)
            h, w = first.shape[:2]
            cmd = [
                ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                "-s", f"{w}x{h}", "-r", f"{fps}", "-i", "-",
                "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p",
                "-vcodec", "libx264", "-f", "mp4", str(tmp),
            ]  # fmt: skip
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            assert proc.stdin is not None
            try:
                proc.stdin.write(first.tobytes())
                for i in range(1, T):
                    proc.stdin.write(render(i).tobytes())
                proc.stdin.close()
            except BrokenPipeError:
                pass
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            if proc.wait() != 0:
                raise RuntimeError(f"ffmpeg failed writing {path}: {err.strip()}")
    return path
