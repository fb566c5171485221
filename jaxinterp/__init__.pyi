"""The public names of jaxinterp, by stage of the pipeline (geometry -> blend -> realize -> frame),
each re-exported from the stage's subpackage.

`__init__.py` imports each on first use; this file is the one list of them.
"""

# the stages, as subpackages
from . import blend as blend
from . import deform as deform
from . import geometry as geometry
from . import inputs as inputs
from . import plot as plot
from . import poses as poses
from . import realize as realize
from . import solve as solve

# inputs: meshes, files, outlines, flattening (and `deform`: target poses)
from .inputs import (
    MeshFormatError as MeshFormatError,
    blob_outline as blob_outline,
    demo_mesh as demo_mesh,
    figure_outline as figure_outline,
    flatten as flatten,
    flatten_file as flatten_file,
    load_mesh as load_mesh,
    load_mesh_raw as load_mesh_raw,
    mesh_from_outline as mesh_from_outline,
    save_mesh as save_mesh,
    star_outline as star_outline,
)

# geometry: validated meshes, their topology, soups, Laplacians
from .geometry import (
    Connectivity as Connectivity,
    EdgeLaplacian as EdgeLaplacian,
    Mesh as Mesh,
    MeshTopology as MeshTopology,
    check_pair as check_pair,
    check_same_faces as check_same_faces,
    connectivity as connectivity,
    corner_laplacian as corner_laplacian,
    mesh_topology as mesh_topology,
    signed_areas as signed_areas,
    soup_triangles as soup_triangles,
    validate_faces as validate_faces,
    validate_mesh as validate_mesh,
)

# blend: per-face Jacobians and metrics (Alg. 1/2), edge lengths (Alg. 3), distortion (Eq. 1-6)
from .blend import (
    blend_edge_lengths as blend_edge_lengths,
    blend_jacobians as blend_jacobians,
    blend_metrics as blend_metrics,
    curvature as curvature,
    distortion as distortion,
    distortion_error as distortion_error,
    face_jacobians as face_jacobians,
    flipped_faces as flipped_faces,
    triangle_inequality_violations as triangle_inequality_violations,
)

# realize: the realizations of Sec. 6 and the global rigid motion (Alg. 4 line 12)
from .realize import (
    BFF as BFF,
    CETM as CETM,
    LSCM as LSCM,
    AbstractAlignment as AbstractAlignment,
    AbstractRealization as AbstractRealization,
    Anchors as Anchors,
    Baxter as Baxter,
    Centroid as Centroid,
    LocalGlobal as LocalGlobal,
)

# solve: linear and fixed-point solvers beneath the realizations
from .solve import (
    CG as CG,
    Anderson as Anderson,
    Cholesky as Cholesky,
    FixedPointIteration as FixedPointIteration,
    SolveStats as SolveStats,
)

# frame: the interpolation itself, and the compiled programs kept between processes
from ._interpolate import Frame as Frame, Interpolator as Interpolator, interpolate as interpolate
from ._padding import Buckets as Buckets
from ._programs import Programs as Programs
from ._cache import use_compilation_cache as use_compilation_cache

# beyond the paper: several poses (log-Euclidean blending), keyframe animation, pose-space IK
from .blend import blend_pose_jacobians as blend_pose_jacobians, pose_angles as pose_angles
from .poses import (
    Keyframes as Keyframes,
    PoseBlend as PoseBlend,
    PoseIK as PoseIK,
    bspline_knots as bspline_knots,
    bspline_weights as bspline_weights,
    pose_ik as pose_ik,
    pose_distortion_error as pose_distortion_error,
)

__version__: str
