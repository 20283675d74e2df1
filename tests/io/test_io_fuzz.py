"""Property-based fuzzing of every loader: whatever the bytes, the only exceptions are artimodel's.

Each test feeds random or mutated (truncated, bit-flipped, spliced) files to a loader and lets
through nothing but :class:`artimodel.errors.ArtimodelError`; anything else (TypeError, KeyError,
struct.error, MemoryError, ...) fails the test and hypothesis shrinks it to a minimal file.
"""

from __future__ import annotations

import atexit
import copy
import io
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from _iosynth import make_recording, valid_model_dict
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from PIL import Image

from artimodel.errors import ArtimodelError, ModelFormatError
from artimodel.io import (
    load_meta,
    load_recording,
    read_csv_table,
    read_depth_png,
    read_model_json,
    write_depth_png,
    write_pcd,
    write_ply,
)
from artimodel.io.model_json import model_from_dict
from artimodel.io.pointcloud import read_pcd, read_ply
from artimodel.types import ArticulatedModel

#: Examples per fuzz test; a deep run: ARTIMODEL_FUZZ_EXAMPLES=5000 pytest tests/io/test_io_fuzz.py
N_EXAMPLES = int(os.environ.get("ARTIMODEL_FUZZ_EXAMPLES", "150"))
FUZZ = settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))


def only_artimodel_errors(fn, *args):
    """Call ``fn``; return the ArtimodelError it raised (or None). Any other exception escapes."""
    try:
        fn(*args)
    except ArtimodelError as exc:
        return exc
    return None


@st.composite
def mutated(draw, original: bytes):
    """Bytes of ``original`` truncated, with flipped bytes, with a chunk spliced in, or random."""
    data = bytearray(original)
    kind = draw(st.sampled_from(["truncate", "flip", "splice", "random", "combo"]))
    if kind in ("truncate", "combo"):
        data = data[: draw(st.integers(0, len(data)))]
    if kind in ("flip", "combo") and data:
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
    if kind == "splice":
        i = draw(st.integers(0, len(data)))
        data[i:i] = draw(st.binary(max_size=64))
    if kind == "random":
        data = bytearray(draw(st.binary(max_size=400)))
    return bytes(data)


def _tmpdir():
    return Path(tempfile.mkdtemp(prefix="artimodel-fuzz-"))


# --- depth PNG ---------------------------------------------------------------------------------


def _png_bytes():
    buf = io.BytesIO()
    units = np.arange(12 * 10, dtype=np.uint16).reshape(10, 12) * 500
    Image.fromarray(units).save(buf, format="PNG")
    return buf.getvalue()


PNG = _png_bytes()


@FUZZ
@given(mutated(PNG))
def test_fuzz_depth_png(data):
    d = _tmpdir()
    try:
        (d / "f.png").write_bytes(data)
        only_artimodel_errors(read_depth_png, d / "f.png")
    finally:
        shutil.rmtree(d)


@FUZZ
@given(st.sampled_from(["1", "L", "P", "RGB", "RGBA", "I;16", "LA"]),
       st.integers(1, 20), st.integers(1, 20))  # fmt: skip
def test_fuzz_png_modes(mode, w, h):
    d = _tmpdir()
    try:
        Image.new(mode, (w, h)).save(d / "f.png", format="PNG")
        exc = only_artimodel_errors(read_depth_png, d / "f.png")
        if mode in ("I;16",):
            assert exc is None
        elif mode in ("1", "L", "P", "RGB", "RGBA", "LA"):
            assert exc is not None and "16-bit" in str(exc)
    finally:
        shutil.rmtree(d)


# --- CSV tables --------------------------------------------------------------------------------

CSV = b"t,x,y,z,fx,fy,fz\n0,1,2,3,4,5,6\n0.001,1.5,2,3,-4,5e-3,6\n"


@FUZZ
@given(st.one_of(mutated(CSV), st.text(max_size=200).map(lambda s: s.encode("utf-8", "replace"))))
def test_fuzz_csv_table(data):
    d = _tmpdir()
    try:
        (d / "t.csv").write_bytes(data)
        only_artimodel_errors(read_csv_table, d / "t.csv", ("t", "x", "y", "z", "fx", "fy", "fz"))
        exc = only_artimodel_errors(read_csv_table, d / "t.csv")
        if exc is None:  # parsed: the table is finite and rectangular
            header, tab = read_csv_table(d / "t.csv")
            assert tab.shape[1] == len(header) and np.all(np.isfinite(tab))
    finally:
        shutil.rmtree(d)


# --- JSON (meta.json, model JSON) ------------------------------------------------------------

JSON_LEAF = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.floats(), st.text(max_size=4)
)
JSON_VALUE = st.recursive(
    JSON_LEAF,
    lambda c: st.one_of(
        st.lists(c, max_size=3), st.dictionaries(st.text(max_size=4), c, max_size=3)
    ),
    max_leaves=8,
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


@st.composite
def mutated_json(draw, valid):
    d = copy.deepcopy(valid)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(d) if p]
        if not paths:
            break
        p = draw(st.sampled_from(paths))
        parent = d
        for k in p[:-1]:
            parent = parent[k]
        if isinstance(parent, dict) and draw(st.booleans()):
            del parent[p[-1]]
        else:
            parent[p[-1]] = draw(JSON_VALUE)
    return d


_REC_DIR = Path(tempfile.mkdtemp(prefix="artimodel-fuzz-rec-"))
atexit.register(shutil.rmtree, _REC_DIR, True)
make_recording(_REC_DIR / "rec", n_frames=2, n_demos=1, truth=True)
META = json.loads((_REC_DIR / "rec" / "meta.json").read_text())
GT = json.loads((_REC_DIR / "rec" / "ground_truth.json").read_text())


@FUZZ
@given(st.one_of(mutated_json(META), JSON_VALUE))
def test_fuzz_meta_json(d):
    tmp = _tmpdir()
    try:
        (tmp / "meta.json").write_text(json.dumps(d))
        only_artimodel_errors(load_meta, tmp / "meta.json")
    finally:
        shutil.rmtree(tmp)


@FUZZ
@given(mutated(json.dumps(META).encode()))
def test_fuzz_meta_json_bytes(data):
    tmp = _tmpdir()
    try:
        (tmp / "meta.json").write_bytes(data)
        only_artimodel_errors(load_meta, tmp / "meta.json")
    finally:
        shutil.rmtree(tmp)


MODEL = valid_model_dict()


def test_valid_model_dict_loads():
    m = model_from_dict(MODEL)
    assert m.name == "door" and m.force_policy is not None
    assert model_from_dict(m.to_dict()) == m


@settings(max_examples=2 * N_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.one_of(mutated_json(MODEL), JSON_VALUE))
def test_fuzz_model_json_loader(d):
    """io.read_model_json / model_from_dict: the entry point for model files given by users."""
    only_artimodel_errors(model_from_dict, d, "model.json")


@FUZZ
@given(mutated(json.dumps(MODEL).encode()))
def test_fuzz_model_json_file_bytes(data):
    tmp = _tmpdir()
    try:
        (tmp / "model.json").write_bytes(data)
        exc = only_artimodel_errors(read_model_json, tmp / "model.json")
        assert exc is None or isinstance(exc, ModelFormatError)
    finally:
        shutil.rmtree(tmp)


def test_unknown_schema_version_is_named(tmp_path):
    d = dict(MODEL, schema_version=7)
    (tmp_path / "model.json").write_text(json.dumps(d))
    with pytest.raises(
        ModelFormatError, match=r"model\.json: Expected model schema_version 1, got 7"
    ):
        read_model_json(tmp_path / "model.json")
    (tmp_path / "nan.json").write_text(json.dumps(MODEL).replace("0.5", "NaN", 1))
    with pytest.raises(ModelFormatError, match=r"nan\.json as JSON: NaN is not valid JSON"):
        read_model_json(tmp_path / "nan.json")


@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck),
          report_multiple_bugs=False, phases=[Phase.generate], database=None)  # fmt: skip
@given(mutated_json(MODEL))
def test_fuzz_articulated_model_from_dict_directly(d):
    try:
        ArticulatedModel.from_dict(d)
    except ArtimodelError:
        pass
    except ValueError as exc:  # InputError is a ValueError: let only artimodel's through
        if not isinstance(exc, ArtimodelError):
            raise


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("reference", [1, 2]),  # AttributeError: 'list' object has no attribute 'get'
        ("provenance", [[1, 2, 3]]),  # ValueError from dict()
        ("name", None),  # TypeError
    ],
)
def test_known_from_dict_crashes_are_wrapped(field, value):
    d = dict(MODEL, **{field: value})
    with pytest.raises(ModelFormatError, match=r"model\.json"):
        model_from_dict(d, "model.json")


# --- recordings --------------------------------------------------------------------------------

REC_FILES = sorted(
    str(p.relative_to(_REC_DIR / "rec")) for p in (_REC_DIR / "rec").rglob("*") if p.is_file()
)


@FUZZ
@given(st.sampled_from(REC_FILES), st.data())
def test_fuzz_recording_files(rel, data):
    tmp = _tmpdir()
    try:
        shutil.copytree(_REC_DIR / "rec", tmp / "rec")
        target = tmp / "rec" / rel
        if rel.endswith(".json") and data.draw(st.booleans()):
            valid = GT if rel == "ground_truth.json" else META
            target.write_text(json.dumps(data.draw(mutated_json(valid))))
        else:
            target.write_bytes(data.draw(mutated(target.read_bytes())))

        def open_and_read():
            rec = load_recording(tmp / "rec")
            for i in range(rec.n_frames):
                rec.depth(i)
                rec.points(i)
                rec.mask(i)

        only_artimodel_errors(open_and_read)
    finally:
        shutil.rmtree(tmp)


# --- point clouds ------------------------------------------------------------------------------

_PC_DIR = Path(tempfile.mkdtemp(prefix="artimodel-fuzz-pc-"))
atexit.register(shutil.rmtree, _PC_DIR, True)
_pts = np.random.default_rng(0).normal(size=(6, 3))
_fields = {"i": np.arange(6, dtype=np.uint8), "n": np.ones((6, 2))}
PCDS = [write_pcd(_PC_DIR / f"{k}.pcd", _pts, fields=_fields, data=k).read_bytes()
        for k in ("ascii", "binary", "binary_compressed")]  # fmt: skip
PLYS = [write_ply(_PC_DIR / f"{b}.ply", _pts, binary=b).read_bytes() for b in (True, False)]


@FUZZ
@given(st.sampled_from(PCDS).flatmap(mutated))
def test_fuzz_pcd(data):
    tmp = _tmpdir()
    try:
        (tmp / "c.pcd").write_bytes(data)
        only_artimodel_errors(read_pcd, tmp / "c.pcd")
    finally:
        shutil.rmtree(tmp)


@FUZZ
@given(st.sampled_from(PLYS).flatmap(mutated))
def test_fuzz_ply(data):
    tmp = _tmpdir()
    try:
        (tmp / "c.ply").write_bytes(data)
        only_artimodel_errors(read_ply, tmp / "c.ply")
    finally:
        shutil.rmtree(tmp)


# --- ROS bags ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bag_bytes(tmp_path_factory):
    pytest.importorskip("rosbags", reason="rosbags is not installed")
    from artimodel.io.rosbag import export_bag

    tmp = tmp_path_factory.mktemp("bag")
    rec = make_recording(tmp / "rec", n_frames=2, n_demos=1)
    return export_bag(rec, tmp / "b.bag", ros_version=1).read_bytes()


@settings(max_examples=N_EXAMPLES // 2, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_fuzz_ros1_bag(bag_bytes, data):
    from artimodel.io.rosbag import import_bag

    tmp = _tmpdir()
    try:
        (tmp / "b.bag").write_bytes(data.draw(mutated(bag_bytes)))
        exc = only_artimodel_errors(import_bag, tmp / "b.bag", tmp / "out")
        if exc is not None:
            assert not (tmp / "out").exists()
    finally:
        shutil.rmtree(tmp)


def test_depth_png_writer_reader_exact_over_full_range(tmp_path):
    units = np.random.default_rng(1).integers(0, 65536, size=(7, 9)).astype(np.uint16)
    write_depth_png(tmp_path / "d.png", units)
    np.testing.assert_array_equal(read_depth_png(tmp_path / "d.png"), units)
