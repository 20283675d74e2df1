"""The kinematics figures render (Agg) and write files."""

from __future__ import annotations

import numpy as np
import pytest
from _kinsynth import two_link_traces

pytest.importorskip("matplotlib")

from artimodel.kinematics import estimate_joint_count  # noqa: E402
from artimodel.plots.kinematics import plot_dif, plot_joint_count, plot_node_traces  # noqa: E402


def test_figures_written(tmp_path):
    traces, _, _ = two_link_traces(np.random.default_rng(0), n_frames=12, noise_m=0.001)
    traces[3, 2] = np.nan
    res = estimate_joint_count(traces)
    edges = [[0, 1], [1, 3], [3, 4], [0, 2]]
    fig = plot_node_traces(traces, edges=edges, path=tmp_path / "traces.png")
    assert len(fig.axes[0].lines) >= 5
    plot_dif(res.dif, path=tmp_path / "dif.png")
    fig = plot_joint_count(traces, res, edges=edges, path=tmp_path / "count.png")
    assert "multi-joint" in fig._suptitle.get_text()
    for name in ("traces.png", "dif.png", "count.png"):
        assert (tmp_path / name).stat().st_size > 1000
    import matplotlib.pyplot as plt

    plt.close("all")
