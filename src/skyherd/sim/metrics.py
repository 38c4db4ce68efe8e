"""How well the team followed a_des: the MSE of Tables I and II, and how close robots came.

Definitions (used everywhere, stated in the README), over a set of time windows:

* xy    = mean of |mu - mu_des|^2 (m^2);
* theta = mean of the squared orientation error, wrapped on the ellipse's symmetry (rad^2);
* shape = mean of ((s1 - s1_des)^2 + (s2 - s2_des)^2) / 2,

where a_des is first replaced by its description nearest the team's theta, so that the error is that of
the ellipse and not of its labels.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from skyherd.abstraction.ellipse import abstract_error


def squared_errors(a: NDArray[np.float64], a_des: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 3): per-step squared errors (xy, theta, shape)."""
    err = abstract_error(np.atleast_2d(a), np.atleast_2d(a_des))
    return np.column_stack(
        [
            err[:, 0] ** 2 + err[:, 1] ** 2,
            err[:, 2] ** 2,
            0.5 * (err[:, 3] ** 2 + err[:, 4] ** 2),
        ]
    )


def windows_after_settling(segments: list[tuple[float, float]], settle: float) -> list[tuple[float, float]]:
    """Each segment of a_des without its first ``settle`` seconds (the transient after a new command)."""
    return [(t0 + settle, t1) for t0, t1 in segments if t0 + settle < t1]


def mse(
    t: NDArray[np.float64], sq: NDArray[np.float64], windows: list[tuple[float, float]] | None = None
) -> dict[str, float]:
    """Mean of the squared errors over the half-open windows [t0, t1) (all of t if None)."""
    if windows is None:
        mask = np.ones(t.shape, dtype=bool)
    else:
        mask = np.zeros(t.shape, dtype=bool)
        for t0, t1 in windows:
            mask |= (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    if not mask.any():
        return {"xy": float("nan"), "theta": float("nan"), "shape": float("nan")}
    m = sq[mask].mean(axis=0)
    return {"xy": float(m[0]), "theta": float(m[1]), "shape": float(m[2])}


def nearest_neighbour_distances(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each reference point's distance to its nearest other reference point (N,)."""
    dist: NDArray[np.float64]
    dist, _ = cKDTree(q).query(q, k=2)
    return dist[:, 1]


class SeparationMonitor:
    """Per step: the smallest distance between two reference points, and how many robots have a neighbour
    closer than ``collision`` (robot-steps in collision), the same as ``nearest_neighbour_distances`` gives.

    Exact at every step: the pairs closer than ``radius`` come from a Verlet list
    (``skyherd.world.neighbours.NeighbourSensor``); only a step with no pair that close asks a k-d tree.
    """

    def __init__(self, collision: float, radius: float | None = None, skin: float = 0.1) -> None:
        from skyherd.world.neighbours import NeighbourSensor

        self.collision = float(collision)
        self.sensor = NeighbourSensor(2.0 * self.collision if radius is None else radius, skin)
        self.wide = NeighbourSensor(2.0 * self.sensor.radius, skin)
        """Pairs within twice the radius, asked only at a step with no pair within the radius (a team whose
        robots are all that far apart), so that such a step needs no k-d tree either."""

    def measure(self, q: NDArray[np.float64]) -> tuple[float, int]:
        """(smallest separation, robots closer than ``collision`` to another) at positions q (N, 2)."""
        pairs = self.sensor.pairs(q)
        if pairs.shape[0] == 0:
            pairs = self.wide.pairs(q)  # every pair nearer than its radius: the nearest among them
        if pairs.shape[0] == 0:
            nn = nearest_neighbour_distances(q)
            return float(nn.min()), int(np.count_nonzero(nn < self.collision))
        d = q[pairs[:, 1]] - q[pairs[:, 0]]
        d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        hit = pairs[d2 < self.collision * self.collision]
        n_hit = 0
        if hit.shape[0]:
            n_hit = int(np.count_nonzero(np.bincount(hit.ravel(), minlength=q.shape[0])))
        return float(np.sqrt(d2.min())), n_hit
