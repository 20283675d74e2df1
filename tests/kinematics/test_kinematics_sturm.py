"""The 30 real handle tracks of Sturm et al. (IROS 2010): doors and dishwasher revolute, drawers
prismatic, through the command line (`artimodel fit-trajectory --method bic --json`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from artimodel.cli.main import main

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "sturm-articulation"
MECH = DATA / "mechanisms_iros_2010"
EXPECTED = {
    "right_door": "revolute",
    "left_door": "revolute",
    "dishwasher": "revolute",
    "drawer": "prismatic",
}

pytestmark = pytest.mark.skipif(
    not MECH.is_dir(), reason=f"Sturm's articulation data not found at {MECH}"
)


def _files():
    return sorted(MECH.glob("*/*.log"))


def _run(capfd, *args):
    code = main(["fit-trajectory", "--json", "--quiet", *map(str, args)])
    out = capfd.readouterr().out
    return code, json.loads(out)


def test_all_30_tracks_classified_by_bic(capfd):
    files = _files()
    assert len(files) == 30
    code, results = _run(capfd, "--method", "bic", *files)
    assert code == 0
    assert isinstance(results, list) and len(results) == 30
    wrong = []
    for f, r in zip(files, results, strict=True):
        assert r["file"] == str(f)
        assert set(r["bic"]) == {"rigid", "prismatic", "revolute"}
        assert r["residual_m"] < 0.01
        assert r["unit"] == ("rad" if r["type"] == "revolute" else "m")
        if r["type"] != EXPECTED[f.parent.name]:
            wrong.append((f.parent.name, f.name, r["type"], r["reason"]))
        if r["type"] == "revolute":
            assert 0.3 < r["radius_m"] < 0.7  # doors ~0.35-0.40 m, dishwasher ~0.65 m
            assert r["upper"] - r["lower"] > 0.9  # > 50 degrees opened
        else:
            assert 0.4 < r["upper"] - r["lower"] < 0.5  # drawers pulled ~0.45 m
    assert not wrong, wrong


def test_paper_method_as_written_calls_every_drawer_revolute(capfd):
    files = _files()
    code, results = _run(capfd, "--method", "paper", *files)
    assert code == 0
    by_class = {}
    for f, r in zip(files, results, strict=True):
        by_class.setdefault(f.parent.name, []).append(r["type"])
    # eq. (4) tests "moves only along the frame's z axis": doors right, no drawer prismatic
    assert all(
        t == "revolute" for c in ("right_door", "left_door", "dishwasher") for t in by_class[c]
    )
    assert all(t == "revolute" for t in by_class["drawer"])


def test_single_file_gives_one_object(capfd):
    code, r = _run(capfd, MECH / "drawer" / "001.log")
    assert code == 0 and isinstance(r, dict) and r["type"] == "prismatic"
