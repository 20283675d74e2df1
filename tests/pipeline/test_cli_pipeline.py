"""The command line end to end: model -> store -> recognize -> plan (exit codes, JSON stdout)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from artimodel.cli.main import main


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_model_recognize_plan(car_door_recording, capsys, tmp_path):
    rec = car_door_recording.path
    db = f"sqlite:///{tmp_path / 'models.db'}"
    code, out, err = run_cli(
        capsys,
        "model",
        str(rec),
        "--out",
        str(tmp_path / "m.json"),
        "--store",
        db,
        "--json",
        "--quiet",
    )
    assert code == 0, err
    data = json.loads(
        out
    )  # stdout holds exactly one JSON document (pybullet's banner goes to stderr)
    assert data["name"] == "car_door" and data["joints"][0]["type"] == "revolute"
    assert json.loads((tmp_path / "m.json").read_text())["schema_version"] == 1

    frame = rec / "depth" / "000007.png"  # the robot state is read from the recording
    truth = car_door_recording.ground_truth.frame_states[7, 0]
    code, out, err = run_cli(
        capsys, "recognize", str(frame), "--meta", str(rec / "meta.json"), "--store", db, "--json"
    )
    assert code == 0, err
    got = json.loads(out)
    assert got["name"] == "car_door"
    assert abs(math.degrees(got["state"][0] - truth)) <= 1.0

    code, out, err = run_cli(
        capsys,
        "plan",
        "--store",
        db,
        "--name",
        "car_door",
        "--depth",
        str(frame),
        "--meta",
        str(rec / "meta.json"),
        "--goal",
        "open-close",
        "--out",
        str(tmp_path / "p.csv"),
        "--json",
    )
    assert code == 0, err
    plan = json.loads(out)
    table = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    assert table.shape == (plan["n_points"], 11)
    assert table[0, 0] == pytest.approx(plan["state"][0])


def test_bad_inputs_exit_2(capsys, tmp_path):
    code, _, err = run_cli(
        capsys, "model", str(tmp_path / "nope"), "--out", str(tmp_path / "m.json")
    )
    assert code == 2 and "Expected a recording directory" in err and "Traceback" not in err
    code, _, err = run_cli(
        capsys,
        "plan",
        "--store",
        str(tmp_path / "none.db"),
        "--name",
        "x",
        "--depth",
        str(tmp_path / "d.png"),
        "--meta",
        str(tmp_path / "m.json"),
        "--out",
        str(tmp_path / "p.csv"),
    )
    assert code == 2
    code, _, err = run_cli(capsys, "demo", "--no-such-flag")
    assert code == 2
