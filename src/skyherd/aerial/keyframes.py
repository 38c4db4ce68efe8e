"""A trajectory through key abstract states, eased between them (the ``crowd`` stress scenario).

Between key (t0, a0) and (t1, a1) the state moves as a0 + (a1 - a0) h(tau), tau = (t - t0) / (t1 - t0),
h = 3 tau^2 - 2 tau^3, so a_dot_des is continuous and zero at every key. theta is interpolated as given,
not wrapped: keys 0 and pi rotate the team by half a turn. Before the first key and after the last the
state is held.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyherd.aerial.trajectory import check_shape_command
from skyherd.errors import ShapeCommandError


@dataclass(frozen=True)
class Keyframes:
    """Keys (t, mu_x, mu_y, theta, s1, s2) in increasing time."""

    keys: tuple[tuple[float, float, float, float, float, float], ...]

    def __post_init__(self) -> None:
        if len(self.keys) == 0:
            raise ShapeCommandError("keyframes: at least one key is needed")
        times = [k[0] for k in self.keys]
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise ShapeCommandError(f"keyframes: key times must increase, got {times}")
        for i, k in enumerate(self.keys):
            check_shape_command(np.asarray(k[1:], dtype=float), f"key {i}")

    def __call__(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        keys = self.keys
        if t <= keys[0][0] or len(keys) == 1:
            return np.array(keys[0][1:], dtype=float), np.zeros(5)
        if t >= keys[-1][0]:
            return np.array(keys[-1][1:], dtype=float), np.zeros(5)
        i = max(k for k in range(len(keys)) if keys[k][0] <= t)
        t0, t1 = keys[i][0], keys[i + 1][0]
        a0, a1 = np.array(keys[i][1:], dtype=float), np.array(keys[i + 1][1:], dtype=float)
        tau = (t - t0) / (t1 - t0)
        h = tau * tau * (3 - 2 * tau)
        dh = 6 * tau * (1 - tau) / (t1 - t0)
        return a0 + (a1 - a0) * h, (a1 - a0) * dh

    def segments(self, duration: float) -> list[tuple[float, float]]:
        return [(0.0, duration)]
