"""Force policy f of eq. (1): the force to apply on the object as a function of the joint state, one
Gaussian Mixture Regression per task phase (paper section 2.3), and its generalisation to a new task
from the current joint state (paper section 3, Fig. 8).

Learning pipeline (:func:`fit_force_policy`):

1. the joint state of every demonstration sample, ``geometry.joint_state_from_points`` (angle for a
   revolute joint, opening for a prismatic one), measured from the joint's reference point;
2. opening / closing segments by the sign of the joint velocity with hysteresis (``phases``);
3. per phase, DTW alignment of the demonstrations onto their medoid (``alignment``) and resampling
   of each aligned demonstration on a uniform state grid, so that every demonstration weighs the
   same;
4. per phase, a GMM by EM with the component count chosen by Mallows' Cp of the GMR mean (the
   in-sample risk of the predicted force, ``gmr.select_n_components_cp``; BIC of the joint
   density, the former rule, is ``selection="bic"``), and GMR (``gmr``).

With ``velocity_input=True`` (beyond the paper) the input is the pair (state, joint velocity): the
force a door needs depends on how fast it is moved (viscous damping, inertia), and demonstrations
move at different speeds, so a function of the state alone can only give their average. Step 3 then
skips DTW (which averages exactly those timing differences away) and resamples state, force and
velocity on the state grid. A query without a velocity conditions on the state alone, through the
mixture's exact marginal over (state, force): the force averaged over the demonstrated speeds.

With ``acceleration_input=True`` as well, the input is (state, velocity, acceleration): the force a
rigid body needs is linear in its acceleration (inertia, ``M(s) s''``), which a function of
(state, velocity) can only guess from the shape of the demonstrations' speed profiles (and not at
all where two demonstrations pass the same state at the same speed but accelerating differently,
as after turns at different states). Queries without the acceleration use the exact marginal
over (state, velocity, force), so a controller that gives only the state and velocity gets the
same kind of model as with ``velocity_input`` alone.

Forces are those of the demonstration files: the force on the object (handle), world frame, [N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import HapticsError, ModelFormatError
from ..progress import ProgressFn, report
from .alignment import align_to_reference, resample_on_state_grid
from .gmr import GaussianMixtureRegression
from .phases import PHASES, joint_acceleration, joint_velocity, open_direction, split_phases

__all__ = [
    "PhaseModel",
    "ForcePolicy",
    "Profile",
    "PROFILE_COLUMNS",
    "GOALS",
    "fit_force_policy",
    "fit_force_policy_from_states",
    "demonstration_states",
    "despike_forces",
]

#: Goals understood by :meth:`ForcePolicy.profile`.
GOALS = ("open-close", "open", "close")

#: Column names of :meth:`Profile.to_table` (phase: +1 opening, -1 closing).
PROFILE_COLUMNS = (
    "state",
    "phase",
    "fx",
    "fy",
    "fz",
    "cov_xx",
    "cov_xy",
    "cov_xz",
    "cov_yy",
    "cov_yz",
    "cov_zz",
)


def _floats(x: Any) -> Any:
    """Nested lists of Python floats (exact JSON round trip)."""
    return np.asarray(x, dtype=np.float64).tolist()


def _check_range(r: ArrayLike, what: str) -> NDArray[np.float64]:
    r = np.asarray(r, dtype=np.float64).reshape(-1)
    if r.shape != (2,) or not r[0] <= r[1]:
        raise HapticsError(f"Expected a {what} [lo, hi], got {r.tolist()}")
    return r


@dataclass(eq=False)
class PhaseModel:
    """The Gaussian mixture of one phase over (state, fx, fy, fz), (state, velocity, fx, fy, fz)
    when ``velocity_range`` is set, or (state, velocity, acceleration, fx, fy, fz) when
    ``acceleration_range`` is set too.

    Attributes
    ----------
    priors : ndarray, shape (n_components,)
    means : ndarray, shape (n_components, n_in + 3)
    covariances : ndarray, shape (n_components, n_in + 3, n_in + 3)
    state_range : ndarray, shape (2,)
        Demonstrated states of the phase [lo, hi].
    velocity_range : ndarray, shape (2,), or None
        Demonstrated joint velocities of the phase [lo, hi] [state unit / s]; None for a policy
        of the state alone (n_in = 1).
    acceleration_range : ndarray, shape (2,), or None
        Demonstrated joint accelerations [lo, hi] [state unit / s^2] of a policy of (state,
        velocity, acceleration) (n_in = 3); needs ``velocity_range``.
    """

    priors: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]
    state_range: NDArray[np.float64]
    velocity_range: NDArray[np.float64] | None = None
    acceleration_range: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        self.priors = np.asarray(self.priors, dtype=np.float64).reshape(-1)
        self.means = np.asarray(self.means, dtype=np.float64)
        self.covariances = np.asarray(self.covariances, dtype=np.float64)
        self.state_range = _check_range(self.state_range, "phase state_range")
        if self.velocity_range is not None:
            self.velocity_range = _check_range(self.velocity_range, "phase velocity_range")
        if self.acceleration_range is not None:
            if self.velocity_range is None:
                raise HapticsError(
                    "Expected a velocity_range with the acceleration_range (the inputs are state, "
                    "velocity, acceleration)"
                )
            self.acceleration_range = _check_range(
                self.acceleration_range, "phase acceleration_range"
            )
        if self.means.ndim != 2 or self.means.shape[1] != self.n_inputs + 3:
            names = ("state", "state, velocity", "state, velocity, acceleration")
            raise HapticsError(
                f"Expected means of shape (n_components, {self.n_inputs + 3}) for a mixture over "
                f"({names[self.n_inputs - 1]}, fx, fy, fz), got {self.means.shape}; a velocity-"
                "conditioned phase needs its velocity_range (and acceleration_range)"
            )
        self._gmr: dict[tuple[str, bool], GaussianMixtureRegression] = {}

    @property
    def n_inputs(self) -> int:
        """1 (state), 2 (state, velocity) or 3 (state, velocity, acceleration)."""
        return 1 + (self.velocity_range is not None) + (self.acceleration_range is not None)

    def input_range(self) -> NDArray[np.float64]:
        """Demonstrated input ranges, shape (n_inputs, 2)."""
        rows = [self.state_range, self.velocity_range, self.acceleration_range]
        return np.vstack([r for r in rows if r is not None])

    def regressor(
        self,
        covariance_type: str = "mixture",
        with_velocity: bool = False,
        with_acceleration: bool = False,
    ) -> GaussianMixtureRegression:
        """The fitted GMR (clamping inputs to the demonstrated ranges), built once.

        ``with_velocity=False`` conditions on the state alone: for a mixture over (state,
        velocity, force) that is the GMR of its exact marginal over (state, force) (same priors,
        the velocity row and column dropped), i.e. the force averaged over the demonstrated
        speeds, the paper's f(s). ``with_velocity=True`` (velocity-conditioned models only)
        conditions on both. ``with_acceleration=True`` (with the velocity; acceleration-
        conditioned models only) conditions on (state, velocity, acceleration); without it, such
        a model uses its exact marginal over the other inputs and the force.
        """
        if with_velocity and self.n_inputs == 1:
            raise HapticsError("Expected a velocity-conditioned phase model to query a velocity")
        if with_acceleration and (self.n_inputs < 3 or not with_velocity):
            raise HapticsError(
                "Expected an acceleration-conditioned phase model and a velocity to query an "
                "acceleration"
            )
        key = (covariance_type, bool(with_velocity), bool(with_acceleration))
        if key not in self._gmr:
            means, covs, n_in = self.means, self.covariances, self.n_inputs
            inputs = [0] + ([1] if with_velocity else []) + ([2] if with_acceleration else [])
            if len(inputs) < n_in:  # exact marginal: drop the unused inputs' rows and columns
                keep = np.r_[inputs, n_in : means.shape[1]]
                means, covs = means[:, keep], covs[:, keep][:, :, keep]
            self._gmr[key] = GaussianMixtureRegression.from_params(
                self.priors,
                means,
                covs,
                state_range=self.input_range()[inputs],
                n_features_in=len(inputs),
                covariance_type=covariance_type,
                out_of_range="clamp",
            )
        return self._gmr[key]

    @classmethod
    def from_regressor(cls, est: GaussianMixtureRegression) -> PhaseModel:
        if est.n_features_in_ not in (1, 2, 3):
            raise HapticsError(
                f"Expected a regressor of the state (1 input), of the state and velocity (2) or "
                f"of the state, velocity and acceleration (3), got {est.n_features_in_} inputs"
            )
        vel = est.state_range_[1] if est.n_features_in_ >= 2 else None
        acc = est.state_range_[2] if est.n_features_in_ == 3 else None
        return cls(est.priors_, est.means_, est.covariances_, est.state_range_[0], vel, acc)

    def to_dict(self) -> dict[str, Any]:
        d = {
            "priors": _floats(self.priors),
            "means": _floats(self.means),
            "covariances": _floats(self.covariances),
            "state_range": _floats(self.state_range),
        }
        if self.velocity_range is not None:
            d["velocity_range"] = _floats(self.velocity_range)
        if self.acceleration_range is not None:
            d["acceleration_range"] = _floats(self.acceleration_range)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "force_policy phase") -> PhaseModel:
        if not isinstance(d, dict):
            raise ModelFormatError(f"Expected {where} to be a JSON object, got {type(d).__name__}")
        missing = [k for k in ("priors", "means", "covariances", "state_range") if k not in d]
        if missing:
            raise ModelFormatError(f"Expected fields {missing} in {where}, found only {sorted(d)}")
        try:
            m = cls(
                d["priors"],
                d["means"],
                d["covariances"],
                d["state_range"],
                d.get("velocity_range"),
                d.get("acceleration_range"),
            )
            m.regressor()  # validates shapes and positive definiteness
        except (HapticsError, ValueError) as exc:
            raise ModelFormatError(f"Invalid {where}: {exc}") from exc
        return m


@dataclass(eq=False)
class Profile:
    """A force profile for a task: states visited in order and the force to apply at each.

    Attributes
    ----------
    states : ndarray, shape (n_points,)
        Joint states, from the current state to the goal [rad or m].
    forces : ndarray, shape (n_points, 3)
        Expected force on the object, world frame [N].
    covariances : ndarray, shape (n_points, 3, 3)
        Its covariance [N^2].
    phases : ndarray, shape (n_points,), str
        "open" or "close" per point.
    unit : str
    """

    states: NDArray[np.float64]
    forces: NDArray[np.float64]
    covariances: NDArray[np.float64]
    phases: NDArray[np.str_]
    unit: str = "rad"

    def __len__(self) -> int:
        return len(self.states)

    def to_table(self) -> tuple[list[str], NDArray[np.float64]]:
        """Columns :data:`PROFILE_COLUMNS` and the table, shape (n_points, 11)."""
        iu = np.triu_indices(3)
        phase = np.where(self.phases == "open", 1.0, -1.0)
        tab = np.column_stack([self.states, phase, self.forces, self.covariances[:, iu[0], iu[1]]])
        return list(PROFILE_COLUMNS), tab


def _check_phase(phase: str, phases: dict[str, PhaseModel]) -> PhaseModel:
    if phase not in phases:
        raise HapticsError(f"Expected phase one of {sorted(phases)}, got {phase!r}")
    return phases[phase]


@dataclass(eq=False)
class ForcePolicy:
    """Force policy f: per phase, the force on the object as a function of the state of one joint.

    Attributes
    ----------
    phases : dict of str -> PhaseModel
        "open" and "close".
    joint : int
        Index of the joint (in ArticulatedModel.joints) whose state is the input.
    unit : str
        "rad" or "m".
    state_range : ndarray, shape (2,)
        Demonstrated states [lo, hi].
    open_sign : int
        +1 when opening increases the state, -1 when it decreases it.
    covariance_type : {"mixture", "paper"}
        Form of the predicted covariance (``artimodel.haptics.gmr``).
    info : dict
        Plain-JSON facts about the fit (number of demonstrations, components per phase, ...).
    """

    phases: dict[str, PhaseModel]
    joint: int = 0
    unit: str = "rad"
    state_range: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    open_sign: int = 1
    covariance_type: str = "mixture"
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.state_range = np.asarray(self.state_range, dtype=np.float64).reshape(-1)
        if self.state_range.shape != (2,) or not self.state_range[0] <= self.state_range[1]:
            raise HapticsError(f"Expected state_range [lo, hi], got {self.state_range.tolist()}")
        if self.open_sign not in (1, -1):
            raise HapticsError(f"Expected open_sign +1 or -1, got {self.open_sign!r}")
        if self.unit not in ("rad", "m"):
            raise HapticsError(f"Expected unit 'rad' or 'm', got {self.unit!r}")
        missing = [p for p in PHASES if p not in self.phases]
        if missing:
            raise HapticsError(f"Expected a model for the phases {list(PHASES)}, missing {missing}")

    # -- states of the task ---------------------------------------------------------------------
    @property
    def open_state(self) -> float:
        """Most open demonstrated state (the open limit)."""
        return float(self.state_range[1] if self.open_sign > 0 else self.state_range[0])

    @property
    def closed_state(self) -> float:
        """Closed demonstrated state."""
        return float(self.state_range[0] if self.open_sign > 0 else self.state_range[1])

    # -- prediction -----------------------------------------------------------------------------
    @property
    def velocity_input(self) -> bool:
        """Whether the force depends on the joint velocity as well as on the state."""
        return any(m.n_inputs >= 2 for m in self.phases.values())

    @property
    def acceleration_input(self) -> bool:
        """Whether the force depends on the joint acceleration too (state, velocity,
        acceleration)."""
        return any(m.n_inputs == 3 for m in self.phases.values())

    def phase_sign(self, phase: str) -> int:
        """Sign of the joint velocity in a phase: +open_sign opening, -open_sign closing."""
        return self.open_sign if phase == "open" else -self.open_sign

    def _query(
        self,
        phase: str,
        states: ArrayLike,
        velocities: ArrayLike | None,
        accelerations: ArrayLike | None = None,
    ):
        """The regressor and its inputs: (state, velocity[, acceleration]) when they are given
        to a model conditioned on them, else the state alone."""
        m = _check_phase(phase, self.phases)
        s = np.asarray(states, dtype=np.float64).reshape(-1)
        if accelerations is not None and velocities is None:
            raise HapticsError(
                "Expected a joint velocity with the joint acceleration (the model's inputs are "
                "state, velocity, acceleration)"
            )
        if velocities is None or m.n_inputs == 1:
            return m.regressor(self.covariance_type), s
        v = np.broadcast_to(np.asarray(velocities, dtype=np.float64).reshape(-1), s.shape)
        if not np.all(np.isfinite(v)):
            raise HapticsError("Expected finite joint velocities, got NaN/Inf")
        if accelerations is None or m.n_inputs < 3:
            return m.regressor(self.covariance_type, with_velocity=True), np.column_stack([s, v])
        a = np.broadcast_to(np.asarray(accelerations, dtype=np.float64).reshape(-1), s.shape)
        if not np.all(np.isfinite(a)):
            raise HapticsError("Expected finite joint accelerations, got NaN/Inf")
        est = m.regressor(self.covariance_type, with_velocity=True, with_acceleration=True)
        return est, np.column_stack([s, v, a])

    def predict(
        self,
        state: float,
        phase: str,
        velocity: float | None = None,
        acceleration: float | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Expected force on the object at one joint state.

        Parameters
        ----------
        state : float
            Joint state [rad or m]; clamped to the phase's demonstrated range.
        phase : {"open", "close"}
        velocity : float, optional
            Joint velocity [state unit / s] for a velocity-conditioned policy (clamped to the
            demonstrated velocities). Without it (or for a policy of the state alone) the force
            is the one averaged over the demonstrated speeds at that state.
        acceleration : float, optional
            Joint acceleration [state unit / s^2] for an acceleration-conditioned policy (with
            the velocity; clamped to the demonstrated accelerations); without it such a policy
            averages over the demonstrated accelerations.

        Returns
        -------
        mean : ndarray, shape (3,)
            World frame [N].
        cov : ndarray, shape (3, 3)
        """
        if not math.isfinite(float(state)):
            raise HapticsError(f"Expected a finite joint state, got {state!r}")
        est, x = self._query(
            phase,
            [float(state)],
            None if velocity is None else [float(velocity)],
            None if acceleration is None else [float(acceleration)],
        )
        mean, cov = est.predict(x, return_cov=True)
        return mean[0], cov[0]

    def predict_batch(
        self,
        states: ArrayLike,
        phase: str,
        velocities: ArrayLike | None = None,
        accelerations: ArrayLike | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Expected forces at many states of one phase.

        Parameters
        ----------
        states : array-like, shape (n_points,)
        phase : {"open", "close"}
        velocities : array-like, shape (n_points,) or scalar, optional
            Joint velocities for a velocity-conditioned policy (see :meth:`predict`).
        accelerations : array-like, shape (n_points,) or scalar, optional
            Joint accelerations for an acceleration-conditioned policy (with the velocities).

        Returns
        -------
        means : ndarray, shape (n_points, 3)
        covs : ndarray, shape (n_points, 3, 3)
        """
        est, x = self._query(phase, states, velocities, accelerations)
        return est.predict(x, return_cov=True)

    def profile(
        self,
        current_state: float,
        goal: str = "open-close",
        n_points: int = 200,
        open_state: float | None = None,
        closed_state: float | None = None,
        speed: float | None = None,
    ) -> Profile:
        """Generalise the policy to a task that starts at ``current_state`` (paper Fig. 8).

        ``"open-close"``: from the current state to the open limit (phase "open"), then back to the
        closed state (phase "close"); ``"open"`` / ``"close"``: only that leg. The points are spread
        over the legs in proportion to their length in state.

        Parameters
        ----------
        current_state : float
            Current joint state [rad or m] (e.g. from ``kinematics.state``); clamped to the
            demonstrated range.
        goal : {"open-close", "open", "close"}
        n_points : int
            Total number of points (>= 2 per leg).
        open_state, closed_state : float, optional
            Ends of the task (e.g. the joint's limits); default the demonstrated range. Beyond the
            demonstrated range the force is that of its nearest end.
        speed : float, optional
            Joint speed the task will be carried out at [state unit / s], for a
            velocity-conditioned policy (default: the force averaged over the demonstrated
            speeds); ignored by a policy of the state alone.

        Returns
        -------
        Profile
        """
        if goal not in GOALS:
            raise HapticsError(f"Expected goal one of {GOALS}, got {goal!r}")
        if not math.isfinite(float(current_state)):
            raise HapticsError(f"Expected a finite current joint state, got {current_state!r}")
        if int(n_points) < 4:
            raise HapticsError(f"Expected n_points >= 4, got {n_points!r}")
        if speed is not None and not (math.isfinite(float(speed)) and float(speed) > 0):
            raise HapticsError(f"Expected a positive finite speed, got {speed!r}")
        s_open = self.open_state if open_state is None else float(open_state)
        s_closed = self.closed_state if closed_state is None else float(closed_state)
        s0 = float(np.clip(current_state, min(s_open, s_closed), max(s_open, s_closed)))
        legs: list[tuple[str, float, float]] = []
        if goal in ("open-close", "open"):
            legs.append(("open", s0, s_open))
        if goal == "open-close":
            legs.append(("close", s_open, s_closed))
        if goal == "close":
            legs.append(("close", s0, s_closed))
        lengths = np.array([abs(b - a) for _, a, b in legs])
        total = float(lengths.sum())
        n = int(n_points)
        if total <= 0:
            counts = np.full(len(legs), n // len(legs))
        else:
            counts = np.maximum(2, np.round(n * lengths / total).astype(int))
        counts[-1] = max(2, n - int(counts[:-1].sum()))
        S, F, C, P = [], [], [], []
        for (phase, a, b), c in zip(legs, counts, strict=False):
            s = np.linspace(a, b, int(c))
            v = None if speed is None else self.phase_sign(phase) * float(speed)
            m, cov = self.predict_batch(s, phase, v)
            S.append(s)
            F.append(m)
            C.append(cov)
            P.append(np.full(len(s), phase))
        return Profile(
            states=np.concatenate(S),
            forces=np.concatenate(F),
            covariances=np.concatenate(C),
            phases=np.concatenate(P),
            unit=self.unit,
        )

    # -- serialisation --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "joint": int(self.joint),
            "unit": self.unit,
            "state_range": _floats(self.state_range),
            "open_sign": int(self.open_sign),
            "covariance_type": self.covariance_type,
            "phases": {name: self.phases[name].to_dict() for name in self.phases},
            "info": dict(self.info),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ForcePolicy:
        if not isinstance(d, dict):
            raise ModelFormatError(
                f"Expected force_policy to be a JSON object, got {type(d).__name__}"
            )
        if "phases" not in d or not isinstance(d["phases"], dict):
            raise ModelFormatError(
                f"Expected a 'phases' object in force_policy, found only {sorted(d)}"
            )
        phases = {
            name: PhaseModel.from_dict(pd, f"force_policy phase '{name}'")
            for name, pd in d["phases"].items()
        }
        lo = min(float(p.state_range[0]) for p in phases.values()) if phases else 0.0
        hi = max(float(p.state_range[1]) for p in phases.values()) if phases else 0.0
        try:
            return cls(
                phases=phases,
                joint=int(d.get("joint", 0)),
                unit=d.get("unit", "rad"),
                state_range=d.get("state_range", [lo, hi]),
                open_sign=int(d.get("open_sign", 1)),
                covariance_type=d.get("covariance_type", "mixture"),
                info=dict(d.get("info", {})),
            )
        except HapticsError as exc:
            raise ModelFormatError(f"Invalid force_policy: {exc}") from exc

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ForcePolicy):
            return NotImplemented
        return self.to_dict() == other.to_dict()


# ---------------------------------------------------------------------------------------------
# fitting


def _check_demo_arrays(
    states_list: list[ArrayLike], forces_list: list[ArrayLike]
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    if not isinstance(states_list, (list, tuple)) or not isinstance(forces_list, (list, tuple)):
        raise HapticsError("Expected lists of per-demonstration state and force arrays")
    if len(states_list) != len(forces_list):
        raise HapticsError(
            f"Expected one force array per state array, got {len(states_list)} state and "
            f"{len(forces_list)} force arrays"
        )
    if len(states_list) < 2:
        raise HapticsError(
            f"Expected at least 2 demonstrations to learn a force policy, got {len(states_list)}; "
            "the policy is an average over demonstrations: record more of them"
        )
    S, F = [], []
    for k, (s, f) in enumerate(zip(states_list, forces_list, strict=False)):
        s = np.asarray(s, dtype=np.float64)
        if s.ndim == 2 and s.shape[1] == 1:
            s = s[:, 0]
        f = np.asarray(f, dtype=np.float64)
        if s.ndim != 1:
            raise HapticsError(
                f"Expected states of demonstration {k} with shape (n_samples,), got {s.shape}"
            )
        if f.ndim != 2 or f.shape != (len(s), 3):
            raise HapticsError(
                f"Expected forces of demonstration {k} with shape ({len(s)}, 3) (fx, fy, fz per "
                f"state sample), got {f.shape}"
            )
        for name, arr in (("states", s), ("forces", f)):
            bad = ~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)
            if bad.any():
                raise HapticsError(
                    f"Expected finite {name} in demonstration {k}, got NaN/Inf in {int(bad.sum())} "
                    f"samples (first at sample {int(np.flatnonzero(bad)[0])}); drop or interpolate "
                    "those samples"
                )
        S.append(s)
        F.append(f)
    spans = [float(s.max() - s.min()) if len(s) else 0.0 for s in S]
    scale = max(max(spans), 1e-12)
    still = [k for k, sp in enumerate(spans) if sp <= 1e-3 * scale or sp <= 1e-9]
    if len(still) == len(S):
        raise HapticsError(
            "Expected the joint to move in the demonstrations, got no motion in any of them "
            f"(state spans {spans}); check that the joint model belongs to these demonstrations"
        )
    if still:
        raise HapticsError(
            f"Expected the joint to move in every demonstration, got no motion in demonstration(s) "
            f"{still}; drop them"
        )
    return S, F


def despike_forces(
    forces: ArrayLike, threshold: float = 8.0, window: int = 51
) -> tuple[NDArray[np.float64], int]:
    """Replace force spikes by a running median (a Hampel filter).

    Parameters
    ----------
    forces : array-like, shape (n_samples, n_out)
    threshold : float
        In robust standard deviations (1.4826 x the median absolute residual, per column).
    window : int
        Running-median window [samples], odd.

    Returns
    -------
    forces : ndarray, shape (n_samples, n_out)
    n_replaced : int
        Number of samples changed.
    """
    from scipy.ndimage import median_filter

    f = np.asarray(forces, dtype=np.float64)
    if len(f) < window:
        return f.copy(), 0
    med = median_filter(f, size=(int(window) | 1, 1), mode="nearest")
    res = f - med
    sigma = 1.4826 * np.median(np.abs(res), axis=0)
    sigma = np.where(sigma > 1e-12, sigma, np.inf)
    bad = np.any(np.abs(res) > threshold * sigma, axis=1)
    out = f.copy()
    out[bad] = med[bad]
    return out, int(bad.sum())


def fit_force_policy_from_states(
    states_list: list[ArrayLike],
    forces_list: list[ArrayLike],
    unit: str = "rad",
    joint: int = 0,
    align: bool = True,
    n_grid: int = 200,
    n_components: int | None = None,
    max_components: int = 40,
    selection: str = "cp",
    reg_covar: float = 1e-6,
    n_init: int = 3,
    hysteresis: float | None = None,
    covariance_type: str = "mixture",
    random_state: int | None = 0,
    times_list: list[ArrayLike] | None = None,
    despike: float | None = 8.0,
    velocity_input: bool = False,
    acceleration_input: bool = False,
    progress: ProgressFn | None = None,
) -> ForcePolicy:
    """Learn a force policy from per-demonstration joint states and forces.

    Parameters
    ----------
    states_list : list of array-like, each shape (n_samples_k,)
        Joint state of every sample of every demonstration [rad or m].
    forces_list : list of array-like, each shape (n_samples_k, 3)
        Force on the object, world frame [N].
    unit : {"rad", "m"}
    joint : int
        Index of the joint, stored in the policy.
    align : bool
        DTW-align each phase's demonstrations onto their medoid first (the paper's step).
    n_grid : int
        Points of the uniform state grid of each phase (0: no resampling; all samples are used).
    n_components : int or None
        Gaussians per phase; None chooses by ``selection``.
    selection : {"cp", "bic"}
        Component count selection of each phase's mixture (:class:`GaussianMixtureRegression`):
        Mallows' Cp of the GMR mean on the phase's samples (the demonstrations' state grids in
        order; the noise variance measured from their second differences), or BIC of the joint
        density on a subsample.
    max_components, reg_covar, n_init, covariance_type, random_state
        Passed to :class:`GaussianMixtureRegression`.
    hysteresis : float, optional
        Phase turn detection threshold (``phases.label_phases``).
    times_list : list of array-like, each shape (n_samples_k,), optional
        Sample times [s]; when given, the median demonstrated speed of each phase is stored in
        ``info`` ("open_speed", "close_speed"), which the controller uses as its nominal speed.
    despike : float or None
        Force samples further than ``despike`` robust standard deviations (1.4826 MAD of the
        residual) from a 51-sample running median are replaced by that median before learning
        (sensor spikes, impacts); None keeps every sample.
    velocity_input : bool
        Learn the force as a function of (state, joint velocity) instead of the state alone (see
        the module docstring; needs ``times_list``; ``align`` is then not used).
    acceleration_input : bool
        With ``velocity_input``: learn the force as a function of (state, velocity,
        acceleration), the acceleration from a local quadratic fit of the state
        (``phases.joint_acceleration``); see the module docstring.
    progress : callable, optional

    Returns
    -------
    ForcePolicy
    """
    S, F = _check_demo_arrays(states_list, forces_list)
    n_spikes = 0
    if despike is not None:
        F2 = []
        for f in F:
            f, n = despike_forces(f, despike)
            F2.append(f)
            n_spikes += n
        F = F2
    sign = open_direction(S)
    segs: dict[str, list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = {p: [] for p in PHASES}
    speeds: dict[str, list[float]] = {p: [] for p in PHASES}
    if times_list is not None and len(times_list) != len(S):
        raise HapticsError(f"Expected {len(S)} time arrays, got {len(times_list)}")
    if acceleration_input and not velocity_input:
        raise HapticsError(
            "Expected velocity_input=True with acceleration_input=True (the inputs are state, "
            "velocity, acceleration)"
        )
    if velocity_input and times_list is None:
        raise HapticsError(
            "Expected times_list with velocity_input=True (the joint velocity is computed from "
            "the sample times); pass the demonstrations' times or velocity_input=False"
        )
    for k, s in enumerate(S):
        v = acc = None
        if times_list is not None:
            tk = np.asarray(times_list[k], dtype=np.float64).reshape(-1)
            if len(tk) != len(s):
                raise HapticsError(f"Expected {len(s)} times in demonstration {k}, got {len(tk)}")
            v = joint_velocity(tk, s)
            acc = joint_acceleration(tk, s) if acceleration_input else None
        for seg in split_phases(s, hysteresis=hysteresis, direction=sign, demo=k):
            f = F[k][seg.slice]
            if velocity_input:  # carried as 4th (5th) columns through the grid resampling
                f = np.column_stack([f, v[seg.slice]])
                if acc is not None:
                    f = np.column_stack([f, acc[seg.slice]])
            segs[seg.phase].append((s[seg.slice], f))
            if v is not None:
                speeds[seg.phase].append(float(np.median(np.abs(v[seg.slice]))))
    for phase in PHASES:
        if not segs[phase]:
            raise HapticsError(
                f"Expected an '{phase}' phase in the demonstrations, found none; every "
                "demonstration must open and then close the object"
            )
    models: dict[str, PhaseModel] = {}
    info: dict[str, Any] = {
        "n_demos": len(S),
        "align": bool(align),
        "n_grid": int(n_grid),
        "n_despiked": int(n_spikes),
    }
    for pi, phase in enumerate(PHASES):
        report(progress, f"force policy: {phase}", pi / len(PHASES))
        pairs = segs[phase]
        if align and not velocity_input and len(pairs) >= 2:
            aligned = align_to_reference([p[0] for p in pairs], [p[1] for p in pairs])
            pairs = [(aligned.states[k], aligned.forces[k]) for k in range(len(pairs))]
        if n_grid:
            lo = min(float(p[0].min()) for p in pairs)
            hi = max(float(p[0].max()) for p in pairs)
            grid = np.linspace(lo, hi, int(n_grid))
            pairs = [resample_on_state_grid(s, f, grid) for s, f in pairs]
        Xs = [p[0] if not velocity_input else np.column_stack([p[0], p[1][:, 3:]]) for p in pairs]
        Ys = [p[1][:, :3] for p in pairs]
        X, Y = np.concatenate(Xs), np.concatenate(Ys)
        est = GaussianMixtureRegression(
            n_components=n_components,
            max_components=max_components,
            reg_covar=reg_covar,
            n_init=n_init,
            covariance_type=covariance_type,
            selection=selection,
            random_state=random_state,
        ).fit(X, Y)
        models[phase] = PhaseModel.from_regressor(est)
        info[f"{phase}_n_components"] = int(est.n_components_)
        info[f"{phase}_n_segments"] = len(segs[phase])
        if speeds[phase]:
            info[f"{phase}_speed"] = float(np.median(speeds[phase]))
    report(progress, "force policy", 1.0)
    lo = min(float(np.min(s)) for s in S)
    hi = max(float(np.max(s)) for s in S)
    lo = max(lo, min(float(m.state_range[0]) for m in models.values()))
    hi = min(hi, max(float(m.state_range[1]) for m in models.values()))
    return ForcePolicy(
        phases=models,
        joint=int(joint),
        unit=unit,
        state_range=[lo, hi],
        open_sign=sign,
        covariance_type=covariance_type,
        info=info,
    )


def demonstration_states(joint, demos: list) -> list[NDArray[np.float64]]:
    """Joint state of every sample of every demonstration, ``geometry.joint_state_from_points``.

    Parameters
    ----------
    joint : Joint
        With ``reference_point`` (the handle at state 0).
    demos : list of Demonstration

    Returns
    -------
    states : list of ndarray, each shape (n_samples_k,)
    """
    from ..geometry import joint_state_from_points
    from ..io.recording import Demonstration
    from ..types import JointType

    if joint.type is JointType.RIGID:
        raise HapticsError(
            "Expected a revolute or prismatic joint to learn a force policy over, got a rigid joint"
        )
    out = []
    for k, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise HapticsError(
                f"Expected Demonstration objects, got {type(d).__name__} at index {k}"
            )
        if d.n_samples < 2:
            raise HapticsError(
                f"Expected at least 2 samples in demonstration {k}, got {d.n_samples}"
            )
        if not np.all(np.isfinite(d.position)):
            raise HapticsError(
                f"Expected finite positions in demonstration {k}, got NaN/Inf; drop or "
                "interpolate those samples"
            )
        out.append(joint_state_from_points(joint, d.position))
    return out


def fit_force_policy(joint, demos: list, joint_index: int = 0, **kwargs: Any) -> ForcePolicy:
    """Learn the force policy of a joint from kinesthetic demonstrations (paper section 2.3).

    Parameters
    ----------
    joint : Joint
        The joint model (type, axis, origin, reference_point), e.g. fitted by
        ``kinematics.joints`` or the simulator's ground truth.
    demos : list of Demonstration
        Handle positions and forces on the object (world frame), at least 2.
    joint_index : int
        Index of the joint in the model, stored in the policy.
    **kwargs
        Passed to :func:`fit_force_policy_from_states` (align, n_grid, n_components, ...).

    Returns
    -------
    ForcePolicy
    """
    if not isinstance(demos, (list, tuple)):
        raise HapticsError(f"Expected a list of demonstrations, got {type(demos).__name__}")
    if len(demos) < 2:
        raise HapticsError(
            f"Expected at least 2 demonstrations to learn a force policy, got {len(demos)}; "
            "the policy is an average over demonstrations: record more of them"
        )
    states = demonstration_states(joint, demos)
    forces = [d.force for d in demos]
    kwargs.setdefault("times_list", [d.t for d in demos])
    return fit_force_policy_from_states(
        states, forces, unit=joint.unit, joint=joint_index, **kwargs
    )
