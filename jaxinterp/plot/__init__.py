"""Figures of the paper's Sec. 7: distortion errors over a frame, histograms, distortion and
curvature curves, comparison grids and animations.

Every function draws with Matplotlib's object-oriented API on a `matplotlib.figure.Figure` that is
not registered with `pyplot` (so nothing opens a window, the Agg backend is enough, and figures are
freed when dropped) unless an `ax` is passed, and returns the Figure: save it with
`fig.savefig("errors.png")`, or display it in a notebook. Matplotlib is imported only when a
function is called. The inputs are NumPy or JAX arrays; the plotting itself is NumPy.
"""

from ._animation import save_animation as save_animation
from ._colors import checkerboard as checkerboard
from ._curves import (
    curvature_curves as curvature_curves,
    distortion_curves as distortion_curves,
    select_faces as select_faces,
)
from ._frame import error_histograms as error_histograms, frame_errors as frame_errors
from ._grid import comparison_grid as comparison_grid

__all__ = [
    "checkerboard",
    "comparison_grid",
    "curvature_curves",
    "distortion_curves",
    "error_histograms",
    "frame_errors",
    "save_animation",
    "select_faces",
]
