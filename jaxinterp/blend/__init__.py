"""Blending (Sec. 4-5): per-face Jacobians and their pullback metrics blended logarithmically,
linearly or by square root (Alg. 1/2, Eq. 3, 12), edge lengths (Alg. 3, Eq. 15-17), the
multi-pose log-Euclidean blend, the distortion measures (Eq. 1-6) and the range of `t` over which
a blend stays representable.

The second stage (`geometry -> blend -> realize -> frame`).
"""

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
from ._lengths import (
    blended_lengths as blended_lengths,
    curvature as curvature,
    triangle_inequality_violations as triangle_inequality_violations,
)
from ._pose_kernel import (
    blend_pose_jacobians as blend_pose_jacobians,
    pose_angles as pose_angles,
)
