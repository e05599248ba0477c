"""The ``ntuhr_description`` exception family.

Everything the model loader, the kinematics, the walking core and the simulation raise
derives from :class:`DescriptionError`, so a node can catch one type and report
``str(exc)`` as its diagnostics message. Messages name the offending value.

* :class:`URDFError` — a URDF that cannot be read or does not have the expected structure.
* :class:`UnknownJoint` / :class:`UnknownLink` — a name the model does not have.
* :class:`KinematicsError` — inverse kinematics without a solution:
  :class:`LegOutOfReach` (the sole is too far from or too close to the hip) and
  :class:`JointLimitError` (a solution exists but leaves a joint's limits).
* :class:`WalkingError` — reserved for the walking core (:mod:`ntuhr_description.walking`),
  with :class:`InfeasibleFootstep` for footsteps rejected before the robot moves.
* :class:`SimulationError` — PyBullet refused something (loading, a bad world, a bad command).
"""

from __future__ import annotations


class DescriptionError(Exception):
    """Base of every error of the robot model, kinematics, walking and simulation."""


class URDFError(DescriptionError, ValueError):
    """A URDF file that cannot be parsed or lacks the structure the kinematics needs."""


class UnknownJoint(DescriptionError, KeyError):
    """A joint name the model does not have."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else "unknown joint"


class UnknownLink(DescriptionError, KeyError):
    """A link name the model does not have."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown link"


class KinematicsError(DescriptionError, ValueError):
    """Inverse kinematics has no solution for the requested pose."""


class LegOutOfReach(KinematicsError):
    """The requested sole pose puts the ankle beyond (or inside) the leg's reach."""


class JointLimitError(KinematicsError):
    """The IK solution exists but a joint angle lies outside its URDF limits."""

    def __init__(self, message: str, *, joint: str = "", angle: float = float("nan")) -> None:
        super().__init__(message)
        self.joint = joint
        self.angle = angle


class WalkingError(DescriptionError):
    """Base of the walking core's errors (gait generation, footstep checks)."""


class InfeasibleFootstep(WalkingError, ValueError):
    """A footstep the legs cannot make (reach, overlap, turn); rejected before moving."""


class SimulationError(DescriptionError):
    """The physics simulation refused an operation (load, world, command)."""
