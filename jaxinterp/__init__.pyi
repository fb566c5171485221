"""The public names of jaxinterp, by stage of the pipeline (geometry -> blend -> realize -> frame).

`__init__.py` imports each on first use; this file is the one list of them.
"""

# inputs: meshes, files, outlines, flattening, target poses
from . import deform as deform
from ._flatten import flatten as flatten, flatten_file as flatten_file
from ._io import (
    MeshFormatError as MeshFormatError,
    load_mesh as load_mesh,
    load_mesh_raw as load_mesh_raw,
    save_mesh as save_mesh,
)
from ._outline import (
    blob_outline as blob_outline,
    demo_mesh as demo_mesh,
    figure_outline as figure_outline,
    mesh_from_outline as mesh_from_outline,
    star_outline as star_outline,
)

# geometry: validated meshes, their topology, soups, Laplacians, intrinsic quantities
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
from ._soup import soup_triangles as soup_triangles
from ._laplacian import EdgeLaplacian as EdgeLaplacian
from ._lscm import corner_laplacian as corner_laplacian
from ._intrinsic import (
    curvature as curvature,
    triangle_inequality_violations as triangle_inequality_violations,
)

# blend: per-face Jacobians and metrics (Alg. 1/2), edge lengths (Alg. 3), distortion (Eq. 1-6)
from ._blend import (
    blend_edge_lengths as blend_edge_lengths,
    blend_jacobians as blend_jacobians,
    blend_metrics as blend_metrics,
    face_jacobians as face_jacobians,
)
from ._distortion import (
    distortion as distortion,
    distortion_error as distortion_error,
    flipped_faces as flipped_faces,
)

# realize: the realizations of Sec. 6 and the global rigid motion (Alg. 4 line 12)
from ._realization import AbstractRealization as AbstractRealization
from ._lscm import LSCM as LSCM
from ._local_global import LocalGlobal as LocalGlobal
from ._baxter import Baxter as Baxter
from ._bff import BFF as BFF
from ._cetm import CETM as CETM
from ._align import (
    AbstractAlignment as AbstractAlignment,
    Anchors as Anchors,
    Centroid as Centroid,
)

# solve: linear and fixed-point solvers beneath the realizations
from ._linear_solve import CG as CG, Cholesky as Cholesky, SolveStats as SolveStats
from ._fixed_point import Anderson as Anderson, FixedPointIteration as FixedPointIteration

# frame: the interpolation itself, and the compiled programs kept between processes
from ._interpolate import Frame as Frame, Interpolator as Interpolator, interpolate as interpolate
from ._cache import use_compilation_cache as use_compilation_cache

# beyond the paper: several poses (log-Euclidean blending), keyframe animation, pose-space IK
from ._pose_kernel import (
    blend_pose_jacobians as blend_pose_jacobians,
    pose_angles as pose_angles,
)
from ._pose_blend import PoseBlend as PoseBlend, pose_distortion_error as pose_distortion_error
from ._keyframes import (
    Keyframes as Keyframes,
    bspline_knots as bspline_knots,
    bspline_weights as bspline_weights,
)
from ._pose_ik import PoseIK as PoseIK, pose_ik as pose_ik

# plots
from . import plot as plot

__version__: str
