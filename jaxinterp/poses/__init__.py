"""Beyond the paper: several poses of one mesh. Log-Euclidean pose blending with the two-pose
method's distortion bounds (`PoseBlend`), keyframe animation by B-spline or piecewise weights
(`Keyframes`), and pose-space inverse kinematics through the differentiable frame (`pose_ik`).

Above the frame stage: each is built on the `Interpolator`'s realizations.
"""

from ._keyframes import (
    Keyframes as Keyframes,
    bspline_knots as bspline_knots,
    bspline_weights as bspline_weights,
)
from ._pose_blend import PoseBlend as PoseBlend, pose_distortion_error as pose_distortion_error
from ._pose_ik import PoseIK as PoseIK, pose_ik as pose_ik
