"""What the world offers the aerial robot's sensors: the seam between the world and the aerial robot."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Observation:
    """What the world offers the aerial robot's sensors at time t."""

    t: float
    q: NDArray[np.float64]
    """True reference points (N, 2), world frame."""
    aerial: NDArray[np.float64]
    """The aerial robot's true position (3,)."""
    heading: NDArray[np.float64] | None = None
    """True heading unit vectors (N, 2) of the robots (what the tracker and the camera's markers show)."""
    aerial_yaw: float = 0.0
    """The aerial robot's true heading, rad (the camera turns with it)."""
