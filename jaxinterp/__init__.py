"""jaxinterp: planar shape interpolation with logarithmic metric blending.

An implementation of Feldman & Ben-Chen, "On Planar Shape Interpolation With Logarithmic Metric
Blending" (SIGGRAPH 2025) in JAX: jit-compiled, vmapped over frames and differentiable with respect
to `t` and the vertices. Use float64 (`jax.config.update("jax_enable_x64", True)`).
"""

from . import deform as deform, plot as plot
from ._align import (
    AbstractAlignment as AbstractAlignment,
    Anchors as Anchors,
    Centroid as Centroid,
)
from ._baxter import Baxter as Baxter
from ._bff import BFF as BFF
from ._blend import (
    blend_edge_lengths as blend_edge_lengths,
    blend_jacobians as blend_jacobians,
    blend_metrics as blend_metrics,
    face_jacobians as face_jacobians,
)
from ._cetm import CETM as CETM
from ._distortion import (
    distortion as distortion,
    distortion_error as distortion_error,
    flipped_faces as flipped_faces,
)
from ._fixed_point import Anderson as Anderson, FixedPointIteration as FixedPointIteration
from ._flatten import flatten as flatten, flatten_file as flatten_file
from ._interpolate import Frame as Frame, Interpolator as Interpolator, interpolate as interpolate
from ._intrinsic import (
    curvature as curvature,
    triangle_inequality_violations as triangle_inequality_violations,
)
from ._io import (
    MeshFormatError as MeshFormatError,
    load_mesh as load_mesh,
    load_mesh_raw as load_mesh_raw,
    save_mesh as save_mesh,
)
from ._keyframes import (
    Keyframes as Keyframes,
    bspline_knots as bspline_knots,
    bspline_weights as bspline_weights,
)
from ._laplacian import EdgeLaplacian as EdgeLaplacian
from ._linear_solve import CG as CG, Cholesky as Cholesky, SolveStats as SolveStats
from ._local_global import LocalGlobal as LocalGlobal
from ._lscm import LSCM as LSCM, corner_laplacian as corner_laplacian
from ._mesh import (
    Mesh as Mesh,
    MeshTopology as MeshTopology,
    check_pair as check_pair,
    check_same_faces as check_same_faces,
    mesh_topology as mesh_topology,
    signed_areas as signed_areas,
    validate_faces as validate_faces,
    validate_mesh as validate_mesh,
)
from ._outline import (
    blob_outline as blob_outline,
    demo_mesh as demo_mesh,
    figure_outline as figure_outline,
    mesh_from_outline as mesh_from_outline,
    star_outline as star_outline,
)
from ._pose_blend import PoseBlend as PoseBlend, pose_distortion_error as pose_distortion_error
from ._pose_ik import PoseIK as PoseIK, pose_ik as pose_ik
from ._pose_kernel import (
    blend_pose_jacobians as blend_pose_jacobians,
    pose_angles as pose_angles,
)
from ._realization import AbstractRealization as AbstractRealization
from ._soup import soup_triangles as soup_triangles

__version__ = "0.1.0"
