"""Paper figures 6-8 (plots/haptics.py): they draw and write files."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from artimodel.haptics.policy import demonstration_states, fit_force_policy  # noqa: E402
from artimodel.haptics.synthetic import door_mechanism, synthetic_demonstrations  # noqa: E402
from artimodel.plots.haptics import plot_force_policy, plot_joint_states, plot_profile  # noqa: E402


def test_figures_6_7_8(tmp_path):
    mech = door_mechanism()
    demos, _ = synthetic_demonstrations(mech, n_demos=3, seed=0)
    policy = fit_force_policy(mech.joint, demos)
    states = demonstration_states(mech.joint, demos)
    f6 = plot_joint_states([d.t for d in demos], states, path=tmp_path / "fig6.png")
    f7 = plot_force_policy(policy, states, [d.force for d in demos], path=tmp_path / "fig7.png")
    f8 = plot_profile(policy.profile(np.deg2rad(8.0)), path=tmp_path / "fig8.png")
    for name, fig, n_axes in (("fig6", f6, 1), ("fig7", f7, 4), ("fig8", f8, 3)):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
        assert len(fig.axes) == n_axes
    # Fig. 6 shows angles in degrees, Fig. 8 starts at 8 degrees
    assert f6.axes[0].get_lines()[0].get_ydata().max() > 60.0
    assert f8.axes[0].get_lines()[0].get_ydata()[0] == pytest.approx(8.0)
