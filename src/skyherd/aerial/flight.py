"""The aerial robot's own motion (Eq. 4 and Section IV-C): kinematic, x, y over the team's mean, z to
z_des."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ConfigDict, Field

Positive = Annotated[float, Field(gt=0)]


@dataclass(frozen=True)
class FlightConfig:
    """Gains (k_x, k_y, k_z) > 0, the altitude z_des (m) and the start position."""

    __pydantic_config__: ClassVar[ConfigDict] = ConfigDict(extra="forbid", allow_inf_nan=False)

    gains: tuple[Positive, Positive, Positive] = (1.0, 1.0, 1.0)
    z_des: Positive = 3.0
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class AerialRobot:
    """q_A_dot = u_A with u_A = K (target - q_A), target = (mu_x, mu_y, z_des) (Section IV-C)."""

    config: FlightConfig = field(default_factory=FlightConfig)
    position: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        self.position = np.array(self.config.start, dtype=float)
        self._blend: tuple[tuple[float, tuple[float, float, float]], NDArray[np.float64]] | None = None

    def velocity(self, mu: ArrayLike) -> NDArray[np.float64]:
        """u_A of Eq. 4 for the current mean estimate."""
        mu = np.asarray(mu)
        target = np.array([mu[0], mu[1], self.config.z_des], dtype=np.float64)
        u_a: NDArray[np.float64] = np.asarray(self.config.gains) * (target - self.position)
        return u_a

    def blend(self, dt: float) -> NDArray[np.float64]:
        """1 - exp(-K dt): the fraction of the way to a held target covered in dt (per axis)."""
        key = (dt, self.config.gains)
        if self._blend is None or self._blend[0] != key:  # computed once per dt (and gains)
            self._blend = (key, 1.0 - np.exp(-np.asarray(self.config.gains) * dt))
        return self._blend[1]

    def step(self, mu: ArrayLike, dt: float, z_des: float | None = None) -> NDArray[np.float64]:
        """Advance by dt, exactly for a target held constant over the step; returns the new position.

        ``z_des`` overrides the configured altitude for this step (an altitude policy, Section IV-C)."""
        z = self.config.z_des if z_des is None else z_des
        mu = np.asarray(mu)
        target = np.array([mu[0], mu[1], z], dtype=np.float64)
        position: NDArray[np.float64] = self.position + self.blend(dt) * (target - self.position)
        self.position = position
        return position
