"""Phase split (haptics/phases.py): opening / closing by the sign of ds/dt with hysteresis."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import HapticsError
from artimodel.haptics.phases import (
    joint_acceleration,
    joint_velocity,
    label_phases,
    open_direction,
    split_phases,
)
from artimodel.haptics.synthetic import open_close_trajectory


@pytest.mark.parametrize("sign", [1, -1])
def test_split_at_the_turn_without_pause(sign):
    rng = np.random.default_rng(0)
    t, s, _, _ = open_close_trajectory(1.2, 1.5, 2.0, rest_s=0.3)
    s = sign * s + rng.normal(0.0, 0.003, len(s))  # noise far above the per-sample step
    turn = int(np.argmax(sign * s))
    segs = split_phases(s)
    assert [g.phase for g in segs] == ["open", "close"]
    assert abs(segs[0].stop - turn) <= 25  # within 25 ms of the true turn
    assert segs[1].start == segs[0].stop
    # rest before and after the motion is neither phase
    assert segs[0].start >= 200 and segs[1].stop <= len(s) - 200
    labels = label_phases(s)
    assert set(np.unique(labels[:200])) == {0}
    flips = np.count_nonzero(np.diff(labels[segs[0].start : segs[1].stop]))
    assert flips == 1  # no chatter


def test_several_cycles_and_direction():
    t = np.linspace(0, 4 * np.pi, 4000)
    s = 0.5 * (1 - np.cos(t))  # two open-close cycles
    segs = split_phases(s)
    assert [g.phase for g in segs] == ["open", "close", "open", "close"]
    assert open_direction([s]) == 1 and open_direction([-s]) == -1
    assert [g.phase for g in split_phases(-s, direction=-1)] == ["open", "close", "open", "close"]


def test_no_motion_is_an_error():
    with pytest.raises(HapticsError, match="no motion"):
        label_phases(np.full(100, 0.3))
    with pytest.raises(HapticsError, match="finite joint states"):
        label_phases([0.0, np.nan, 1.0])


def test_joint_velocity_of_a_sine():
    t = np.arange(0, 2, 1e-3)
    v = joint_velocity(t, np.sin(3 * t))
    np.testing.assert_allclose(v[100:-100], 3 * np.cos(3 * t[100:-100]), atol=5e-3)


def test_joint_acceleration_of_a_noisy_open_close_motion():
    """Min-jerk open-close (the demonstrations' profile) with 1e-4 rad state noise: the
    acceleration within 2 % rms of its peak; the 0.1 s window smooths the jerk steps at the
    start, the turn and the stop by less than 10 %."""
    t, s, _, dds = open_close_trajectory(1.0, 1.6, 1.8, 1000.0, start=0.0, rest_s=0.15)
    noisy = s + np.random.default_rng(0).normal(0.0, 1e-4, s.shape)
    a = joint_acceleration(t, noisy)
    peak = np.abs(dds).max()
    err = np.abs(a - dds)[100:-100]
    assert np.sqrt(np.mean(err**2)) <= 0.02 * peak
    assert np.median(err) <= 0.01 * peak and err.max() <= 0.1 * peak, err.max() / peak
    with pytest.raises(HapticsError, match="times"):
        joint_acceleration(t[:-1], s)
