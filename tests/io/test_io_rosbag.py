"""ROS bag import / export (artimodel.io.rosbag) with bags written by rosbags' own writers."""
# ruff: noqa: E501 - tables of cases read better one per line

from __future__ import annotations

import numpy as np
import pytest
from _iosynth import make_recording

pytest.importorskip("rosbags", reason="rosbags is not installed (pip install 'artimodel[ros]')")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from artimodel.cli.main import main  # noqa: E402
from artimodel.errors import InputError  # noqa: E402
from artimodel.io import load_recording  # noqa: E402
from artimodel.io.rosbag import TfBuffer, bag_topics, export_bag, import_bag  # noqa: E402

VERSIONS = [(1, "sqlite3"), (2, "sqlite3"), (2, "mcap")]


def _bag_name(tmp_path, v, storage):
    return tmp_path / ("ros1.bag" if v == 1 else f"ros2_{storage}")


def assert_same_recording(a, b, exact_T=True):
    assert a.n_frames == b.n_frames
    assert a.frame_kind == b.frame_kind
    assert a.intrinsics == b.intrinsics
    np.testing.assert_array_equal(a.timestamps, b.timestamps)
    for i in range(a.n_frames):
        np.testing.assert_array_equal(a.depth_units(i), b.depth_units(i))
        np.testing.assert_array_equal(a.cloud(i), b.cloud(i))
    if exact_T:
        np.testing.assert_array_equal(a.meta.T_cam2world, b.meta.T_cam2world)
    else:  # through a quaternion: float64 rounding only
        np.testing.assert_allclose(a.meta.T_cam2world, b.meta.T_cam2world, rtol=0, atol=1e-15)
    if a.robot_positions is None:
        assert b.robot_positions is None
    else:
        np.testing.assert_array_equal(a.robot_positions, b.robot_positions)
    assert len(a.demos) == len(b.demos)
    for da, db in zip(a.demos, b.demos, strict=True):
        np.testing.assert_array_equal(da.t, db.t)
        np.testing.assert_array_equal(da.position, db.position)
        np.testing.assert_array_equal(da.force, db.force)
    assert a.meta.frame_rate == b.meta.frame_rate
    assert a.meta.force_rate == b.meta.force_rate


@pytest.mark.parametrize(("ros", "storage"), VERSIONS)
def test_bag_round_trip_reproduces_recording_arrays(tmp_path, ros, storage):
    rec = load_recording(
        make_recording(tmp_path / "rec", n_frames=4, n_demos=3, seed=ros, sim_clock=True)
    )
    assert rec.timestamps[0] == 0.033 and rec.demos[0].t[0] == 0.001
    bag = export_bag(rec, _bag_name(tmp_path, ros, storage), ros_version=ros, storage=storage)
    topics = {t.name: (t.msgtype, t.count) for t in bag_topics(bag)}
    assert topics["/camera/depth/image_raw"] == ("sensor_msgs/msg/Image", 4)
    assert topics["/ft_sensor/wrench"][1] == 150 + 160 + 170
    result = import_bag(bag, tmp_path / "imported")
    assert (result.n_frames, result.n_demos, result.frame_kind) == (4, 3, "depth")
    assert result.notes == []
    back = load_recording(tmp_path / "imported")
    assert_same_recording(rec, back)
    np.testing.assert_array_equal(back.points(1), rec.points(1))
    assert back.meta.object == rec.meta.object
    assert back.meta.extra["source"]["kind"] == "rosbag"
    # Without the artimodel description topic (a bag from a robot), the pose comes from
    # /tf_static (a quaternion: float64 rounding) and times start at each stream's first sample.
    plain = _strip_description(bag, tmp_path / ("plain.bag" if ros == 1 else "plain"), ros, storage)
    import_bag(plain, tmp_path / "plain_rec")
    other = load_recording(tmp_path / "plain_rec")
    np.testing.assert_allclose(other.meta.T_cam2world, rec.meta.T_cam2world, rtol=0, atol=1e-15)
    np.testing.assert_allclose(other.timestamps, rec.timestamps - 0.033, atol=1e-12)
    assert other.demos[0].t[0] == 0.0
    np.testing.assert_array_equal(other.depth_units(3), rec.depth_units(3))


def _strip_description(bag, out, ros, storage):
    """Copy a bag without the /artimodel/recording topic (rosbags' reader and writers)."""
    from rosbags.highlevel import AnyReader

    from artimodel.io.rosbag import RECORDING_META_TOPIC

    writer = Writer1(out) if ros == 1 else Writer2(
        out, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    )  # fmt: skip
    with AnyReader([bag]) as reader, writer:
        conns = {}
        for c in reader.connections:
            if c.topic == RECORDING_META_TOPIC:
                continue
            kw = {"md5sum": c.digest} if ros == 1 else {"rihs01": c.digest}
            conns[c.id] = writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, **kw)
        for c, t, raw in reader.messages():
            if c.id in conns:
                writer.write(conns[c.id], t, raw)
    return out


def test_bag_round_trip_of_cloud_recording(tmp_path):
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=3, clouds=True, seed=3))
    bag = export_bag(rec, tmp_path / "clouds.bag", ros_version=1)
    result = import_bag(bag, tmp_path / "imported")
    assert result.frame_kind == "cloud"
    back = load_recording(tmp_path / "imported")
    assert_same_recording(rec, back)


def test_depth_recording_exported_as_clouds_keeps_depth(tmp_path):
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=2, n_demos=0, seed=4))
    bag = export_bag(rec, tmp_path / "b", ros_version=2, as_clouds=True)
    import_bag(bag, tmp_path / "imported")
    back = load_recording(tmp_path / "imported")
    assert back.frame_kind == "cloud"
    for i in range(2):  # back-projected depth -> float32 cloud -> z: the same mm units
        np.testing.assert_array_equal(back.depth_units(i), rec.depth_units(i))
        np.testing.assert_allclose(back.points(i), rec.points(i), atol=1e-6)


def test_tum_scale_recording_round_trips_through_32fc1(tmp_path):
    from artimodel.types import Intrinsics

    intr = Intrinsics(width=16, height=12, fx=20.0, fy=20.0, cx=7.5, cy=5.5, depth_scale=5000.0)
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=2, n_demos=0, intrinsics=intr))
    bag = export_bag(rec, tmp_path / "tum.bag", ros_version=1)
    import_bag(bag, tmp_path / "imported", depth_scale=5000.0)
    assert_same_recording(rec, load_recording(tmp_path / "imported"))


# --- bags written by hand, as a robot would record them ------------------------------------------


def _header(T, ros, t_ns, frame):
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    if ros == 1:
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _writer(path, ros):
    if ros == 1:
        ts = get_typestore(Stores.ROS1_NOETIC)
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n",
                                       "tf2_msgs/msg/TFMessage"))  # fmt: skip
        return Writer1(path), ts, ts.serialize_ros1
    ts = get_typestore(Stores.ROS2_HUMBLE)
    return Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP), ts, ts.serialize_cdr


def _image(T, ros, t_ns, arr, enc, big=False):
    data = arr.astype(arr.dtype.newbyteorder(">" if big else "<")).tobytes()
    pad = 4  # rows padded: step > width * bytes
    step = arr.shape[1] * arr.itemsize + pad
    rows = [data[r * arr.shape[1] * arr.itemsize : (r + 1) * arr.shape[1] * arr.itemsize] + b"\0" * pad
            for r in range(arr.shape[0])]  # fmt: skip
    return T["sensor_msgs/msg/Image"](
        header=_header(T, ros, t_ns, "cam"), height=arr.shape[0], width=arr.shape[1],
        encoding=enc, is_bigendian=int(big), step=step,
        data=np.frombuffer(b"".join(rows), dtype=np.uint8),
    )  # fmt: skip


def _info(T, ros, t_ns, w=8, h=6):
    kw = {"D": np.zeros(5), "K": np.array([10.0, 0, 3.5, 0, 11.0, 2.5, 0, 0, 1]),
          "R": np.eye(3).ravel(), "P": np.zeros(12)}  # fmt: skip
    if ros == 2:
        kw = {k.lower(): v for k, v in kw.items()}
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                 do_rectify=False)  # fmt: skip
    return T["sensor_msgs/msg/CameraInfo"](header=_header(T, ros, t_ns, "cam"), height=h, width=w,
                                           distortion_model="plumb_bob", binning_x=0, binning_y=0,
                                           roi=roi, **kw)  # fmt: skip


def _tf(T, ros, t_ns, parent, child, xyz, quat):
    tr = T["geometry_msgs/msg/TransformStamped"](
        header=_header(T, ros, t_ns, parent), child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
        ),
    )  # fmt: skip
    return T["tf2_msgs/msg/TFMessage"](transforms=[tr])


@pytest.mark.parametrize("ros", [1, 2])
def test_robot_bag_32fc1_tf_and_async_pose(tmp_path, ros):
    """A bag as a lab records it: 32FC1 depth with padded rows, the camera and the hand in TF, the
    wrench at 1 kHz in the sensor frame, the pose at 500 Hz on other stamps."""
    path = tmp_path / ("robot.bag" if ros == 1 else "robot")
    writer, ts, ser = _writer(path, ros)
    T = ts.types
    rng = np.random.default_rng(7)
    t0 = 1_700_000_000_000_000_000
    depths = [rng.uniform(0.5, 2.0, (6, 8)).astype(np.float32) for _ in range(3)]
    depths[0][0, 0] = np.nan  # no return
    R_cam = Rotation.from_euler("xyz", [0.1, 0.2, 0.3])
    R_ft = Rotation.from_euler("z", 90, degrees=True)  # sensor frame turned about z
    with writer:
        c = {}

        def w(topic, msgtype, t_ns, msg):
            if topic not in c:
                c[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(c[topic], t_ns, ser(msg, msgtype))

        w("/tf_static", "tf2_msgs/msg/TFMessage", t0,
          _tf(T, ros, t0, "world", "cam", [1.0, 2.0, 3.0], R_cam.as_quat()))  # fmt: skip
        w("/tf_static", "tf2_msgs/msg/TFMessage", t0,
          _tf(T, ros, t0, "hand", "ft", [0, 0, 0.1], R_ft.as_quat()))  # fmt: skip
        for i, d in enumerate(depths):
            tn = t0 + i * 33_333_333
            w("/cam/info", "sensor_msgs/msg/CameraInfo", tn, _info(T, ros, tn))
            w("/cam/depth", "sensor_msgs/msg/Image", tn, _image(T, ros, tn, d, "32FC1", big=i == 1))
        # Hand moves along x at 0.1 m/s (TF world -> hand at 500 Hz), two bursts 1 s apart.
        for burst in range(2):
            tb = t0 + burst * 2_000_000_000
            for k in range(0, 201, 2):
                tn = tb + k * 1_000_000
                x = 0.1 * k / 1000.0 + burst
                w("/tf", "tf2_msgs/msg/TFMessage", tn,
                  _tf(T, ros, tn, "world", "hand", [x, 0.0, 0.5], [0, 0, 0, 1]))  # fmt: skip
            for k in range(1, 200):
                tn = tb + k * 1_000_000
                wr = T["geometry_msgs/msg/WrenchStamped"](
                    header=_header(T, ros, tn, "ft"),
                    wrench=T["geometry_msgs/msg/Wrench"](
                        force=T["geometry_msgs/msg/Vector3"](x=1.0, y=0.0, z=float(k)),
                        torque=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                )  # fmt: skip
                w("/ft/wrench", "geometry_msgs/msg/WrenchStamped", tn, wr)
    result = import_bag(path, tmp_path / "rec", use_tf=True)
    assert result.topics["depth"] == "/cam/depth" and result.topics["camera_info"] == "/cam/info"
    rec = load_recording(tmp_path / "rec")
    assert (rec.intrinsics.fx, rec.intrinsics.fy, rec.intrinsics.cx, rec.intrinsics.cy) == (
        10.0, 11.0, 3.5, 2.5)  # fmt: skip
    expect_units = [np.round(np.nan_to_num(d.astype(np.float64)) * 1000).astype(np.uint16)
                    for d in depths]  # fmt: skip
    for i in range(3):
        np.testing.assert_array_equal(rec.depth_units(i), expect_units[i])
    np.testing.assert_allclose(rec.timestamps, [0.0, 0.033333333, 0.066666666], atol=1e-12)
    np.testing.assert_allclose(rec.meta.T_cam2world[:3, :3], R_cam.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rec.meta.T_cam2world[:3, 3], [1, 2, 3], atol=1e-12)
    assert len(rec.demos) == 2
    for burst, demo in enumerate(rec.demos):
        assert demo.n_samples == 199
        np.testing.assert_allclose(demo.t, np.arange(199) / 1000.0, atol=1e-12)
        k = np.arange(1, 200)
        # Hand position interpolated between the 500 Hz TF samples; ft sits 0.1 m above it.
        np.testing.assert_allclose(demo.position[:, 0], 0.1 * k / 1000.0 + burst, atol=1e-12)
        np.testing.assert_allclose(demo.position[:, 2], 0.6, atol=1e-12)
        # The force (1, 0, k) in the sensor frame is (0, 1, k) in the world.
        np.testing.assert_allclose(demo.force, np.column_stack([0 * k, 0 * k + 1, k]), atol=1e-9)


def test_pose_topic_is_interpolated_to_wrench_stamps(tmp_path):
    path = tmp_path / "pose.bag"
    writer, ts, ser = _writer(path, 1)
    T = ts.types
    t0 = 5 * 10**9
    with writer:
        ci = writer.add_connection("/info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        cd = writer.add_connection("/depth", "sensor_msgs/msg/Image", typestore=ts)
        cw = writer.add_connection("/wrench", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        cp = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        writer.write(ci, t0, ser(_info(T, 1, t0), "sensor_msgs/msg/CameraInfo"))
        img = _image(T, 1, t0, np.full((6, 8), 1234, np.uint16), "16UC1")
        writer.write(cd, t0, ser(img, "sensor_msgs/msg/Image"))
        for k in range(0, 101, 10):  # pose at 100 Hz: y = k mm
            tn = t0 + k * 10**6
            ps = T["geometry_msgs/msg/PoseStamped"](
                header=_header(T, 1, tn, "world"),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.0, y=k / 1000.0, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            )  # fmt: skip
            writer.write(cp, tn, ser(ps, "geometry_msgs/msg/PoseStamped"))
        for k in range(-5, 106):  # wrench at 1 kHz, starting before and ending after the poses
            tn = t0 + k * 10**6
            wr = T["geometry_msgs/msg/WrenchStamped"](
                header=_header(T, 1, tn, "world"),
                wrench=T["geometry_msgs/msg/Wrench"](
                    force=T["geometry_msgs/msg/Vector3"](x=float(k), y=0.0, z=0.0),
                    torque=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
            )  # fmt: skip
            writer.write(cw, tn, ser(wr, "geometry_msgs/msg/WrenchStamped"))
    result = import_bag(path, tmp_path / "rec")
    assert any("10 wrench sample(s) outside the pose stream dropped" in n for n in result.notes)
    rec = load_recording(tmp_path / "rec")
    np.testing.assert_array_equal(rec.depth_units(0), np.full((6, 8), 1234))
    (demo,) = rec.demos
    np.testing.assert_array_equal(demo.force[:, 0], np.arange(0, 101))
    np.testing.assert_allclose(demo.position[:, 1], np.arange(0, 101) / 1000.0, atol=1e-15)
    assert demo.position[50, 1] == 0.05  # exact at a pose stamp


# --- errors ------------------------------------------------------------------------------------


def test_named_topic_missing_lists_the_topics(tmp_path):
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=1, n_demos=1))
    bag = export_bag(rec, tmp_path / "b.bag", ros_version=1)
    with pytest.raises(InputError, match=r"depth topic '/kinect/depth'.*not there.*"
                       r"/camera/depth/image_raw \(sensor_msgs/msg/Image, 1 msgs\)"):  # fmt: skip
        import_bag(bag, tmp_path / "out", depth_topic="/kinect/depth")
    with pytest.raises(InputError, match=r"wrench topic '/ee_pose' to carry .*WrenchStamped"):
        import_bag(bag, tmp_path / "out", wrench_topic="/ee_pose")
    assert not (tmp_path / "out").exists()


def test_bag_without_depth_names_what_it_holds(tmp_path):
    path = tmp_path / "nodepth.bag"
    writer, ts, ser = _writer(path, 1)
    with writer:
        c = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        writer.write(c, 1, ser(ts.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    with pytest.raises(InputError, match=r"Expected a depth topic .* found none.*/chatter"):
        import_bag(path, tmp_path / "out")


def test_image_size_must_match_camera_info(tmp_path):
    path = tmp_path / "size.bag"
    writer, ts, ser = _writer(path, 1)
    T = ts.types
    with writer:
        ci = writer.add_connection("/info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        cd = writer.add_connection("/depth", "sensor_msgs/msg/Image", typestore=ts)
        writer.write(ci, 10, ser(_info(T, 1, 10, w=8, h=6), "sensor_msgs/msg/CameraInfo"))
        img = _image(T, 1, 10, np.ones((5, 8), np.uint16), "16UC1")
        writer.write(cd, 10, ser(img, "sensor_msgs/msg/Image"))
    with pytest.raises(InputError, match=r"Expected 6 x 8 px depth images .* got 5 x 8"):
        import_bag(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_colour_image_is_refused(tmp_path):
    path = tmp_path / "rgb.bag"
    writer, ts, ser = _writer(path, 1)
    T = ts.types
    with writer:
        ci = writer.add_connection("/info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        cd = writer.add_connection("/depth", "sensor_msgs/msg/Image", typestore=ts)
        writer.write(ci, 10, ser(_info(T, 1, 10), "sensor_msgs/msg/CameraInfo"))
        img = _image(T, 1, 10, np.ones((6, 8), np.uint8), "mono8")
        writer.write(cd, 10, ser(img, "sensor_msgs/msg/Image"))
    with pytest.raises(InputError, match=r"encoding 16UC1 .* or 32FC1 .* got 'mono8'"):
        import_bag(path, tmp_path / "out")


@pytest.mark.parametrize("content", [b"", b"#ROSBAG V2.0\n" + b"\x00" * 40, b"not a bag at all"])
def test_damaged_or_foreign_bag_files(tmp_path, content):
    path = tmp_path / "broken.bag"
    path.write_bytes(content)
    with pytest.raises(InputError, match=r"broken\.bag"):
        import_bag(path, tmp_path / "out")


def test_truncated_bag(tmp_path):
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=3, n_demos=1))
    bag = export_bag(rec, tmp_path / "b.bag", ros_version=1)
    data = bag.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"cut\.bag"):
        import_bag(cut, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_tf_lookup_chains_and_inverts():
    class Msg:  # minimal TFMessage stand-in
        def __init__(self, trs):
            self.transforms = trs

    def tr(parent, child, xyz, q, t=0):
        from types import SimpleNamespace as N

        return N(header=N(frame_id=parent, stamp=N(sec=t, nanosec=0)), child_frame_id=child,
                 transform=N(translation=N(x=xyz[0], y=xyz[1], z=xyz[2]),
                             rotation=N(x=q[0], y=q[1], z=q[2], w=q[3])))  # fmt: skip

    r1, r2 = Rotation.from_euler("z", 90, degrees=True), Rotation.from_euler("x", 30, degrees=True)
    buf = TfBuffer()
    buf.add(Msg([tr("world", "a", [1, 0, 0], r1.as_quat()), tr("world", "b", [0, 2, 0], r2.as_quat())]),
            static=True)  # fmt: skip
    T_a2b = buf.lookup("b", "a", [0])[0]
    Ta, Tb = np.eye(4), np.eye(4)
    Ta[:3, :3], Ta[:3, 3] = r1.as_matrix(), [1, 0, 0]
    Tb[:3, :3], Tb[:3, 3] = r2.as_matrix(), [0, 2, 0]
    np.testing.assert_allclose(T_a2b, np.linalg.inv(Tb) @ Ta, atol=1e-12)
    with pytest.raises(InputError, match=r"TF path from frame 'c' to 'world'"):
        buf.lookup("world", "c", [0])


# --- command line ------------------------------------------------------------------------------


def test_cli_import_bag_and_list_topics(tmp_path, capsys):
    import json

    rec = load_recording(make_recording(tmp_path / "rec", n_frames=2, n_demos=1))
    bag = export_bag(rec, tmp_path / "b", ros_version=2, storage="mcap")
    assert main(["import-bag", str(bag), "--list-topics", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert {
        "name": "/camera/depth/image_raw",
        "msgtype": "sensor_msgs/msg/Image",
        "count": 2,
    } in listed
    code = main(["import-bag", str(bag), "--out", str(tmp_path / "imp"), "--json", "--quiet",
                 "--depth-topic", "/camera/depth/image_raw", "--wrench-topic", "/ft_sensor/wrench",
                 "--pose-topic", "/ee_pose"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["n_frames"] == 2 and out["n_demos"] == 1
    assert_same_recording(rec, load_recording(tmp_path / "imp"))


def test_cli_import_bag_missing_topic_exit_2(tmp_path, capsys):
    rec = load_recording(make_recording(tmp_path / "rec", n_frames=1, n_demos=0))
    bag = export_bag(rec, tmp_path / "b.bag", ros_version=1)
    code = main(["import-bag", str(bag), "--out", str(tmp_path / "o"), "--pose-topic", "/nope"])
    err = capsys.readouterr().err
    assert code == 2
    assert "Traceback" not in err
    assert "pose topic '/nope'" in err and "/camera/depth/image_raw" in err


def test_import_does_not_load_rosbags_at_import_time():
    import subprocess
    import sys

    code = "import sys, artimodel, artimodel.io; print('rosbags' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_wrench_without_positions(tmp_path):
    path = tmp_path / "wrench_only.bag"
    writer, ts, ser = _writer(path, 1)
    T = ts.types
    with writer:
        ci = writer.add_connection("/info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        cd = writer.add_connection("/depth", "sensor_msgs/msg/Image", typestore=ts)
        cw = writer.add_connection("/wrench", "geometry_msgs/msg/WrenchStamped", typestore=ts)
        writer.write(ci, 10, ser(_info(T, 1, 10), "sensor_msgs/msg/CameraInfo"))
        img = _image(T, 1, 10, np.full((6, 8), 7, np.uint16), "16UC1")
        writer.write(cd, 10, ser(img, "sensor_msgs/msg/Image"))
        vec = T["geometry_msgs/msg/Vector3"]
        for k in range(5):
            wr = T["geometry_msgs/msg/WrenchStamped"](
                header=_header(T, 1, 10 + k, "world"),
                wrench=T["geometry_msgs/msg/Wrench"](force=vec(x=1.0, y=0.0, z=0.0),
                                                     torque=vec(x=0.0, y=0.0, z=0.0)),
            )  # fmt: skip
            writer.write(cw, 10 + k, ser(wr, "geometry_msgs/msg/WrenchStamped"))
    result = import_bag(path, tmp_path / "rec")
    assert result.n_frames == 1 and result.n_demos == 0
    assert any("demonstrations skipped: /wrench has forces" in n for n in result.notes)
    with pytest.raises(InputError, match=r"PoseStamped topic \(--pose-topic\) or --tf .* /wrench"):
        import_bag(path, tmp_path / "rec2", wrench_topic="/wrench")
    with pytest.raises(InputError, match=r"Expected /tf or /tf_static topics for --tf"):
        import_bag(path, tmp_path / "rec2", use_tf=True)
