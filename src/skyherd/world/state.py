"""What every world backend shares: each robot's reference point and heading, stored component by
component."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.model.observation import Observation

Array = NDArray[np.float64]


class PlanarState:
    """Reference points ``_q`` and heading unit vectors ``_h``, each (2, N), exposed as (N, 2) views, and
    the parts of the world interface (``skyherd.world.base.World``) that follow from them."""

    _q: Array
    _h: Array

    @property
    def n(self) -> int:
        n: int = self._q.shape[1]
        return n

    @property
    def q(self) -> Array:
        """Reference points (N, 2), a view of the state (do not write to it)."""
        return self._q.T

    @property
    def heading(self) -> Array:
        """Heading unit vectors (N, 2), a view of the state."""
        return self._h.T

    def reference_points(self) -> Array:
        """A copy of q (N, 2)."""
        return self._q.T.copy()

    def observe(self, t: float, aerial: ArrayLike, yaw: float = 0.0) -> Observation:
        """The true reference points and headings, seen from ``aerial`` (views of the state: not to be
        kept past the next step)."""
        return Observation(t, self.q, np.asarray(aerial, dtype=float), heading=self.heading, aerial_yaw=yaw)
