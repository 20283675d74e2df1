"""Bad input on the command line: exit code 2, one message naming the file, what was expected and
what was found, no traceback without --debug, nothing half-written.

Runs ``artimodel.cli.main.main`` in-process. Commands written by other engineers are exercised when
their module exists (else the case is skipped with the reason); the depth-folder cases live in
test_io_tum.py and the bag-topic cases in test_io_rosbag.py.
"""
# ruff: noqa: E501 - tables of cases read better one per line

from __future__ import annotations

import importlib.util
import json
import re

import numpy as np
import pytest
from _iosynth import make_recording, valid_model_dict
from PIL import Image

import artimodel.cli.main as cli_main
from artimodel.io import write_depth_png


def has_command(name: str) -> bool:
    return importlib.util.find_spec(f"artimodel.cli.{name.replace('-', '_')}") is not None


def run(args, capsys):
    code = cli_main.main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def assert_input_error(code, out, err, command, pattern):
    assert code == 2, f"exit code {code}, stderr: {err}"
    assert "Traceback" not in err
    assert out == ""
    assert err.startswith(f"artimodel {command}: error: "), err
    assert re.search(pattern, err, flags=re.S), err
    assert err.count("\n") <= 2, err  # one paragraph


def files_under(path):
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


# --- import-bag --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (b"", r"Expected a ROS bag in .*in\.bag, got an empty file"),
        (
            b"\x89PNG\r\n\x1a\n" + bytes(64),
            r"Cannot read .*in\.bag as a ROS bag .*expected a ROS 1",
        ),
        (b"#ROSBAG V2.0\n" + bytes(30), r"in\.bag"),
    ],
)
def test_import_bag_bad_files(tmp_path, capsys, content, pattern):
    pytest.importorskip("rosbags")
    (tmp_path / "in.bag").write_bytes(content)
    code, out, err = run(["import-bag", str(tmp_path / "in.bag"), "--out", str(tmp_path / "rec")],
                         capsys)  # fmt: skip
    assert_input_error(code, out, err, "import-bag", pattern)
    assert files_under(tmp_path) == ["in.bag"]


def test_import_bag_missing_bag_and_missing_out(tmp_path, capsys):
    pytest.importorskip("rosbags")
    code, out, err = run(
        ["import-bag", str(tmp_path / "nope.bag"), "--out", str(tmp_path / "r")], capsys
    )
    assert_input_error(
        code, out, err, "import-bag", r"Expected a ROS bag at .*nope\.bag; no such file"
    )
    code, out, err = run(["import-bag", str(tmp_path / "x.bag")], capsys)
    assert_input_error(code, out, err, "import-bag", r"Expected --out RECORDING")


def test_import_bag_truncated_keeps_old_recording(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from artimodel.io.rosbag import export_bag

    rec = make_recording(tmp_path / "rec", n_frames=3, n_demos=1)
    bag = export_bag(rec, tmp_path / "b.bag", ros_version=1)
    (tmp_path / "cut.bag").write_bytes(bag.read_bytes()[:-2000])
    before = files_under(tmp_path / "rec")
    code, out, err = run(["import-bag", str(tmp_path / "cut.bag"), "--out", str(tmp_path / "rec")],
                         capsys)  # fmt: skip
    assert_input_error(code, out, err, "import-bag", r"cut\.bag")
    assert files_under(tmp_path / "rec") == before  # the old recording is untouched
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_import_bag_bad_T_cam2world(tmp_path, capsys):
    pytest.importorskip("rosbags")
    (tmp_path / "T.json").write_text(json.dumps(np.full((4, 4), np.nan).tolist()))
    code, out, err = run(["import-bag", str(tmp_path / "x.bag"), "--out", str(tmp_path / "r"),
                          "--T-cam2world", str(tmp_path / "T.json")], capsys)  # fmt: skip
    assert_input_error(code, out, err, "import-bag", r"finite --T-cam2world, got 16 NaN/Inf")


# --- store -------------------------------------------------------------------------------------


@pytest.mark.skipif(not has_command("store"), reason="artimodel store is not written yet")
@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (b"this is a text file, not a database\n" * 5, r"models\.db.*not"),
        (b"SQLite format 3\x00" + bytes(84), r"models\.db"),
    ],
)
def test_store_file_that_is_not_sqlite(tmp_path, capsys, content, pattern):
    (tmp_path / "models.db").write_bytes(content)
    code, out, err = run(["store", "list", "--store", str(tmp_path / "models.db")], capsys)
    assert_input_error(code, out, err, "store", pattern)
    assert (tmp_path / "models.db").read_bytes() == content  # not "repaired" or overwritten


# --- model JSON (export-urdf reads one) --------------------------------------------------------


def _model_json(tmp_path, **changes):
    d = dict(valid_model_dict(), **changes)
    (tmp_path / "model.json").write_text(json.dumps(d))
    return tmp_path / "model.json"


@pytest.mark.skipif(
    not has_command("export-urdf"), reason="artimodel export-urdf is not written yet"
)
@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda p: _model_json(p, schema_version=2), r"model schema_version 1, got 2"),
        (lambda p: _model_json(p, schema_version="1"), r"schema_version 1, got '1'"),
        (lambda p: (p / "model.json").write_bytes(b"") or p / "model.json", r"model\.json"),
        (lambda p: (p / "model.json").write_bytes(b"{\"schema_ver") or p / "model.json", r"model\.json"),
        (lambda p: (p / "model.json").write_bytes(b"\xff\xd8\xff\xe0") or p / "model.json", r"model\.json"),
    ],
)  # fmt: skip
def test_export_urdf_bad_model_json(tmp_path, capsys, make, pattern):
    path = make(tmp_path)
    code, out, err = run(["export-urdf", str(path), "--out", str(tmp_path / "o.urdf")], capsys)
    assert_input_error(code, out, err, "export-urdf", pattern)
    assert not (tmp_path / "o.urdf").exists()


@pytest.mark.skipif(
    not has_command("export-urdf"), reason="artimodel export-urdf is not written yet"
)
@pytest.mark.parametrize("field", ["reference", "provenance", "name"])
def test_export_urdf_model_field_of_wrong_type(tmp_path, capsys, field):
    path = _model_json(tmp_path, **{field: [[1, 2, 3]]})
    code, out, err = run(["export-urdf", str(path), "--out", str(tmp_path / "o.urdf")], capsys)
    assert_input_error(code, out, err, "export-urdf", r"model\.json")


# --- recordings (artimodel model reads one) ---------------------------------------------------


def _bad_recording_cases():
    def csv(rel, text):
        def f(rec):
            (rec / rel).write_text(text)

        return f

    def meta(edit):
        def f(rec):
            d = json.loads((rec / "meta.json").read_text())
            edit(d)
            (rec / "meta.json").write_text(json.dumps(d))

        return f

    def png(writer):
        def f(rec):
            writer(rec / "depth" / "000000.png")

        return f

    return [
        ("csv-missing-column", csv("demos/demo_000.csv", "t,x,y,z,fx,fy\n0,0,0,0,0,0\n"),
         r"Expected columns t,x,y,z,fx,fy,fz in .*demo_000\.csv, got t,x,y,z,fx,fy"),
        ("csv-extra-column", csv("depth/timestamps.csv", "frame,t,u\n0,0,0\n1,1,1\n"),
         r"Expected columns frame,t in .*timestamps\.csv, got frame,t,u"),
        ("csv-nan", csv("demos/demo_000.csv", "t,x,y,z,fx,fy,fz\n0,0,0,0,0,0,0\n1,nan,0,0,0,0,0\n"),
         r"finite numbers in .*demo_000\.csv, found NaN/Inf on line 3"),
        ("csv-inf", csv("demos/demo_000.csv", "t,x,y,z,fx,fy,fz\n0,0,0,0,0,0,inf\n"),
         r"NaN/Inf on line 2"),
        ("csv-empty", csv("depth/timestamps.csv", ""), r"timestamps\.csv, the file is empty"),
        ("meta-schema", meta(lambda d: d.update(schema_version=3)),
         r"Expected schema_version 1 in .*meta\.json, got 3"),
        ("meta-nan", meta(lambda d: d["camera"].update(fx=float("nan"))), r"meta\.json.*fx.*nan"),
        ("meta-empty", csv("meta.json", ""), r"Cannot parse .*meta\.json as JSON"),
        ("png-truncated", png(lambda p: p.write_bytes(p.read_bytes()[:50])),
         r"Cannot read depth PNG .*000000\.png.*truncated or not a PNG"),
        ("png-8bit", png(lambda p: Image.new("L", (32, 24)).save(p, format="PNG")),
         r"16-bit greyscale depth PNG in .*000000\.png, got mode 'L'"),
        ("png-size", png(lambda p: write_depth_png(p, np.zeros((10, 10), np.uint16))),
         r"Expected 24 x 32 px in .*000000\.png \(from meta\.json\), got 10 x 10"),
        ("png-not-png", png(lambda p: p.write_bytes(b"BM" + bytes(60))), r"000000\.png"),
    ]  # fmt: skip


@pytest.mark.skipif(not has_command("model"), reason="artimodel model is not written yet")
@pytest.mark.parametrize(
    ("case", "damage", "pattern"),
    _bad_recording_cases(),
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_model_command_on_bad_recordings(tmp_path, capsys, case, damage, pattern):
    rec = make_recording(tmp_path / "rec", n_frames=2, n_demos=1)
    damage(rec)
    code, out, err = run(["model", str(rec), "--out", str(tmp_path / "model.json")], capsys)
    assert_input_error(code, out, err, "model", pattern)
    assert not (tmp_path / "model.json").exists()


@pytest.mark.parametrize(
    ("case", "damage", "pattern"),
    _bad_recording_cases(),
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_recording_loader_messages_match_the_cli_contract(tmp_path, case, damage, pattern):
    """The same cases at the loader every command uses (load_recording + reading each frame)."""
    from artimodel.errors import InputError
    from artimodel.io import load_recording

    rec = make_recording(tmp_path / "rec", n_frames=2, n_demos=1)
    damage(rec)
    with pytest.raises(InputError) as info:
        r = load_recording(rec)
        for i in range(r.n_frames):
            r.points(i)
    assert re.search(pattern, str(info.value)), str(info.value)


@pytest.mark.skipif(not has_command("skeleton"), reason="artimodel skeleton is not written yet")
@pytest.mark.parametrize("case", ["png-truncated", "png-8bit", "png-size", "meta-schema"])
def test_skeleton_command_on_bad_inputs(tmp_path, capsys, case):
    rec = make_recording(tmp_path / "rec", n_frames=2, n_demos=0)
    cases = {c: (d, p) for c, d, p in _bad_recording_cases()}
    damage, pattern = cases[case]
    damage(rec)
    pattern = pattern.replace(r" \(from meta\.json\)", ".*")
    code, out, err = run(["skeleton", str(rec / "depth" / "000000.png"), "--meta",
                          str(rec / "meta.json")], capsys)  # fmt: skip
    assert code == 2 and "Traceback" not in err, err
    assert re.search(r"000000\.png|meta\.json", err), err
