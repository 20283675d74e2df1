"""Kinematics: node traces, joint number (eq. 3), joint type / axis / limits (eq. 4 and BIC), joint
state from one frame. Pure array functions (no file I/O)."""

from .joint_count import (
    JointCountResult,
    TraceAnalysis,
    analyse_traces,
    dif_cost,
    estimate_joint_count,
    path_score,
)
from .joints import (
    METHODS,
    JointFit,
    estimate_noise,
    fit_joint,
    fit_joint_from_demos,
    fit_joints_from_traces,
    paper_type_rule,
)
from .refine import RefineInfo, refine_joints_from_clouds
from .slip import refit_for_hand_slip
from .state import estimate_joint_state, make_state_reference, pose_points, states_at_times
from .tracking import default_gate, track_nodes
from .visibility import DepthView

__all__ = [
    "JointCountResult",
    "TraceAnalysis",
    "analyse_traces",
    "dif_cost",
    "estimate_joint_count",
    "path_score",
    "METHODS",
    "JointFit",
    "estimate_noise",
    "fit_joint",
    "fit_joint_from_demos",
    "fit_joints_from_traces",
    "paper_type_rule",
    "RefineInfo",
    "refine_joints_from_clouds",
    "refit_for_hand_slip",
    "estimate_joint_state",
    "make_state_reference",
    "pose_points",
    "states_at_times",
    "default_gate",
    "track_nodes",
    "DepthView",
]
