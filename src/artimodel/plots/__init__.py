"""The paper's figures (matplotlib, Agg backend; importing this package does not import pyplot
until a plot function runs).

    Fig. 3 / 5 (a-c)  plot_skeleton_panels   (vision)
    Fig. 4 / 5 (d)    plot_node_traces, plot_dif, plot_joint_count   (kinematics)
    Fig. 6            plot_joint_states      (haptics)
    Fig. 7            plot_force_policy      (haptics)
    Fig. 8            plot_profile           (haptics)
"""

from .haptics import plot_force_policy, plot_joint_states, plot_profile
from .kinematics import plot_dif, plot_joint_count, plot_node_traces
from .vision import plot_skeleton_panels

__all__ = [
    "plot_skeleton_panels",
    "plot_node_traces",
    "plot_dif",
    "plot_joint_count",
    "plot_joint_states",
    "plot_force_policy",
    "plot_profile",
]
