"""The world (Fig. 1(b)): the plant the robots live in, and what its sensors offer the aerial robot.

Every backend implements ``World`` (``skyherd.world.base``): the kinematic world here, and SCARAB rigid
bodies in MuJoCo (``skyherd.world.physics``). ``skyherd.sim.compose.build_world`` picks the one a
scenario names.
"""

from skyherd.world.base import World
from skyherd.world.kinematic import KinematicWorld

__all__ = ["KinematicWorld", "World"]
