"""What each robot's range sensor reports: the pairs of robots closer than a radius, for the whole team.

``NeighbourSensor`` answers exactly (every pair whose squared distance is below radius^2, each once) and
cheaply from step to step with a Verlet list: the k-d tree search is run for radius + skin and reused
until some robot has moved more than skin / 2 since, when no pair can have crossed the radius unseen;
each step then only re-measures the cached candidate pairs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from skyherd.errors import ConfigurationError

Array = NDArray[np.float64]


class NeighbourSensor:
    """Pairs (i, j), i < j, with |q_i - q_j|^2 < radius^2, for successive positions of the same team."""

    def __init__(self, radius: float, skin: float = 0.1) -> None:
        if not radius > 0 or not skin >= 0:
            raise ConfigurationError(f"radius must be positive and skin non-negative, got {radius}, {skin}")
        self.radius = float(radius)
        self.skin = float(skin)
        self._ref: Array | None = None
        self._cand: NDArray[np.int64] = np.empty((0, 2), dtype=np.int64)
        self.rebuilds = 0

    def _stale(self, x: Array, y: Array) -> bool:
        if self._ref is None or self._ref.shape[1] != x.size:
            return True
        ddx = x - self._ref[0]
        ddy = y - self._ref[1]
        moved = float(np.max(ddx * ddx + ddy * ddy)) if x.size else 0.0
        return moved > (0.5 * self.skin) ** 2

    def pairs(self, q: Array) -> NDArray[np.int64]:
        """The pairs closer than ``radius`` at positions q (N, 2)."""
        q = np.asarray(q, dtype=float)
        x, y = np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1])
        if self._stale(x, y):
            cand = cKDTree(q, balanced_tree=False, compact_nodes=False).query_pairs(
                self.radius + self.skin, output_type="ndarray"
            )
            self._cand = np.ascontiguousarray(cand.astype(np.int64, copy=False))
            self._ref = np.stack([x, y])
            self.rebuilds += 1
        i, j = self._cand[:, 0], self._cand[:, 1]
        dx = x[j] - x[i]
        dy = y[j] - y[i]
        return self._cand[dx * dx + dy * dy < self.radius * self.radius]
