"""What every world backend shares: each robot's reference point and heading, stored component by component."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


class PlanarState:
    """Reference points ``_q`` and heading unit vectors ``_h``, each (2, N), exposed as (N, 2) views."""

    _q: Array
    _h: Array

    @property
    def n(self) -> int:
        return self._q.shape[1]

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
