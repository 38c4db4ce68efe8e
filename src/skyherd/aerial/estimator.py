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
from skyherd.model.observation import Observation

__all__ = ["Estimate", "Estimator", "Observation", "TruthEstimator"]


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
