"""Ground truth of the simulator: joints in the world frame and the force an object's model demands.

The required force is computed from the object's model (the URDF's masses and inertias through
Featherstone inverse dynamics, the joint's viscous damping and Coulomb friction, the mechanism's
detents and springs, gravity), never from the simulation's own force reading:

    tau_req = ID(s, sd, sdd) + damping * sd + friction * tanh(sd / 0.01) - mechanism(s)
    f_req   = J (J^T J)^-1 tau_req          (minimal-norm force at the grasp point)

with ``s, sd`` PyBullet's joint states and velocities and ``sdd`` their time derivative.
Joints (``World.ground_truth_joints``) are given at the all-zero configuration: axis oriented so
that opening is positive, origin on the axis, limits, parent index for a chain, and the nominal
grasp point at state 0 as ``reference_point``. For a chain, the child joint's axis and origin are
those at the all-zero configuration and its state is relative to its parent (URDF convention).
"""

from __future__ import annotations

from .teaching import demo_truth_force, force_from_generalised, required_generalised_force

__all__ = ["demo_truth_force", "force_from_generalised", "required_generalised_force"]
