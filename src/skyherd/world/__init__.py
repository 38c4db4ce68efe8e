"""The world: the plant the robots live in, and what its sensors can report.

Every backend offers the same interface as ``KinematicWorld``: ``q`` and ``heading`` (N, 2) views of
the state, ``poses()``, ``n``, and ``step(left, right, dt, rows)`` taking wheel speeds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from skyherd.ground.robot import DiffDrive
from skyherd.world.kinematic import KinematicWorld

if TYPE_CHECKING:
    from skyherd.sim.scenario import Scenario
    from skyherd.world.physics import MujocoWorld


def make_world(
    scenario: Scenario, pose: NDArray[np.float64], robot: DiffDrive
) -> KinematicWorld | MujocoWorld:
    """The world backend the scenario names, started at ``pose`` (N, 3).

    ``mujoco``: SCARAB rigid bodies in MuJoCo (``skyherd.world.physics``), the aerial robot's mocap body
    starting at ``scenario.aerial.start``.
    """
    if scenario.backend == "kinematic":
        return KinematicWorld(pose, robot)
    if scenario.backend == "mujoco":
        from skyherd.world.physics import MujocoWorld

        return MujocoWorld(pose, robot, scenario.physics.build(), aerial=scenario.aerial.start)
    raise ValueError(f"unknown world backend {scenario.backend!r}")


__all__ = ["KinematicWorld", "make_world"]
