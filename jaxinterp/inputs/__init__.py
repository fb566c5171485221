"""Inputs: mesh files (OBJ, OFF) read and written atomically, outlines meshed into demo shapes,
and the flattening of a surface mesh into the plane.

Around the pipeline: NumPy and SciPy, off the differentiable path.
"""

from ._flatten import flatten as flatten, flatten_file as flatten_file
from ._io import (
    MeshFormatError as MeshFormatError,
    load_mesh as load_mesh,
    load_mesh_raw as load_mesh_raw,
    save_mesh as save_mesh,
)
from ._outline import demo_mesh as demo_mesh, mesh_from_outline as mesh_from_outline
from ._shapes import (
    blob_outline as blob_outline,
    figure_outline as figure_outline,
    star_outline as star_outline,
)
