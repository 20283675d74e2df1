"""`artimodel skeleton` on a synthetic frame written as depth PNG + meta.json; and the plots."""

from __future__ import annotations

import json

import numpy as np
import pytest

from artimodel.cli.main import main
from artimodel.io import RecordingMeta, atomic_write_json, depth_to_units, write_depth_png
from artimodel.vision import extract_skeleton
from artimodel.vision import synthetic as sy

CAM = sy.look_at([0.3, -1.4, 1.3], [0.0, 0.0, 0.5])


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    d = tmp_path_factory.mktemp("frame")
    intr = sy.kinect_intrinsics()
    shape = sy.l_shape(elbow=(0.0, 0.0, 0.6))
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    _, depth = sy.synthetic_cloud(shape, CAM, intr, np.random.default_rng(2), background=bg)
    png = d / "000000.png"
    write_depth_png(png, depth_to_units(depth))
    meta = RecordingMeta(object="l_shape", intrinsics=intr, T_cam2world=CAM)
    atomic_write_json(d / "meta.json", meta.to_dict())
    bad = RecordingMeta(
        object="x", intrinsics=sy.Intrinsics(320, 240, 262.5, 262.5, 160, 120), T_cam2world=CAM
    )
    atomic_write_json(d / "bad_meta.json", bad.to_dict())
    write_depth_png(d / "empty.png", np.zeros((480, 640), np.uint16))
    return d, shape


def test_cli_skeleton_json_out_and_plot(frame, capsys):
    d, shape = frame
    code = main(
        [
            "skeleton",
            str(d / "000000.png"),
            "--meta",
            str(d / "meta.json"),
            "--json",
            "--quiet",
            "--out",
            str(d / "sk.json"),
            "--plot",
            str(d / "fig.png"),
        ]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["summary"]["n_lines"] == 2 and data["summary"]["n_links"] == 1
    link = np.array(data["nodes"])[[k == "link" for k in data["node_kinds"]]]
    assert np.linalg.norm(link[0] - shape.links[0]) <= 0.015
    assert json.loads((d / "sk.json").read_text())["node_kinds"] == data["node_kinds"]
    png = (d / "fig.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.parametrize(
    "png,meta,message",
    [
        ("000000.png", "bad_meta.json", "Expected a depth image of 240 x 320"),
        ("empty.png", "meta.json", "no valid depth"),
    ],
)
def test_cli_bad_input_exit_code_2(frame, capsys, png, meta, message):
    d, _ = frame
    code = main(["skeleton", str(d / png), "--meta", str(d / meta), "--quiet"])
    assert code == 2
    assert message in capsys.readouterr().err


def test_cli_bad_robot_state(frame, capsys):
    d, _ = frame
    meta = json.loads((d / "meta.json").read_text())
    meta["robot"] = {"urdf": "kuka_iiwa/model.urdf"}
    (d / "robot_meta.json").write_text(json.dumps(meta))
    code = main(
        [
            "skeleton",
            str(d / "000000.png"),
            "--meta",
            str(d / "robot_meta.json"),
            "--robot-state",
            "0.1,x",
            "--quiet",
        ]
    )
    assert code == 2 and "comma-separated numbers" in capsys.readouterr().err
    code = main(
        [
            "skeleton",
            str(d / "000000.png"),
            "--meta",
            str(d / "robot_meta.json"),
            "--robot-state",
            "0.1,0.2",
            "--quiet",
        ]
    )
    assert code == 2 and "7 joint positions" in capsys.readouterr().err


def test_plot_panels_returns_a_figure():
    pts, _ = sy.synthetic_cloud(sy.t_shape(), CAM, rng=np.random.default_rng(0))
    from artimodel.plots import plot_skeleton_panels

    fig = plot_skeleton_panels(extract_skeleton(pts), title="T")
    assert len(fig.axes) == 5
    assert [a.get_title() for a in fig.axes][0] == "(a) object cloud"
