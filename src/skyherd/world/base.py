"""The world interface: what every plant offers the roles, whether it is simulated or real.

In the spirit of the Robotarium's plant (get_poses / set_velocities / step): the roles read the robots'
reference points and headings, hand the world wheel speeds, and the world integrates them over dt. The
kinematic world (``KinematicWorld``) and the physics world (``skyherd.world.physics.MujocoWorld``) both
implement it; a world on real robots would too.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.model.diffdrive import DiffDrive
from skyherd.model.observation import Observation

Array = NDArray[np.float64]


@runtime_checkable
class World(Protocol):
    """A team of differential-drive robots and the aerial robot above it."""

    robot: DiffDrive

    @property
    def n(self) -> int:
        """Number of robots."""
        ...

    @property
    def q(self) -> Array:
        """Reference points (N, 2), a read-only view of the state."""
        ...

    @property
    def heading(self) -> Array:
        """Heading unit vectors (N, 2), a read-only view of the state."""
        ...

    def poses(self) -> Array:
        """(N, 3): axle centre and heading angle."""
        ...

    def step(self, left: Array, right: Array, dt: float, rows: slice = slice(None)) -> None:
        """Hold the wheel speeds (m/s) of robots ``rows`` for dt. A world that integrates the whole team at
        once does so when the last block's speeds are in."""
        ...

    def set_aerial(self, position: ArrayLike) -> None:
        """Where the aerial robot is now (a physics world carries it as a body; the camera looks from it)."""
        ...

    def contact_stats(self) -> tuple[int, int] | None:
        """(robot-robot contacts as (control period, pair), distinct pairs), or None without physics."""
        ...

    def observe(self, t: float, aerial: ArrayLike, yaw: float = 0.0) -> Observation:
        """What the aerial robot's sensors are offered at time t from ``aerial`` (3,) with heading ``yaw``."""
        ...
