"""The aerial robot's estimate of its own pose, with error: what the camera's back-projection is done with.

The error of each component (x, y, z, yaw, roll, pitch) is a first-order Gauss-Markov process: stationary
Gaussian with the given standard deviation and correlation time, so it drifts slowly as a real pose estimate
does (correlation time 0 makes it white). The camera is rendered from the true pose and back-projected from
the estimated one; a pose error therefore moves the whole estimate: x, y shift mu one for one, yaw turns
theta, z scales s by (1 + dz / depth)^2, and a tilt shifts mu by about depth times the tilt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyherd.errors import SkyherdError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PoseErrorConfig:
    position: float = 0.002
    """Standard deviation of x and y, m."""
    altitude: float = 0.005
    """Standard deviation of z, m."""
    yaw: float = float(np.radians(0.2))
    tilt: float = float(np.radians(0.03))
    """Standard deviation of roll and of pitch, rad."""
    correlation_time: float = 1.0
    """Seconds; 0 for white error."""

    def __post_init__(self) -> None:
        for name in ("position", "altitude", "yaw", "tilt", "correlation_time"):
            if not getattr(self, name) >= 0:
                raise SkyherdError(f"pose_error.{name} must be at least 0, got {getattr(self, name)!r}")

    @property
    def sigmas(self) -> Array:
        return np.array([self.position, self.position, self.altitude, self.yaw, self.tilt, self.tilt])


class PoseError:
    """``sample(t)`` -> (dx, dy, dz, dyaw, droll, dpitch) at time t."""

    def __init__(self, config: PoseErrorConfig, rng: np.random.Generator) -> None:
        self.config, self.rng = config, rng
        self.t: float | None = None
        self.e = np.zeros(6)

    def sample(self, t: float) -> Array:
        sig = self.config.sigmas
        if self.t is None or self.config.correlation_time == 0:
            self.e = sig * self.rng.normal(size=6)
        elif t > self.t:
            rho = np.exp(-(t - self.t) / self.config.correlation_time)
            self.e = rho * self.e + np.sqrt(1 - rho**2) * sig * self.rng.normal(size=6)
        self.t = t
        return self.e.copy()
