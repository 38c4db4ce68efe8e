"""Abstract-state estimation: the seam between what the aerial robot sees and what it broadcasts.

An estimator turns an ``Observation`` of the world into an ``Estimate`` of a. ``TruthEstimator`` computes
phi of the true reference points, tracking theta continuously (the description nearest the previous
estimate, MATH.md section 1) so that an estimate never jumps by pi/2.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from skyherd.abstraction.phi import abstract_state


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


@dataclass(frozen=True)
class Estimate:
    """The abstract state the aerial robot believes, and how many robots it counted."""

    t: float
    a: NDArray[np.float64]
    n_seen: int


class Estimator(Protocol):
    def estimate(self, obs: Observation) -> Estimate: ...


class TruthEstimator:
    """a = phi(q) of the true reference points, theta tracked continuously."""

    def __init__(self, theta_ref: float | None = None) -> None:
        self.theta_ref = theta_ref

    def estimate(self, obs: Observation) -> Estimate:
        a = abstract_state(obs.q, self.theta_ref)
        self.theta_ref = float(a[2])
        return Estimate(t=obs.t, a=a, n_seen=int(obs.q.shape[0]))


def make_estimator(name: str, **options: object) -> Estimator:
    """The estimator a scenario names (``truth``, ``tracker`` or ``camera``).

    ``tracker`` and ``camera`` need ``scenario`` and ``robot`` options (see ``skyherd.aerial.perception``).
    """
    if name == "truth":
        return TruthEstimator()
    if name in ("tracker", "camera"):
        from skyherd.aerial.perception import make_perception_estimator

        return make_perception_estimator(name, options["scenario"], options["robot"])  # type: ignore[arg-type]
    raise ValueError(f"unknown estimator {name!r}")
