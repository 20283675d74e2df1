"""Recording directories (artimodel.io.recording): round trip, cloud frames, and every bad part."""
# ruff: noqa: E501 - tables of cases read better one per line

from __future__ import annotations

import json

import numpy as np
import pytest
from _iosynth import INTR, camera_pose, make_recording
from PIL import Image

from artimodel.errors import InputError, RecordingError
from artimodel.geometry import points_from_depth, transform_points
from artimodel.io import (
    Demonstration,
    RecordingMeta,
    RecordingWriter,
    depth_to_units,
    load_meta,
    load_recording,
    quantize_time,
    read_csv_table,
    read_depth_png,
    write_csv_table,
    write_depth_png,
)


def test_depth_recording_round_trip(tmp_path):
    make_recording(tmp_path / "rec", n_frames=3, n_demos=2, truth=True, seed=5)
    rec = load_recording(tmp_path / "rec")
    rng = np.random.default_rng(5)  # replay the generator of make_recording
    assert rec.frame_kind == "depth" and rec.n_frames == 3
    for i in range(3):
        rng.normal(size=7)
        d = rng.uniform(0.5, 4.0, (INTR.height, INTR.width))
        d[rng.random((INTR.height, INTR.width)) < 0.1] = 0.0
        np.testing.assert_array_equal(rec.depth_units(i), depth_to_units(d))
    np.testing.assert_array_equal(rec.timestamps, quantize_time(np.arange(3) / 30.0))
    assert rec.robot_positions.shape == (3, 7)
    assert [d.n_samples for d in rec.demos] == [150, 160]
    assert rec.ground_truth.frame_states.shape == (3, 1)
    assert rec.ground_truth.demos[1].state.shape == (160, 1)
    # cloud(i): one row per pixel, NaN at holes; points(i): the valid ones in the world frame.
    cloud = rec.cloud(0)
    assert cloud.shape == (INTR.height * INTR.width, 3)
    valid = np.all(np.isfinite(cloud), axis=1)
    np.testing.assert_array_equal(valid, rec.depth_units(0).ravel() > 0)
    np.testing.assert_allclose(rec.points(0), transform_points(cloud[valid], rec.meta.T_cam2world))


def test_cloud_recording_points_and_depth(tmp_path):
    rng = np.random.default_rng(1)
    pts_org = rng.normal(size=(INTR.height * INTR.width, 3)) + [0, 0, 3]
    pts_org[::5] = np.nan
    pts_free = rng.normal(size=(100, 3)) * 0.2 + [0, 0, 2]
    meta = RecordingMeta(object="x", intrinsics=INTR, T_cam2world=camera_pose(1))
    with RecordingWriter(tmp_path / "rec", meta) as w:
        w.add_cloud(pts_org, 0.0, organized=True)
        w.add_cloud(pts_free, 0.1)
    rec = load_recording(tmp_path / "rec")
    assert rec.frame_kind == "cloud" and rec.n_frames == 2
    assert not (tmp_path / "rec" / "depth").exists()
    f32 = pts_org.astype(np.float32).astype(np.float64)
    np.testing.assert_array_equal(rec.cloud(0), f32)
    ok = np.all(np.isfinite(f32), axis=1)
    np.testing.assert_allclose(rec.points(0), transform_points(f32[ok], camera_pose(1)), atol=0)
    # Organised: depth is the cloud's z (0 where NaN or behind the camera), exact.
    z = f32[:, 2].reshape(INTR.height, INTR.width)
    np.testing.assert_array_equal(rec.depth(0), np.where(np.isfinite(z) & (z > 0), z, 0.0))
    # Unorganised: projected with the intrinsics; back-projection lands on the same rays.
    depth1 = rec.depth(1)
    back, _ = points_from_depth(depth1, INTR)
    assert 0 < len(back) <= 100
    assert np.all(np.abs(back[:, 2] - 2.0) < 1.0)


def test_writer_refuses_mixed_frames_and_leaves_nothing(tmp_path):
    meta = RecordingMeta(object="x", intrinsics=INTR, T_cam2world=np.eye(4))
    with (
        pytest.raises(InputError, match="holds depth images or point clouds, not both"),
        RecordingWriter(tmp_path / "rec", meta) as w,
    ):
        w.add_frame(np.ones((INTR.height, INTR.width)), 0.0)
        w.add_cloud(np.ones((5, 3)), 0.1)
    assert list(tmp_path.iterdir()) == []


def test_writer_checks_demo_times_and_values(tmp_path):
    meta = RecordingMeta(object="x", intrinsics=INTR, T_cam2world=np.eye(4))
    for t, msg in [
        ([0.0, 1e-10, 2e-10], "strictly increasing"),
        ([0.0, np.nan, 1.0], "finite times"),
    ]:
        with pytest.raises(InputError, match=msg), RecordingWriter(tmp_path / "rec", meta) as w:
            w.add_demo(Demonstration(t=t, position=np.zeros((3, 3)), force=np.zeros((3, 3))))
    with (
        pytest.raises(InputError, match="finite positions and forces"),
        RecordingWriter(tmp_path / "rec", meta) as w,
    ):
        w.add_demo(
            Demonstration(t=[0, 1, 2], position=np.full((3, 3), np.inf), force=np.zeros((3, 3)))
        )
    assert not (tmp_path / "rec").exists()


def test_overwrite_failure_keeps_the_old_recording(tmp_path):
    make_recording(tmp_path / "rec", n_frames=2, n_demos=0)
    before = sorted(p.relative_to(tmp_path) for p in (tmp_path / "rec").rglob("*"))
    meta = RecordingMeta(object="x", intrinsics=INTR, T_cam2world=np.eye(4))
    with (
        pytest.raises(InputError, match="Expected a depth frame of 24 x 32"),
        RecordingWriter(tmp_path / "rec", meta) as w,
    ):
        w.add_frame(np.ones((3, 3)), 0.0)
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "rec").rglob("*")) == before
    assert load_recording(tmp_path / "rec").n_frames == 2
    assert [p.name for p in tmp_path.iterdir()] == ["rec"]


def test_quantize_time_is_what_a_ros_stamp_holds():
    t = np.arange(1000) / 30.0
    q = quantize_time(t)
    ns = np.round(t * 1e9).astype(np.int64)
    np.testing.assert_array_equal(q, ns / 1e9)
    assert np.max(np.abs(q - t)) <= 0.5e-9


# --- every bad part of a recording ------------------------------------------------------------


def _meta_dict(tmp_path):
    make_recording(tmp_path / "rec", n_frames=2, n_demos=1)
    return json.loads((tmp_path / "rec" / "meta.json").read_text())


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(schema_version=99), r"Expected schema_version 1 in .*meta\.json, got 99"),
        (lambda d: d.pop("schema_version"), r"Expected schema_version 1 .* got None"),
        (lambda d: d.pop("camera"), r"Expected a 'camera' object"),
        (lambda d: d["camera"].pop("fx"), r"Expected field 'fx' in camera intrinsics"),
        (lambda d: d["camera"].update(fx=float("nan")), r"camera fx to be a positive number, got nan"),
        (lambda d: d["camera"].update(width=64.5), r"camera width to be a positive integer"),
        (lambda d: d["camera"].update(T_cam2world=[[1, 0], [0, 1]]), r"shape \(4, 4\), got shape \(2, 2\)"),
        (lambda d: d["camera"]["T_cam2world"][0].__setitem__(0, float("inf")), r"NaN/Inf"),
        (lambda d: d["camera"]["T_cam2world"][0].__setitem__(0, 2.0), r"rotation in its upper-left"),
        (lambda d: d.update(frame_rate=float("inf")), r"positive number for 'frame_rate'"),
        (lambda d: d.update(force_rate="fast"), r"positive number for 'force_rate'"),
        (lambda d: d.update(robot=[1, 2]), r"Expected 'robot' to be a JSON object"),
    ],
)  # fmt: skip
def test_bad_meta_json(tmp_path, edit, message):
    d = _meta_dict(tmp_path)
    edit(d)
    (tmp_path / "rec" / "meta.json").write_text(json.dumps(d))
    with pytest.raises(RecordingError, match=message):
        load_recording(tmp_path / "rec")


@pytest.mark.parametrize(
    ("content", "message"),
    [(b"", r"Cannot parse .*meta\.json as JSON"), (b"{\"schema", r"Cannot parse"),
     (b"\xff\xfe", r"Cannot parse"), (b"[1, 2]", r"Expected a JSON object in .*meta\.json, got list")],
)  # fmt: skip
def test_meta_json_not_json(tmp_path, content, message):
    _meta_dict(tmp_path)
    (tmp_path / "rec" / "meta.json").write_bytes(content)
    with pytest.raises(RecordingError, match=message):
        load_recording(tmp_path / "rec")
    with pytest.raises(RecordingError, match=message):
        load_meta(tmp_path / "rec" / "meta.json")


@pytest.mark.parametrize(
    ("rel", "content", "message"),
    [
        ("depth/timestamps.csv", "frame\n0\n1\n", r"Expected columns frame,t in .*timestamps\.csv, got frame"),
        ("depth/timestamps.csv", "frame,t,x\n0,0,0\n1,1,1\n", r"Expected columns frame,t .* got frame,t,x"),
        ("depth/timestamps.csv", "frame,t\n0,0\n1,nan\n", r"finite numbers in .*timestamps\.csv, found NaN/Inf on line 3"),
        ("depth/timestamps.csv", "frame,t\n0,0\n1,inf\n", r"NaN/Inf on line 3"),
        ("depth/timestamps.csv", "", r"Expected a header line in .*timestamps\.csv, the file is empty"),
        ("depth/timestamps.csv", "frame,t\n0,0\n2,1\n", r"Expected frames 0\.\.1 in order"),
        ("depth/timestamps.csv", "frame,t\n0,0\n1\n", r"Expected 2 values on line 3"),
        ("depth/timestamps.csv", "frame,t\n0,0\n1,abc\n", r"Expected numbers on line 3"),
        ("depth/timestamps.csv", "frame,t\n0,0\n1,1\n2,2\n", r"Expected the frame file .*000002\.png"),
        ("demos/demo_000.csv", "t,x,y,z,fx,fy\n0,0,0,0,0,0\n", r"Expected columns t,x,y,z,fx,fy,fz in .*demo_000\.csv"),
        ("demos/demo_000.csv", "t,x,y,z,fx,fy,fz,tz\n0,0,0,0,0,0,0,0\n", r"got t,x,y,z,fx,fy,fz,tz"),
        ("demos/demo_000.csv", "t,x,y,z,fx,fy,fz\n0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n", r"strictly increasing times .*demo_000"),
        ("demos/demo_000.csv", "t,x,y,z,fx,fy,fz\n0,0,0,0,nan,0,0\n", r"NaN/Inf on line 2"),
        ("robot/joint_positions.csv", "frame,q_0\n0,0\n", r"one row per depth frame \(2\)"),
        ("ground_truth.json", "{\"joints\": 3}", r"Expected a list of joints"),
        ("ground_truth.json", "{\"joints\": [{\"type\": \"screw\"}]}", r"Bad joint .*ground_truth\.json"),
        ("ground_truth.json", "{\"joints\": [], \"frame_states\": [[1], [2, 3]]}", r"frame_states"),
    ],
)  # fmt: skip
def test_bad_recording_files(tmp_path, rel, content, message):
    make_recording(tmp_path / "rec", n_frames=2, n_demos=1)
    (tmp_path / "rec" / rel).parent.mkdir(exist_ok=True)
    (tmp_path / "rec" / rel).write_text(content)
    with pytest.raises(RecordingError, match=message):
        load_recording(tmp_path / "rec")


@pytest.mark.parametrize(
    ("writer", "message"),
    [
        (lambda p: p.write_bytes(b""), r"truncated or not a PNG"),
        (lambda p: p.write_bytes(p.read_bytes()[:60]), r"truncated or not a PNG"),
        (lambda p: p.write_bytes(b"GIF89a" + b"\0" * 30), r"truncated or not a PNG"),
        (lambda p: Image.new("L", (32, 24)).save(p, format="PNG"), r"16-bit greyscale .* mode 'L'"),
        (lambda p: Image.new("RGB", (32, 24)).save(p, format="PNG"), r"mode 'RGB'"),
        (lambda p: Image.new("L", (32, 24)).save(p, format="JPEG"), r"PNG depth image, got JPEG"),
        (lambda p: write_depth_png(p, np.zeros((20, 32), np.uint16)), r"Expected 24 x 32 px .* got 20 x 32"),
    ],
)  # fmt: skip
def test_bad_depth_frames(tmp_path, writer, message):
    make_recording(tmp_path / "rec", n_frames=2, n_demos=0)
    frame = tmp_path / "rec" / "depth" / "000001.png"
    writer(frame)
    rec = load_recording(tmp_path / "rec")  # frames load lazily
    rec.depth_units(0)
    with pytest.raises(InputError, match=message) as info:
        rec.depth(1)
    assert "000001.png" in str(info.value)


def test_bad_frame_index_and_missing_recording(tmp_path):
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=2, n_demos=0))
    for i, msg in [
        (2, r"frame index in \[0, 2\), got 2"),
        (-1, "got -1"),
        (1.5, "integer frame index"),
    ]:
        with pytest.raises(InputError, match=msg):
            rec.points(i)
    with pytest.raises(RecordingError, match=r"Expected a recording directory at .*nowhere"):
        load_recording(tmp_path / "nowhere")
    (tmp_path / "file").write_text("x")
    with pytest.raises(RecordingError, match="not a folder"):
        load_recording(tmp_path / "file")


def test_depth_png_reader_edge_cases(tmp_path):
    write_depth_png(tmp_path / "a.png", np.array([[0, 65535], [1, 1000]], np.uint16))
    np.testing.assert_array_equal(read_depth_png(tmp_path / "a.png"), [[0, 65535], [1, 1000]])
    with pytest.raises(InputError, match=r"does not exist"):
        read_depth_png(tmp_path / "nope.png")
    with pytest.raises(InputError, match=r"uint16 with shape \(height, width\), got float64"):
        write_depth_png(tmp_path / "b.png", np.zeros((2, 2)))
    assert not (tmp_path / "b.png").exists()


def test_csv_table_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    tab = rng.normal(size=(50, 4)) * 10.0 ** rng.integers(-300, 300, size=(50, 4))
    write_csv_table(tmp_path / "t.csv", ["a", "b", "c", "d"], tab)
    header, back = read_csv_table(tmp_path / "t.csv", ["a", "b", "c", "d"])
    assert header == ["a", "b", "c", "d"]
    np.testing.assert_array_equal(back, tab)


def test_png_header_size_checked_before_decoding(tmp_path):
    """A PNG whose header claims 100000 x 100000 px (a decompression bomb) fails fast."""
    import struct
    import zlib

    def chunk(kind, data):
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 16, 0, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 9))
    (tmp_path / "bomb.png").write_bytes(png + chunk(b"IEND", b""))
    with pytest.raises(
        InputError, match=r"Cannot read depth PNG .*bomb\.png: DecompressionBombError"
    ):
        read_depth_png(tmp_path / "bomb.png")
    # 9000 x 9000 px (under Pillow's limit): refused from the header, before 162 MB are decoded.
    make_recording(tmp_path / "rec", n_frames=1, n_demos=0)
    ihdr = struct.pack(">IIBBBBB", 9000, 9000, 16, 0, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 9))
    (tmp_path / "rec" / "depth" / "000000.png").write_bytes(png + chunk(b"IEND", b""))
    with pytest.raises(
        InputError, match=r"Expected 24 x 32 px in .*000000\.png .* got 9000 x 9000"
    ):
        load_recording(tmp_path / "rec").depth(0)
