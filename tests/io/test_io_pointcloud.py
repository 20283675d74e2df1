"""PCD / PLY reading and writing (artimodel.io.pointcloud)."""
# ruff: noqa: E501 - tables of cases read better one per line

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from artimodel.errors import InputError
from artimodel.io.pointcloud import (
    lzf_compress,
    lzf_decompress,
    read_pcd,
    read_ply,
    read_point_cloud,
    write_pcd,
    write_ply,
    write_point_cloud,
)

PCD_KINDS = ["ascii", "binary", "binary_compressed"]


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.normal(scale=2.0, size=(n, 3))
    pts[::9] = np.nan  # organised-cloud holes
    pts[50:120, 2] = 1.25  # a constant run (compressible)
    fields = {
        "intensity": rng.random(n).astype(np.float32),
        "label": rng.integers(0, 60000, n).astype(np.uint16),
        "ring": rng.integers(-100, 100, n).astype(np.int8),
        "normal": rng.normal(size=(n, 3)),  # float64, COUNT 3
        "stamp": rng.integers(0, 2**63, n, dtype=np.int64),
    }
    return pts, fields


@pytest.mark.parametrize("kind", PCD_KINDS)
def test_pcd_round_trip_is_exact_to_float32(tmp_path, kind):
    pts, fields = _cloud()
    path = write_pcd(tmp_path / f"c_{kind}.pcd", pts, fields=fields, data=kind)
    cloud = read_pcd(path)
    np.testing.assert_array_equal(cloud.points, pts.astype(np.float32).astype(np.float64))
    for name, values in fields.items():
        assert cloud.fields[name].dtype == values.dtype, name
        np.testing.assert_array_equal(cloud.fields[name], values)
    assert (cloud.width, cloud.height) == (500, 1)


@pytest.mark.parametrize("kind", PCD_KINDS)
def test_pcd_float64_and_organised(tmp_path, kind):
    pts, _ = _cloud(n=12 * 10, seed=1)
    vp = [0.1, 0.2, 0.3, 1.0, 0.0, 0.0, 0.0]
    write_pcd(
        tmp_path / "o.pcd", pts, data=kind, width=12, height=10, dtype=np.float64, viewpoint=vp
    )
    cloud = read_pcd(tmp_path / "o.pcd")
    np.testing.assert_array_equal(cloud.points, pts)
    assert cloud.is_organized and (cloud.width, cloud.height) == (12, 10)
    np.testing.assert_array_equal(cloud.viewpoint, vp)
    assert len(cloud.valid_points()) == np.all(np.isfinite(pts), axis=1).sum()


def test_binary_compressed_is_smaller_for_structured_clouds(tmp_path):
    pts = np.full((20000, 3), np.nan)
    pts[:1000] = np.random.default_rng(2).normal(size=(1000, 3))
    write_pcd(tmp_path / "b.pcd", pts, data="binary")
    write_pcd(tmp_path / "c.pcd", pts, data="binary_compressed")
    assert (tmp_path / "c.pcd").stat().st_size < 0.2 * (tmp_path / "b.pcd").stat().st_size
    np.testing.assert_array_equal(
        read_pcd(tmp_path / "c.pcd").points, read_pcd(tmp_path / "b.pcd").points
    )


PCL_ASCII = b"""# .PCD v.7 - Point Cloud Data file format
VERSION .7
FIELDS x y z rgb
SIZE 4 4 4 4
TYPE F F F F
COUNT 1 1 1 1
WIDTH 3
HEIGHT 1
VIEWPOINT 0 0 0 1 0 0 0
POINTS 3
DATA ascii
0.93773 0.33763 0 4.2108e+06
0.90805 0.35641 0 4.2108e+06
0.81915 0.32 0 4.2108e+06
"""


def test_reads_the_pcl_tutorial_file(tmp_path):
    (tmp_path / "pcl.pcd").write_bytes(PCL_ASCII)
    cloud = read_point_cloud(tmp_path / "pcl.pcd")
    expect = np.array([[0.93773, 0.33763, 0], [0.90805, 0.35641, 0], [0.81915, 0.32, 0]])
    np.testing.assert_array_equal(cloud.points, expect.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(cloud.fields["rgb"], np.float32(4.2108e06))


def test_lzf_known_stream_with_back_references():
    # literal "abc", back reference (distance 3, length 9, extended length), then distance-1
    # run of 3 copies of 'c', then literal "Z".
    stream = bytes([2]) + b"abc" + bytes([0xE0, 0, 2]) + bytes([0x20, 0]) + bytes([0]) + b"Z"
    assert lzf_decompress(stream, 16) == b"abc" * 4 + b"ccc" + b"Z"
    with pytest.raises(InputError, match="decompressed to 16 bytes, expected 17"):
        lzf_decompress(stream, 17)
    with pytest.raises(InputError, match="points outside"):
        lzf_decompress(bytes([0x20, 5]), 3)
    with pytest.raises(InputError, match="literal run goes past the end"):
        lzf_decompress(bytes([5, 1]), 6)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=2000), st.integers(min_value=0, max_value=600), st.integers(0, 255))
def test_lzf_round_trip(data, run, byte):
    raw = data[: len(data) // 2] + bytes([byte]) * run + data[len(data) // 2 :]
    assert lzf_decompress(lzf_compress(raw), len(raw)) == raw


@settings(max_examples=40, deadline=None)
@given(
    hnp.arrays(np.float32, hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=40).map(
        lambda s: (s[0], 3)), elements=st.floats(width=32, allow_nan=True, allow_infinity=True)),
    st.sampled_from(PCD_KINDS + ["ply-binary", "ply-ascii"]),
)  # fmt: skip
def test_property_round_trip_exact_to_float32(tmp_path_factory, pts, kind):
    tmp = tmp_path_factory.mktemp("rt")
    if kind.startswith("ply"):
        write_ply(tmp / "p.ply", pts, binary=kind == "ply-binary")
        back = read_ply(tmp / "p.ply").points
    else:
        write_pcd(tmp / "p.pcd", pts, data=kind)
        back = read_pcd(tmp / "p.pcd").points
    np.testing.assert_array_equal(back, pts.astype(np.float64))


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip(tmp_path, binary):
    pts, fields = _cloud(seed=3)
    scalars = {k: v for k, v in fields.items() if v.ndim == 1 and v.dtype != np.int64}
    write_point_cloud(tmp_path / "c.ply", pts, fields=scalars, binary=binary)
    cloud = read_point_cloud(tmp_path / "c.ply")
    np.testing.assert_array_equal(cloud.points, pts.astype(np.float32).astype(np.float64))
    for name, values in scalars.items():
        np.testing.assert_array_equal(cloud.fields[name], values)


def test_ply_big_endian_with_faces_after_vertices(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=">f4")
    head = (b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nproperty float z\nelement face 1\n"
            b"property list uchar int vertex_indices\nend_header\n")  # fmt: skip
    face = struct.pack(">Biii", 3, 0, 1, 2)
    (tmp_path / "m.ply").write_bytes(head + pts.tobytes() + face)
    np.testing.assert_array_equal(read_ply(tmp_path / "m.ply").points, pts.astype(np.float64))


def test_ply_ascii_with_comments_and_double(tmp_path):
    text = (b"ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 2\nproperty double x\n"
            b"property double y\nproperty double z\nproperty uchar red\nend_header\n"
            b"0.1 0.2 0.3 255\n-1e-300 5 6 0\n")  # fmt: skip
    (tmp_path / "a.ply").write_bytes(text)
    cloud = read_ply(tmp_path / "a.ply")
    np.testing.assert_array_equal(cloud.points, [[0.1, 0.2, 0.3], [-1e-300, 5, 6]])
    np.testing.assert_array_equal(cloud.fields["red"], np.array([255, 0], np.uint8))


# --- malformed files ---------------------------------------------------------------------------


def _valid_pcd(tmp_path, kind="binary"):
    return write_pcd(tmp_path / "v.pcd", np.ones((10, 3)), data=kind).read_bytes()


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda b: b"", r"got an empty file"),
        (lambda b: b[: b.index(b"DATA")], r"header ending in a 'DATA' line.*truncated"),
        (lambda b: b[:-7], r"Expected 120 bytes of binary point data .* got 113; the file is truncated"),
        (lambda b: b.replace(b"FIELDS x y z", b"FIELDS a b c"), r"Expected fields x, y, z .*missing"),
        (lambda b: b.replace(b"TYPE F F F", b"TYPE F F Q"), r"got Q4 for field 'z'"),
        (lambda b: b.replace(b"POINTS 10", b"POINTS 11"), r"WIDTH x HEIGHT = POINTS"),
        (lambda b: b.replace(b"WIDTH 10", b"WIDTH ten"), r"integer WIDTH .*'ten'"),
        (lambda b: b.replace(b"DATA binary", b"DATA zip"), r"got 'zip'"),
        (lambda b: b"\x89PNG\r\n\x1a\n" + b"\0" * 100, r"ASCII PCD header.*not a PCD file"),
    ],
)  # fmt: skip
def test_malformed_pcd_names_file_expected_and_found(tmp_path, mutate, message):
    bad = tmp_path / "bad.pcd"
    bad.write_bytes(mutate(_valid_pcd(tmp_path)))
    with pytest.raises(InputError, match=message) as info:
        read_pcd(bad)
    assert "bad.pcd" in str(info.value)


def test_compressed_pcd_with_lying_sizes(tmp_path):
    data = _valid_pcd(tmp_path, "binary_compressed")
    body = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    comp, raw = struct.unpack("<II", data[body : body + 8])
    for c, r, msg in [(comp, 10**9, "uncompressed bytes"), (comp + 50, raw, "truncated"),
                      (comp - 3, raw, r"Cannot decompress .*bad\.pcd: corrupt LZF")]:  # fmt: skip
        (tmp_path / "bad.pcd").write_bytes(
            data[:body] + struct.pack("<II", c, r) + data[body + 8 :]
        )
        with pytest.raises(InputError, match=msg):
            read_pcd(tmp_path / "bad.pcd")
    # A decompression bomb: 12 kB claimed from 1 byte is refused before allocating.
    head = data[:body].replace(b"WIDTH 10", b"WIDTH 1000").replace(b"POINTS 10", b"POINTS 1000")
    (tmp_path / "bomb.pcd").write_bytes(head + struct.pack("<II", 1, 12000) + b"\x00")
    with pytest.raises(InputError, match=r"at most 164 bytes from 1 LZF bytes .* corrupt"):
        read_pcd(tmp_path / "bomb.pcd")


def test_ascii_pcd_errors(tmp_path):
    good = write_pcd(
        tmp_path / "a.pcd", np.ones((3, 3)), fields={"l": np.ones(3, np.uint8)}, data="ascii"
    )
    head, body = good.read_bytes().split(b"DATA ascii\n")
    head += b"DATA ascii\n"
    assert body == b"1.0 1.0 1.0 1\n" * 3
    cases = [
        (head + b"1 1 1 1\n" * 2, r"Expected 3 data lines .* got 2"),
        (head + body + b"1 1 1\n", r"Expected 3 data lines"),
        (head + b"1 1 1 1\n1 1 1\n1 1 1 1\n", r"Expected 4 values on every point line"),
        (head + b"1 1 x 1\n" + b"1 1 1 1\n" * 2, r"Expected float32 numbers in field 'z'"),
        (head + b"1 1 1 300\n" + b"1 1 1 1\n" * 2, r"uint8 values in field 'l'.*out of range"),
        (head + b"1 1 1 1.5\n" + b"1 1 1 1\n" * 2, r"Expected uint8 numbers in field 'l'"),
    ]
    for content, msg in cases:
        (tmp_path / "bad.pcd").write_bytes(content)
        with pytest.raises(InputError, match=msg):
            read_pcd(tmp_path / "bad.pcd")


def test_malformed_ply(tmp_path):
    good = write_ply(tmp_path / "g.ply", np.ones((4, 3))).read_bytes()
    cases = [
        (b"solid stl\n", r"starting with 'ply'"),
        (good[:-5], r"Expected 48 bytes of vertex data .* truncated"),
        (good.replace(b"float z", b"quad z"), r"property of a known type"),
        (good.replace(b"element vertex 4", b"element face 4"), r"'element vertex'"),
        (good.replace(b"property float z\n", b""), r"missing \['z'\]"),
    ]
    for content, msg in cases:
        (tmp_path / "bad.ply").write_bytes(content)
        with pytest.raises(InputError, match=msg):
            read_ply(tmp_path / "bad.ply")


def test_wrong_suffix_and_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"ending in \.pcd or \.ply, got .*c\.xyz"):
        read_point_cloud(tmp_path / "c.xyz")
    with pytest.raises(InputError, match=r"Expected a PCD file at .*nope\.pcd; it does not exist"):
        read_pcd(tmp_path / "nope.pcd")
    with pytest.raises(InputError, match=r"shape \(n_points, 3\), got shape \(4, 2\)"):
        write_pcd(tmp_path / "x.pcd", np.ones((4, 2)))
    assert not (tmp_path / "x.pcd").exists()
