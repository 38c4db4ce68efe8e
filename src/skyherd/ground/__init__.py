"""The ground robot (Fig. 1(a)): its own law from its own pose, its own view of its neighbours and the
broadcast (Eqs. 9-15), and the mapping of its offset point's velocity onto its wheels (Eq. 3) under real
motor limits.

Nothing here can see the team: ``robot_step`` takes one robot's pose (or, vectorised, a stack of
independent poses, each treated alone), what that robot senses, and the broadcast. This package imports
only the abstraction, the shared robot model (``skyherd.model``) and the errors.
"""

from skyherd.ground.avoidance import SensedNeighbours, in_danger, robot_avoidance
from skyherd.ground.law import (
    BroadcastLike,
    GroundCommand,
    GroundConfig,
    GroundRobot,
    LawForm,
    Neighbourhood,
    extrapolate,
    field_of,
    robot_step,
)
from skyherd.ground.motor import (
    apply_motor_limits,
    reference_point,
    reference_to_unicycle,
    unicycle_to_reference,
    unicycle_to_wheels,
    wheels_to_unicycle,
)
from skyherd.model.diffdrive import SCARAB, DiffDrive

__all__ = [
    "SCARAB",
    "BroadcastLike",
    "DiffDrive",
    "GroundCommand",
    "GroundConfig",
    "GroundRobot",
    "LawForm",
    "Neighbourhood",
    "SensedNeighbours",
    "apply_motor_limits",
    "extrapolate",
    "field_of",
    "in_danger",
    "reference_point",
    "reference_to_unicycle",
    "robot_avoidance",
    "robot_step",
    "unicycle_to_reference",
    "unicycle_to_wheels",
    "wheels_to_unicycle",
]
