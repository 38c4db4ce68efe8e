"""Who is in the team: robots that leave are taken out of the world, robots that appear are put in.

A robot that announces it is leaving (``LEAVING`` in its wheels message) is removed at the next step; a
robot whose process appears under a new id is added just outside the team, clear of every robot. A
robot whose process died but did not leave stays in the world with stopped motors until it is back.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from skyherd.abstraction.phi import MIN_ROBOTS
from skyherd.model.diffdrive import DiffDrive

Array = NDArray[np.float64]


class Membership:
    """The ids of the world's rows, and the robots that are leaving or have left."""

    def __init__(self, n: int, robot: DiffDrive) -> None:
        self.ids: list[int] = list(range(n))
        self.robot = robot
        self.leaving: set[int] = set()
        self.departed: set[int] = set()

    def gone(self, robot_id: int) -> None:
        """A robot's process disappeared: it may come back under the same id."""
        self.departed.discard(robot_id)

    def update(self, alive: set[int], poses: Array) -> tuple[Array | None, str | None]:
        """The world's new poses if the team changed (None if not), and why a change was refused."""
        gone = [i for i in self.ids if i in self.leaving]
        new = sorted(
            i for i in alive if i not in self.ids and i not in self.departed and i not in self.leaving
        )
        if not gone and not new:
            self.leaving.clear()
            return None, None
        keep = [r for r, i in enumerate(self.ids) if i not in self.leaving]
        ids = [self.ids[r] for r in keep]
        poses = poses[keep]
        for i in new:
            poses = np.vstack([poses, self.spawn_pose(poses)])
            ids.append(i)
        if len(ids) < MIN_ROBOTS:
            self.leaving.clear()
            return None, f"team would shrink to {len(ids)} robots; kept as is"
        self.departed.update(gone)
        self.leaving.clear()
        self.ids = ids
        return poses, None

    def spawn_pose(self, poses: Array) -> Array:
        """A start just outside the team, on the side facing +x, clear of every robot by 4 epsilon."""
        off, eps = self.robot.offset, self.robot.epsilon
        q = poses[:, :2] + off * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        centre = q.mean(axis=0)
        reach = float(np.max(np.linalg.norm(q - centre, axis=1))) + 4 * eps
        for angle in np.linspace(0, 2 * np.pi, 24, endpoint=False):
            p = centre + reach * np.array([np.cos(angle), np.sin(angle)])
            if np.min(np.linalg.norm(q - p, axis=1)) > 4 * eps:
                return np.array([p[0] - off, p[1], 0.0])
        return np.array([centre[0] + reach + 1.0, centre[1], 0.0])
