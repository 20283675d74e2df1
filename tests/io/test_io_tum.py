"""Depth folders (TUM RGB-D layout and plain PNGs) to recordings: library and `artimodel import-depth`."""
# ruff: noqa: E501 - tables of cases read better one per line

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

import artimodel.cli.main as cli_main
from artimodel.errors import InputError
from artimodel.io import load_recording, write_depth_png
from artimodel.io.tum import import_depth_folder
from artimodel.types import Intrinsics

TUM_INTR = dict(fx=525.0, fy=525.0, cx=15.5, cy=11.5)
STAMPS = [1305031102.160407, 1305031102.194330, 1305031102.226738]


@pytest.fixture(autouse=True)
def _import_depth_registered(monkeypatch):
    """cli/main.py lists the commands of DESIGN.md; import-depth joins them at integration."""
    if "import-depth" not in cli_main.COMMANDS:
        monkeypatch.setattr(cli_main, "COMMANDS", [*cli_main.COMMANDS, "import-depth"])


def make_tum(folder, shape=(24, 32), seed=0):
    rng = np.random.default_rng(seed)
    (folder / "depth").mkdir(parents=True)
    lines = ["# depth maps", "# file: 'rgbd_dataset_freiburg1_xyz.bag'", "# timestamp filename"]
    frames = []
    for t in STAMPS:
        units = rng.integers(0, 40000, size=shape).astype(np.uint16)
        units[rng.random(shape) < 0.2] = 0
        write_depth_png(folder / "depth" / f"{t:.6f}.png", units)
        lines.append(f"{t:.6f} depth/{t:.6f}.png")
        frames.append(units)
    (folder / "depth.txt").write_text("\n".join(lines) + "\n")
    return frames


def run_cli(args, capsys):
    code = cli_main.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_tum_folder_becomes_recording(tmp_path):
    frames = make_tum(tmp_path / "tum")
    intr = Intrinsics(width=32, height=24, depth_scale=5000.0, **TUM_INTR)
    result = import_depth_folder(tmp_path / "tum", tmp_path / "rec", intr)
    assert (result.n_frames, result.layout) == (3, "tum")
    rec = load_recording(tmp_path / "rec")
    assert rec.intrinsics == intr
    for i, units in enumerate(frames):
        np.testing.assert_array_equal(rec.depth_units(i), units)
        np.testing.assert_array_equal(rec.depth(i), units / 5000.0)
    np.testing.assert_allclose(rec.timestamps, np.array(STAMPS) - STAMPS[0], atol=1e-9)
    assert rec.meta.extra["source"]["first_timestamp"] == STAMPS[0]
    assert rec.meta.frame_rate == pytest.approx(30.3, abs=0.5)


def test_cli_import_depth_tum_and_plain(tmp_path, capsys):
    frames = make_tum(tmp_path / "tum")
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    args = ["import-depth", str(tmp_path / "tum"), "--out", str(tmp_path / "rec"), "--json",
            "--quiet", "--fx", "525", "--fy", "525", "--cx", "15.5", "--cy", "11.5",
            "--T-cam2world", json.dumps(T.tolist())]  # fmt: skip
    code, out, err = run_cli(args, capsys)
    assert code == 0, err
    assert json.loads(out)["n_frames"] == 3
    rec = load_recording(tmp_path / "rec")
    assert (rec.intrinsics.width, rec.intrinsics.height, rec.intrinsics.depth_scale) == (
        32,
        24,
        5000,
    )
    np.testing.assert_array_equal(rec.meta.T_cam2world, T)
    # A plain folder of PNGs with non-numeric names: name order, --frame-rate times, scale 1000.
    plain = tmp_path / "plain"
    plain.mkdir()
    for i, units in enumerate(frames):
        write_depth_png(plain / f"frame_{i:03d}.png", units)
    code, out, err = run_cli(["import-depth", str(plain), "--out", str(tmp_path / "rec2"),
                              "--fx", "500", "--fy", "500", "--cx", "16", "--cy", "12",
                              "--width", "32", "--height", "24", "--depth-scale", "1000",
                              "--frame-rate", "10"], capsys)  # fmt: skip
    assert code == 0, err
    assert "3 depth frame(s) over 0.200 s" in out
    rec2 = load_recording(tmp_path / "rec2")
    np.testing.assert_array_equal(rec2.timestamps, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(rec2.depth_units(2), frames[2])
    assert rec2.intrinsics.depth_scale == 1000.0


def _tum_args(tmp_path, *extra):
    return ["import-depth", str(tmp_path / "tum"), "--out", str(tmp_path / "rec"), "--fx", "525",
            "--fy", "525", "--cx", "15.5", "--cy", "11.5", "--width", "32", "--height", "24",
            *extra]  # fmt: skip


def _second_png(tmp_path):
    return tmp_path / "tum" / "depth" / f"{STAMPS[1]:.6f}.png"


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[:80]), r"Cannot read depth PNG .*194330\.png.*truncated or not a PNG"),
        (lambda p: p.write_bytes(b""), r"194330\.png.*truncated or not a PNG"),
        (lambda p: p.write_bytes(b"P5\n32 24\n255\n" + bytes(768)), r"Expected .*194330\.png to be a PNG depth image, got PPM"),
        (lambda p: p.write_bytes(b"hello, not an image"), r"194330\.png.*truncated or not a PNG"),
        (lambda p: Image.new("L", (32, 24), 7).save(p, format="PNG"),
         r"Expected a 16-bit greyscale depth PNG in .*194330\.png, got mode 'L' \(an 8-bit"),
        (lambda p: write_depth_png(p, np.zeros((48, 64), np.uint16)),
         r"Expected 24 x 32 px depth images .* got 48 x 64 in .*194330\.png"),
        (lambda p: p.unlink(), r"Expected the 3 depth images listed in .*depth\.txt, 1 are missing"),
    ],
)  # fmt: skip
def test_cli_bad_depth_images_exit_2_and_write_nothing(tmp_path, capsys, damage, message):
    make_tum(tmp_path / "tum")
    damage(_second_png(tmp_path))
    code, out, err = run_cli(_tum_args(tmp_path), capsys)
    assert code == 2
    assert "Traceback" not in err and out == ""
    assert err.startswith("artimodel import-depth: error: ")
    assert __import__("re").search(message, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tum"]  # nothing half-written


@pytest.mark.parametrize(
    ("extra", "depth_txt", "message"),
    [
        (["--T-cam2world", "1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,nan"], None, r"T-cam2world with finite|NaN/Inf"),
        (["--T-cam2world", "1 2 3"], None, r"16 numbers \(4x4\), got 3"),
        (["--T-cam2world", "2,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1"], None, r"rotation in its upper-left"),
        (["--fx", "nan"], None, r"Bad intrinsics on the command line: Expected camera fx to be a positive number, got nan"),
        (["--fy", "inf"], None, r"camera fy to be a positive number, got inf"),
        (["--depth-scale", "-5"], None, r"camera depth_scale to be a positive number, got -5"),
        ([], "1305031102.1 depth/a.png\nnan depth/b.png\n", r"finite timestamp on line 2 of .*depth\.txt"),
        ([], "1305031102.1\n", r"Expected 'timestamp filename' on line 1 of .*depth\.txt"),
        ([], "", r"at least one 'timestamp filename' line in .*depth\.txt"),
        ([], "# only comments\n", r"at least one"),
    ],
)  # fmt: skip
def test_cli_bad_numbers_and_depth_txt(tmp_path, capsys, extra, depth_txt, message):
    make_tum(tmp_path / "tum")
    if depth_txt is not None:
        (tmp_path / "tum" / "depth.txt").write_text(depth_txt)
    code, _, err = run_cli(_tum_args(tmp_path, *extra), capsys)
    assert code == 2, err
    assert "Traceback" not in err
    assert __import__("re").search(message, err), err
    assert not (tmp_path / "rec").exists()


def test_empty_and_missing_folders(tmp_path):
    intr = Intrinsics(width=4, height=3, fx=1.0, fy=1.0, cx=1.0, cy=1.0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"Expected depth PNGs .* in .*empty, found none"):
        import_depth_folder(tmp_path / "empty", tmp_path / "rec", intr)
    with pytest.raises(InputError, match=r"folder of depth PNGs at .*missing; it does not exist"):
        import_depth_folder(tmp_path / "missing", tmp_path / "rec", intr)


def test_debug_shows_the_traceback(tmp_path, capsys):
    make_tum(tmp_path / "tum")
    _second_png(tmp_path).write_bytes(b"")
    code, _, err = run_cli(_tum_args(tmp_path, "--debug"), capsys)
    assert code == 2 and "Traceback" in err


def test_folder_of_pcl_clouds_becomes_cloud_recording(tmp_path, capsys):
    from artimodel.io import write_pcd, write_ply

    rng = np.random.default_rng(4)
    folder = tmp_path / "clouds"
    folder.mkdir()
    organised = rng.normal(size=(6 * 8, 3)) + [0, 0, 2]
    organised[::4] = np.nan
    free = rng.normal(size=(30, 3)) + [0, 0, 2]
    write_pcd(folder / "1.000.pcd", organised, width=8, height=6, data="binary_compressed")
    write_ply(folder / "1.500.ply", free)
    code, out, err = run_cli(["import-depth", str(folder), "--out", str(tmp_path / "rec"),
                              "--fx", "10", "--fy", "10", "--cx", "3.5", "--cy", "2.5",
                              "--width", "8", "--height", "6"], capsys)  # fmt: skip
    assert code == 0, err
    rec = load_recording(tmp_path / "rec")
    assert rec.frame_kind == "cloud" and rec.n_frames == 2
    np.testing.assert_array_equal(rec.timestamps, [0.0, 0.5])
    np.testing.assert_array_equal(rec.cloud(0), organised.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(rec.points(1), free.astype(np.float32).astype(np.float64))
    z = organised[:, 2].astype(np.float32).astype(np.float64).reshape(6, 8)
    np.testing.assert_array_equal(rec.depth(0), np.where(np.isfinite(z) & (z > 0), z, 0.0))
    code, out, err = run_cli(["import-depth", str(folder), "--out", str(tmp_path / "r2"),
                              "--fx", "10", "--fy", "10", "--cx", "3.5", "--cy", "2.5"], capsys)  # fmt: skip
    assert code == 2 and "Expected --width and --height for a folder of point clouds" in err
