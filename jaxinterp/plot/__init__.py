"""Figures of the paper's Sec. 7: distortion errors over a frame, histograms, distortion and
curvature curves, comparison grids and animations. See `jaxinterp._plot` for the details;
Matplotlib is imported only when a function is called."""

from ._plot import (
    checkerboard as checkerboard,
    comparison_grid as comparison_grid,
    curvature_curves as curvature_curves,
    distortion_curves as distortion_curves,
    error_histograms as error_histograms,
    frame_errors as frame_errors,
    save_animation as save_animation,
    select_faces as select_faces,
)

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
