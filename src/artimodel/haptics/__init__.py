"""Haptics (paper section 2.3): learn the manipulation force in joint-state space and generalise it.

Demonstrations (handle position + force) are mapped to joint states, split into opening / closing
phases, time-aligned by DTW, and a GMM + GMR per phase gives the force policy (``ForcePolicy``),
which produces a force profile from any current state (``ForcePolicy.profile``) and drives a
simulated or real arm through ``control.PolicyController``.
"""

from .alignment import (
    AlignedPhase,
    align_to_reference,
    check_warping_path,
    dtw_path,
    dtw_reference,
    path_cost,
    resample_on_state_grid,
)
from .control import PolicyController
from .gmr import (
    GaussianMixtureRegression,
    noise_variance,
    select_n_components_bic,
    select_n_components_cp,
)
from .phases import (
    PHASES,
    PhaseSegment,
    joint_acceleration,
    joint_velocity,
    label_phases,
    open_direction,
    split_phases,
)
from .policy import (
    GOALS,
    PROFILE_COLUMNS,
    ForcePolicy,
    PhaseModel,
    Profile,
    demonstration_states,
    fit_force_policy,
    fit_force_policy_from_states,
)

__all__ = [
    "AlignedPhase",
    "align_to_reference",
    "check_warping_path",
    "dtw_path",
    "dtw_reference",
    "path_cost",
    "resample_on_state_grid",
    "PolicyController",
    "GaussianMixtureRegression",
    "select_n_components_bic",
    "select_n_components_cp",
    "noise_variance",
    "PHASES",
    "PhaseSegment",
    "joint_velocity",
    "joint_acceleration",
    "label_phases",
    "open_direction",
    "split_phases",
    "GOALS",
    "PROFILE_COLUMNS",
    "ForcePolicy",
    "PhaseModel",
    "Profile",
    "demonstration_states",
    "fit_force_policy",
    "fit_force_policy_from_states",
]
