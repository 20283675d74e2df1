"""Input / output at the edge: recordings, depth PNG, point clouds (PCD/PLY), ROS bags, depth
folders (TUM RGB-D), atomic writes.

Nothing here imports ``rosbags`` at import time; :mod:`artimodel.io.rosbag` loads it when used.
"""

from .atomic import atomic_directory, atomic_write_bytes, atomic_write_json, atomic_write_text
from .depth_png import depth_from_units, depth_to_units, read_depth_png, write_depth_png
from .model_json import model_from_dict, read_model_json, write_model_json
from .pointcloud import (
    PointCloud,
    read_pcd,
    read_ply,
    read_point_cloud,
    write_pcd,
    write_ply,
    write_point_cloud,
)
from .recording import (
    Demonstration,
    DemoTruth,
    GroundTruth,
    Recording,
    RecordingMeta,
    RecordingWriter,
    load_meta,
    load_recording,
    quantize_time,
    read_csv_table,
    write_csv_table,
)
from .rosbag import BagImportResult, BagTopic, bag_topics, export_bag, import_bag
from .trajectory import TrajectoryFileError, read_trajectory
from .tum import DepthFolderImportResult, import_depth_folder

__all__ = [
    "TrajectoryFileError",
    "read_trajectory",
    "atomic_directory",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "depth_from_units",
    "depth_to_units",
    "read_depth_png",
    "write_depth_png",
    "model_from_dict",
    "read_model_json",
    "write_model_json",
    "PointCloud",
    "read_pcd",
    "read_ply",
    "read_point_cloud",
    "write_pcd",
    "write_ply",
    "write_point_cloud",
    "Demonstration",
    "DemoTruth",
    "GroundTruth",
    "Recording",
    "RecordingMeta",
    "RecordingWriter",
    "load_meta",
    "load_recording",
    "quantize_time",
    "read_csv_table",
    "write_csv_table",
    "BagImportResult",
    "BagTopic",
    "bag_topics",
    "export_bag",
    "import_bag",
    "DepthFolderImportResult",
    "import_depth_folder",
]
