"""The physics world: SCARABs as differential-drive rigid bodies in MuJoCo (the ``mujoco`` backend).

``scarab`` builds the MJCF of a team (``ScarabBody``, ``team_mjcf``); ``world`` runs it behind the world
interface (``MujocoWorld``); ``camera`` renders the aerial camera's frames with MuJoCo's offscreen renderer.
Importing this package does not import MuJoCo (building a world does), but it sets ``MUJOCO_GL`` for
headless rendering first when the user has not (``world.choose_gl``).
"""

from skyherd.errors import ModelError, PhysicsError
from skyherd.world.physics.scarab import ScarabBody, team_mjcf
from skyherd.world.physics.world import MujocoWorld

__all__ = ["ModelError", "MujocoWorld", "PhysicsError", "ScarabBody", "team_mjcf"]
