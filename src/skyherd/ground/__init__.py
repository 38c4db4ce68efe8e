"""The ground robot (Fig. 1(a)): its own law from its own pose and the broadcast (Eqs. 9-11), and the
mapping of its offset point's velocity onto its wheels (Eq. 3) under real motor limits.

Nothing here can see the team: every function takes one robot's pose (or, vectorised, a stack of
independent poses, each treated alone) and the broadcast.
"""

from skyherd.ground.controller import GroundCommand, GroundRobot, ground_command
from skyherd.ground.motor import (
    apply_motor_limits,
    reference_point,
    reference_to_unicycle,
    unicycle_to_reference,
    unicycle_to_wheels,
    wheels_to_unicycle,
)
from skyherd.ground.robot import SCARAB, DiffDrive

__all__ = [
    "SCARAB",
    "DiffDrive",
    "GroundCommand",
    "GroundRobot",
    "apply_motor_limits",
    "ground_command",
    "reference_point",
    "reference_to_unicycle",
    "unicycle_to_reference",
    "unicycle_to_wheels",
    "wheels_to_unicycle",
]
