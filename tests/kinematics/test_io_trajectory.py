"""Sturm's text trajectory format and the fit-trajectory command's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from artimodel.cli.main import main
from artimodel.io.trajectory import TrajectoryFileError, read_trajectory


def _write(tmp_path, text, name="t.log"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_xyz_and_quaternions_and_ignores_extra_columns(tmp_path):
    p = _write(tmp_path, "# header\n0 0 0 0 0 0 1 99\n\n1 2 3 0 0 0 1 98\n2,4,6,0,0,0,1\n")
    pos, q = read_trajectory(p, with_orientation=True)
    assert pos.shape == (3, 3) and np.allclose(pos[1], [1, 2, 3])
    assert q.shape == (3, 4) and np.allclose(q[:, 3], 1)
    p3 = _write(tmp_path, "0 0 0\n1 1 1\n2 2 2\n", "xyz.log")
    pos, q = read_trajectory(p3, with_orientation=True)
    assert pos.shape == (3, 3) and q is None


def test_errors_name_file_line_and_column(tmp_path):
    with pytest.raises(TrajectoryFileError, match=r"column 2 of line 2 .*'abc'"):
        read_trajectory(_write(tmp_path, "0 0 0\n1 abc 1\n2 2 2\n"))
    with pytest.raises(TrajectoryFileError, match="finite number in column 3 of line 1"):
        read_trajectory(_write(tmp_path, "0 0 nan\n1 1 1\n2 2 2\n"))
    with pytest.raises(TrajectoryFileError, match="at least 3 samples"):
        read_trajectory(_write(tmp_path, "0 0 0\n1 1 1\n"))
    with pytest.raises(TrajectoryFileError, match="at least 3 numeric columns"):
        read_trajectory(_write(tmp_path, "0 0\n1 1\n2 2\n"))
    with pytest.raises(TrajectoryFileError, match="no such file"):
        read_trajectory(tmp_path / "missing.log")


def test_cli_bad_file_exits_2_with_message(tmp_path, capfd):
    p = _write(tmp_path, "x y z\n1 2 3\n")
    assert main(["fit-trajectory", "--quiet", str(p)]) == 2
    err = capfd.readouterr().err
    assert "fit-trajectory: error" in err and "line 1" in err and "Traceback" not in err


def test_cli_static_file_is_rigid_and_json_contract(tmp_path, capfd):
    rng = np.random.default_rng(0)
    pts = np.array([0.1, 0.2, 0.3]) + rng.normal(scale=0.002, size=(50, 3))
    p = tmp_path / "static.log"
    np.savetxt(p, pts)
    assert main(["fit-trajectory", "--json", "--quiet", str(p)]) == 0
    d = json.loads(capfd.readouterr().out)
    for key in ("type", "axis", "origin", "lower", "upper", "unit", "bic", "residual_m"):
        assert key in d
    assert d["type"] == "rigid" and d["lower"] == d["upper"] == 0.0
