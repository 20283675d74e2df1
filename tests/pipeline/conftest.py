"""Shared fixtures: one small simulated car-door recording and its model for the pipeline tests."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def car_door_recording(tmp_path_factory):
    pytest.importorskip(
        "pybullet", reason="the simulator needs pybullet (pip install 'artimodel[sim]')"
    )
    from artimodel.io import load_recording
    from artimodel.sim import simulate_recording

    out = tmp_path_factory.mktemp("pipeline") / "car_door"
    return load_recording(simulate_recording("car_door", out, frames=14, demos=3, seed=3))


@pytest.fixture(scope="session")
def car_door_model(car_door_recording):
    from artimodel.pipeline import build_model

    return build_model(car_door_recording)
