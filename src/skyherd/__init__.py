"""skyherd: steer a team of any size of nonholonomic ground robots from one aerial robot.

The team is abstracted into a = (mu_x, mu_y, theta, s1, s2); the aerial robot broadcasts (a, a_dot) and
every ground robot computes its own wheel speeds from its own pose and that message.
"""

from skyherd.abstraction import abstract_state, velocity_field
from skyherd.aerial import AbstractController, ControllerConfig, Sinusoid, Waypoints
from skyherd.errors import ScenarioError, ShapeCommandError, SkyherdError, TeamStateError
from skyherd.ground import SCARAB, DiffDrive, GroundConfig, GroundRobot, robot_step
from skyherd.transport.broadcast import Broadcast

__version__ = "0.1.0"

__all__ = [
    "SCARAB",
    "AbstractController",
    "Broadcast",
    "ControllerConfig",
    "DiffDrive",
    "GroundConfig",
    "GroundRobot",
    "ScenarioError",
    "ShapeCommandError",
    "Sinusoid",
    "SkyherdError",
    "TeamStateError",
    "Waypoints",
    "abstract_state",
    "robot_step",
    "velocity_field",
]
