"""DTW (haptics/alignment.py): dtaidistance's C kernel against the numpy dynamic programme."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import HapticsError
from artimodel.haptics.alignment import (
    align_to_reference,
    check_warping_path,
    dtw_path,
    dtw_reference,
    path_cost,
    resample_on_state_grid,
)


def test_dtaidistance_c_library_is_available():
    from dtaidistance import dtw

    assert dtw.try_import_c(verbose=False), "dtaidistance was installed without its C library"


@pytest.mark.parametrize(
    ("n_a", "n_b", "n_dims"), [(1, 1, 1), (1, 7, 3), (40, 55, 1), (120, 90, 3), (60, 60, 4)]
)
def test_dtw_cost_equals_numpy_reference(n_a, n_b, n_dims):
    rng = np.random.default_rng(n_a * 7 + n_b + n_dims)
    a = rng.normal(size=(n_a, n_dims))
    b = rng.normal(size=(n_b, n_dims))
    path, dist = dtw_path(a, b)
    ref_path, ref_dist = dtw_reference(a, b)
    assert abs(dist - ref_dist) <= 1e-9
    check_warping_path(path, n_a, n_b)
    check_warping_path(ref_path, n_a, n_b)
    assert abs(path_cost(a, b, path) - dist) <= 1e-9
    assert abs(path_cost(a, b, ref_path) - ref_dist) <= 1e-9


def test_dtw_identical_series_have_zero_cost_and_diagonal_path():
    a = np.column_stack([np.linspace(0, 1, 30), np.sin(np.linspace(0, 3, 30))])
    path, dist = dtw_path(a, a)
    assert dist == 0.0
    np.testing.assert_array_equal(path, np.column_stack([np.arange(30), np.arange(30)]))


def test_check_warping_path_rejects_bad_paths():
    with pytest.raises(HapticsError, match=r"from \(0, 0\) to \(2, 2\)"):
        check_warping_path([[0, 0], [1, 1]], 3, 3)
    with pytest.raises(HapticsError, match="steps"):
        check_warping_path([[0, 0], [2, 1], [2, 2]], 3, 3)
    with pytest.raises(HapticsError, match="same number of dimensions"):
        dtw_path(np.zeros((4, 2)), np.zeros((4, 3)))


def test_align_to_reference_undoes_a_time_warp():
    t = np.linspace(0, 1, 400)
    state = 0.5 * (1 - np.cos(np.pi * t))  # 0 -> 1
    force = np.column_stack([np.sin(2 * np.pi * state), state, np.zeros_like(t)])
    warped_t = t**1.7  # the same motion, slow at first and fast at the end
    state_w = 0.5 * (1 - np.cos(np.pi * warped_t))
    force_w = np.column_stack([np.sin(2 * np.pi * state_w), state_w, np.zeros_like(t)])
    res = align_to_reference([state, state_w], [force, force_w], reference=0)
    assert res.states.shape == (2, 400) and res.forces.shape == (2, 400, 3)
    assert np.abs(res.states[1] - state).max() < 0.02
    assert np.abs(res.forces[1] - force).max() < 0.1
    check_warping_path(res.paths[1], 400, 400)
    # with three demos the medoid is the middle one
    mid_t = t**1.3
    s_m = 0.5 * (1 - np.cos(np.pi * mid_t))
    f_m = np.column_stack([np.sin(2 * np.pi * s_m), s_m, np.zeros_like(t)])
    res = align_to_reference([state, s_m, state_w], [force, f_m, force_w])
    assert res.reference == 1


def test_resample_on_state_grid_gives_equal_weight():
    grid = np.linspace(0.0, 1.0, 51)
    slow = np.linspace(0.0, 1.0, 5000)
    fast = np.linspace(0.1, 0.9, 300)
    for s in (slow, fast):
        g, f = resample_on_state_grid(s, np.column_stack([3 * s + 1, -s, s * 0]), grid)
        np.testing.assert_allclose(f[:, 0], 3 * g + 1, atol=1e-9)
        assert g.min() >= s.min() - 1e-12 and g.max() <= s.max() + 1e-12
    assert len(resample_on_state_grid(slow, np.zeros((5000, 3)), grid)[0]) == 51
    assert len(resample_on_state_grid(fast, np.zeros((300, 3)), grid)[0]) == 41
    with pytest.raises(HapticsError, match="increasing state grid"):
        resample_on_state_grid(slow, np.zeros((5000, 3)), [1.0])
