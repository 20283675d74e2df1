"""Input / output at the edge: recordings, depth PNG, atomic writes."""

from .atomic import atomic_directory, atomic_write_bytes, atomic_write_json, atomic_write_text
from .depth_png import depth_from_units, depth_to_units, read_depth_png, write_depth_png
from .recording import (
    Demonstration,
    DemoTruth,
    GroundTruth,
    Recording,
    RecordingMeta,
    RecordingWriter,
    load_meta,
    load_recording,
    read_csv_table,
    write_csv_table,
)

__all__ = [
    "atomic_directory",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "depth_from_units",
    "depth_to_units",
    "read_depth_png",
    "write_depth_png",
    "Demonstration",
    "DemoTruth",
    "GroundTruth",
    "Recording",
    "RecordingMeta",
    "RecordingWriter",
    "load_meta",
    "load_recording",
    "read_csv_table",
    "write_csv_table",
]
