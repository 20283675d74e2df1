"""Vision (paper section 2.1): depth frame -> object cloud -> vector field -> line skeleton.

cloud = object_cloud_from_depth(depth_m, intrinsics, T_cam2world, robot=RobotPose(...))
result = extract_skeleton(cloud.points, base_normal=cloud.base_normal)
result.skeleton          # artimodel.types.Skeleton
"""

from .robot_filter import SelfFilterParams, robot_point_mask
from .robot_model import RobotModel, RobotPose, resolve_urdf_path
from .segmentation import (
    ObjectCloud,
    PlaneInfo,
    SegmentationParams,
    euclidean_clusters,
    object_cloud_from_depth,
    object_cloud_from_points,
    ransac_plane,
)
from .skeleton import SkeletonLine, SkeletonParams, SkeletonResult, extract_skeleton
from .vector_field import (
    FieldParams,
    ObjectScale,
    VectorField,
    compute_vector_field,
    estimate_scale,
    smooth_field,
)

__all__ = [
    "SelfFilterParams",
    "robot_point_mask",
    "RobotModel",
    "RobotPose",
    "resolve_urdf_path",
    "ObjectCloud",
    "PlaneInfo",
    "SegmentationParams",
    "euclidean_clusters",
    "object_cloud_from_depth",
    "object_cloud_from_points",
    "ransac_plane",
    "SkeletonLine",
    "SkeletonParams",
    "SkeletonResult",
    "extract_skeleton",
    "FieldParams",
    "ObjectScale",
    "VectorField",
    "compute_vector_field",
    "estimate_scale",
    "smooth_field",
]
