"""Tests of artimodel.store: round trips, URLs, errors, migrations, crash safety, concurrency."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from artimodel.errors import StoreError
from artimodel.recognition import DESCRIPTOR_VERSION, model_descriptor
from artimodel.store import STORE_SCHEMA_VERSION, ModelStore, parse_store_url
from artimodel.types import ArticulatedModel, Joint, Skeleton

SRC = str(Path(__file__).resolve().parents[2] / "src")


def make_model(name: str = "car_door", n_points: int = 50, seed: int = 0) -> ArticulatedModel:
    rng = np.random.default_rng(seed)
    skel = Skeleton(
        nodes=[[0.03, 0.0, 0.45], [0.97, 0.0, 0.45]],
        node_kinds=["root", "root"],
        edges=[[0, 1]],
        lines=[[[0.03, 0.0, 0.45], [0.97, 0.0, 0.45]]],
        plane_like=True,
        extent=[1.0, 0.9, 0.05],
    )
    return ArticulatedModel(
        name=name,
        skeleton=skel,
        joints=[
            Joint(
                "revolute",
                [0.05, 0.0, 1.0],
                [0.0, 0.0, 0.0],
                0.0,
                1.13,
                name="hinge",
                reference_point=[0.88, 0.07, 0.42],
            )
        ],
        reference_points=rng.normal(size=(n_points, 3)),
        reference_link=np.zeros(n_points, dtype=np.int64),
        reference_state=[0.2],
        provenance={"source": "test", "seed": seed},
    )


def _run_child(code: str, *args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


# ------------------------------------------------------------------------------ basic behaviour


def test_put_get_list_delete_round_trip(tmp_path):
    store = ModelStore(f"sqlite:///{tmp_path}/models.db")
    door = make_model("car_door")
    summary = store.put(door)
    assert summary.name == "car_door" and summary.n_joints == 1
    assert summary.joint_types == ("revolute",) and summary.has_skeleton
    assert store.get("car_door") == door  # exact round trip of to_dict / from_dict
    # stored under another name: the model is renamed
    store.put(door, name="door_copy")
    assert store.get("door_copy").name == "door_copy"
    assert store.get("door_copy").joints == door.joints
    assert store.names() == ["car_door", "door_copy"]
    assert [s.name for s in store.list()] == ["car_door", "door_copy"]
    assert "car_door" in store and "nope" not in store and len(store) == 2
    assert json.loads(json.dumps(store.list()[0].to_dict()))["joint_types"] == ["revolute"]
    store.delete("door_copy")
    assert store.names() == ["car_door"]
    store.close()
    # a plain path opens the same store
    with ModelStore(tmp_path / "models.db") as again:
        assert again.get("car_door") == door


def test_overwrite_keeps_created_time_and_refuses_when_asked(tmp_path):
    store = ModelStore(tmp_path / "m.db")
    first = store.put(make_model("tap", seed=1))
    time.sleep(0.01)
    second = store.put(make_model("tap", seed=2))
    assert second.created == first.created and second.updated > first.updated
    assert store.get("tap").provenance["seed"] == 2
    with pytest.raises(StoreError, match="already in .*overwrite=True"):
        store.put(make_model("tap", seed=3), overwrite=False)
    assert store.get("tap").provenance["seed"] == 2


def test_descriptors_are_those_of_recognition(tmp_path):
    store = ModelStore(tmp_path / "m.db")
    door = make_model("car_door")
    store.put(door)
    store.put(ArticulatedModel(name="no_skeleton", joints=door.joints))
    descs = store.descriptors()
    assert [n for n, _ in descs] == ["car_door"]
    assert descs[0][1] == model_descriptor(door)


def test_missing_names_list_what_exists(tmp_path):
    store = ModelStore(tmp_path / "m.db")
    with pytest.raises(StoreError, match="No model named 'x' .* it is empty"):
        store.get("x")
    store.put(make_model("car_door"))
    store.put(make_model("drawer"))
    with pytest.raises(StoreError, match=r"No model named 'x' .*it holds 'car_door', 'drawer'"):
        store.get("x")
    with pytest.raises(StoreError, match="No model named 'x'"):
        store.delete("x")


def test_urls(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert parse_store_url("sqlite:///rel/m.db") == ("sqlite", "rel/m.db")
    assert parse_store_url("sqlite:////abs/m.db") == ("sqlite", "/abs/m.db")
    assert parse_store_url("sqlite://") == ("sqlite", ":memory:")
    assert parse_store_url("sqlite:///:memory:") == ("sqlite", ":memory:")
    assert parse_store_url("some/dir/m.db") == ("sqlite", "some/dir/m.db")
    ModelStore("sqlite:///rel.db").put(make_model())
    assert (tmp_path / "rel.db").is_file()
    mem = ModelStore("sqlite://")
    mem.put(make_model())
    assert mem.names() == ["car_door"]
    with pytest.raises(StoreError, match="scheme one of \\['sqlite'\\], got 'postgresql'"):
        ModelStore("postgresql://user@host/db")
    with pytest.raises(StoreError, match="three slashes"):
        ModelStore("sqlite://host/m.db")
    with pytest.raises(StoreError, match="Expected a store URL"):
        ModelStore("")


def test_bad_files_give_clear_errors(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("these are not the models you are looking for\n" * 10)
    with pytest.raises(StoreError, match="Expected a SQLite database at .*notes.txt"):
        ModelStore(text)
    other = tmp_path / "other.db"
    with sqlite3.connect(other) as c:
        c.execute("CREATE TABLE photos (id INTEGER)")
    with pytest.raises(StoreError, match=r"other tables \(\['photos'\]\)"):
        ModelStore(other)
    with pytest.raises(StoreError, match="No model store at .*missing.db"):
        ModelStore(tmp_path / "missing.db", create=False)
    assert not (tmp_path / "missing.db").exists()
    with pytest.raises(StoreError, match="folder .* does not exist"):
        ModelStore(tmp_path / "no" / "such" / "m.db")
    with pytest.raises(StoreError, match="got the folder"):
        ModelStore(tmp_path)
    store = ModelStore(tmp_path / "new.db")
    store.close()
    with sqlite3.connect(tmp_path / "new.db") as c:
        c.execute("UPDATE schema_version SET version = 99")
    with pytest.raises(StoreError, match="schema version 99, newer than .* understands"):
        ModelStore(tmp_path / "new.db")
    with pytest.raises(StoreError, match="Expected an ArticulatedModel"):
        ModelStore("sqlite://").put({"name": "x"})


def test_migration_from_version_1(tmp_path):
    """A store written by the first layout (no descriptor columns) is upgraded in place."""
    path = tmp_path / "v1.db"
    door = make_model("car_door")
    with sqlite3.connect(path) as c:
        c.execute("CREATE TABLE schema_version (version INTEGER NOT NULL)")
        c.execute("INSERT INTO schema_version VALUES (1)")
        c.execute(
            "CREATE TABLE models (name TEXT PRIMARY KEY NOT NULL, created TEXT NOT NULL, "
            "updated TEXT NOT NULL, n_joints INTEGER NOT NULL, joint_types TEXT NOT NULL, "
            "model_json TEXT NOT NULL)"
        )
        c.execute(
            "INSERT INTO models VALUES (?, ?, ?, ?, ?, ?)",
            (
                "car_door",
                "2026-01-01T00:00:00.000000Z",
                "2026-01-01T00:00:00.000000Z",
                1,
                '["revolute"]',
                json.dumps(door.to_dict()),
            ),
        )
    store = ModelStore(path)
    assert store.backend.schema_version == STORE_SCHEMA_VERSION == 2
    assert store.get("car_door") == door
    assert store.list()[0].created == "2026-01-01T00:00:00.000000Z"
    assert store.descriptors() == [("car_door", model_descriptor(door))]
    with sqlite3.connect(path) as c:
        (version,) = c.execute("SELECT descriptor_version FROM models").fetchone()
    assert version == DESCRIPTOR_VERSION


def test_stale_descriptors_are_recomputed(tmp_path):
    path = tmp_path / "m.db"
    door = make_model("car_door")
    ModelStore(path).put(door)
    with sqlite3.connect(path) as c:
        c.execute("UPDATE models SET descriptor_json = '{}', descriptor_version = 0")
    store = ModelStore(path)
    assert store.descriptors() == [("car_door", model_descriptor(door))]
    with sqlite3.connect(path) as c:
        assert (
            c.execute("SELECT descriptor_version FROM models").fetchone()[0] == DESCRIPTOR_VERSION
        )


# ------------------------------------------------------------------- crash safety, concurrency

_KILL_MID_TRANSACTION = r"""
import sys, time, json
sys.path.insert(0, sys.argv[2])
from test_store import make_model
from artimodel.store import ModelStore, ModelRecord
store = ModelStore(sys.argv[1])
backend = store.backend
model = make_model("half_written", n_points=2000)
with backend._transaction() as conn:
    conn.execute("DELETE FROM models WHERE name = 'car_door'")
    conn.execute(
        "INSERT INTO models (name, created, updated, n_joints, joint_types, model_json) "
        "VALUES (?, 'now', 'now', 1, '[]', ?)", ("half_written", json.dumps(model.to_dict())))
    print("IN_TRANSACTION", flush=True)
    time.sleep(60)
"""


def test_writer_killed_mid_transaction_leaves_the_store_intact(tmp_path):
    path = tmp_path / "m.db"
    door, drawer = make_model("car_door"), make_model("drawer", seed=3)
    with ModelStore(path) as store:
        store.put(door)
        store.put(drawer)
    child = _run_child(_KILL_MID_TRANSACTION, str(path), str(Path(__file__).parent))
    try:
        line = child.stdout.readline()
        assert line.strip() == "IN_TRANSACTION", child.stderr.read()
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    t0 = time.perf_counter()
    store = ModelStore(path)
    assert store.backend.integrity_check() == "ok"
    assert store.names() == ["car_door", "drawer"]  # the delete and the insert rolled back
    assert store.get("car_door") == door and store.get("drawer") == drawer
    store.put(make_model("tap"))  # the dead writer's lock is gone
    assert time.perf_counter() - t0 < 5.0
    assert store.names() == ["car_door", "drawer", "tap"]


_WRITE_FOREVER = r"""
import sys
sys.path.insert(0, sys.argv[2])
from test_store import make_model
from artimodel.store import ModelStore
store = ModelStore(sys.argv[1])
i = 0
print("STARTED", flush=True)
while True:
    store.put(make_model(f"model_{i % 7}", n_points=3000, seed=i))
    i += 1
"""


def test_writers_killed_at_random_times_never_corrupt_the_store(tmp_path):
    path = tmp_path / "m.db"
    rng = np.random.default_rng(0)
    for _ in range(3):
        child = _run_child(_WRITE_FOREVER, str(path), str(Path(__file__).parent))
        try:
            assert child.stdout.readline().strip() == "STARTED", child.stderr.read()
            time.sleep(rng.uniform(0.3, 0.8))
            os.kill(child.pid, signal.SIGKILL)
        finally:
            child.wait(timeout=30)
        store = ModelStore(path)
        assert store.backend.integrity_check() == "ok"
        for name in store.names():  # every stored model is whole
            m = store.get(name)
            assert m.reference_points.shape == (3000, 3)
            assert m.provenance["seed"] % 7 == int(name.split("_")[1])
        store.close()
    assert len(ModelStore(path).names()) >= 1


_CONCURRENT_WRITER = r"""
import sys
sys.path.insert(0, sys.argv[2])
from test_store import make_model
from artimodel.store import ModelStore
store = ModelStore(sys.argv[1])
w, n = int(sys.argv[3]), int(sys.argv[4])
for i in range(n):
    store.put(make_model(f"w{w}_m{i}", n_points=200, seed=1000 * w + i))
    store.put(make_model("shared", n_points=10, seed=1000 * w + i))
    if i % 5 == 0:
        store.list(); store.descriptors()
print("DONE", flush=True)
"""


def test_concurrent_writers_lose_nothing(tmp_path):
    path = tmp_path / "m.db"
    ModelStore(path).close()  # created (and migrated) once, as a user would
    n_writers, n_each = 4, 15
    children = [
        _run_child(_CONCURRENT_WRITER, str(path), str(Path(__file__).parent), str(w), str(n_each))
        for w in range(n_writers)
    ]
    for c in children:
        out, err = c.communicate(timeout=120)
        assert c.returncode == 0 and out.strip() == "DONE", err
    store = ModelStore(path)
    expected = {f"w{w}_m{i}" for w in range(n_writers) for i in range(n_each)} | {"shared"}
    assert set(store.names()) == expected
    for w in range(n_writers):
        for i in range(n_each):
            assert store.get(f"w{w}_m{i}").provenance["seed"] == 1000 * w + i
    assert store.get("shared").provenance["seed"] % 1000 == n_each - 1  # someone's last write
    assert store.backend.integrity_check() == "ok"


def test_concurrent_first_open_migrates_once(tmp_path):
    path = tmp_path / "fresh.db"
    code = r"""
import sys
from artimodel.store import ModelStore
ModelStore(sys.argv[1]).put(__import__("artimodel").ArticulatedModel(name="m" + sys.argv[2]))
print("DONE", flush=True)
"""
    children = [_run_child(code, str(path), str(k)) for k in range(3)]
    for c in children:
        out, err = c.communicate(timeout=60)
        assert c.returncode == 0, err
    assert ModelStore(path).names() == ["m0", "m1", "m2"]


# ---------------------------------------------------------------------------------------- CLI


def test_cli_store_list_show_delete(tmp_path, capsys):
    from artimodel.cli.main import main

    db = str(tmp_path / "m.db")
    assert main(["store", "list", "--store", db]) == 2
    assert "No model store at" in capsys.readouterr().err
    store = ModelStore(db)
    door = make_model("car_door")
    store.put(door)
    store.put(make_model("drawer"))
    assert main(["store", "list", "--store", db, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [m["name"] for m in data["models"]] == ["car_door", "drawer"]
    assert data["models"][0]["joint_types"] == ["revolute"]
    assert main(["store", "list", "--store", f"sqlite:///{db}"]) == 0
    text = capsys.readouterr().out
    assert "car_door" in text and "drawer" in text and "revolute" in text
    # show --json is the model.json itself
    assert main(["store", "show", "--store", db, "--name", "car_door", "--json"]) == 0
    assert ArticulatedModel.from_dict(json.loads(capsys.readouterr().out)) == door
    assert main(["store", "show", "--store", db, "--name", "car_door"]) == 0
    text = capsys.readouterr().out
    assert "joint 0 'hinge': revolute" in text and "limits [0.0, 64.7] deg" in text
    assert main(["store", "show", "--store", db]) == 2
    assert "needs --name NAME" in capsys.readouterr().err
    assert main(["store", "show", "--store", db, "--name", "tap"]) == 2
    assert "it holds 'car_door', 'drawer'" in capsys.readouterr().err
    assert main(["store", "delete", "--store", db, "--name", "drawer", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["deleted"] == "drawer"
    assert ModelStore(db).names() == ["car_door"]
    (tmp_path / "junk.db").write_bytes(b"\x00\x01junk" * 100)
    assert main(["store", "list", "--store", str(tmp_path / "junk.db")]) == 2
    assert "not one" in capsys.readouterr().err
