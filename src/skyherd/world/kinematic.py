"""A fixed-step kinematic world of differential-drive robots, vectorised over the whole team.

Each robot's axle centre moves by the exact unicycle solution for wheel speeds held over the step (an
arc of a circle), so the only error of a step is that the commands are held constant over it. The state
is every robot's reference point q_i and heading unit vector, stored component by component so that the
per-robot arithmetic runs on contiguous memory.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.errors import ConfigurationError
from skyherd.model.diffdrive import DiffDrive, wheels_to_unicycle
from skyherd.world.state import PlanarState

Array = NDArray[np.float64]

_SERIES_TERMS = (
    (1 / 2, 1 / 12, 1 / 30, 1 / 56, 1 / 90, 1 / 132),
    (1 / 6, 1 / 20, 1 / 42, 1 / 72, 1 / 110, 1 / 156),
)


_FACTORIALS = tuple((k, 2 * k + 2, math.factorial(2 * k + 2)) for k in range(1, 7))


def _terms_needed(x_max: float) -> int:
    """Terms of the cos / sinc series whose truncation error x^(2k+2)/(2k+2)! is below 1e-16 at x_max."""
    for k, power, factorial in _FACTORIALS:
        if x_max**power / factorial < 1e-16:
            return k
    return 0


def half_turn(half: Array) -> tuple[Array, Array, Array]:
    """cos x, sin x and sin(x)/x of the half-step turn x = omega dt / 2.

    The turn per step is small; for |x| <= 0.25 a Taylor series of a few terms (as many as 1e-16 needs)
    is cheaper than sin and cos; larger turns use them.
    """
    x_max = float(np.abs(half).max()) if half.size else 0.0
    terms = _terms_needed(x_max)
    if x_max < 0.25 and terms:
        x2 = half * half
        out = []
        for coeffs in _SERIES_TERMS:
            acc = 1.0 - x2 * coeffs[terms - 1]
            for c in reversed(coeffs[: terms - 1]):
                acc *= x2
                acc *= -c
                acc += 1.0
            out.append(acc)
        cos, sinc = out
        return cos, half * sinc, sinc
    cos, sin = np.cos(half), np.sin(half)
    small = np.abs(half) < 1e-8
    sinc = np.where(small, 1.0, sin / np.where(small, 1.0, half))
    return cos, sin, sinc


class KinematicWorld(PlanarState):
    """N differential-drive robots: reference points ``q`` (N, 2) and heading unit vectors (N, 2)."""

    def __init__(self, pose: ArrayLike, robot: DiffDrive) -> None:
        pose = np.asarray(pose, dtype=float)
        if pose.ndim != 2 or pose.shape[1] != 3:
            raise ConfigurationError(f"poses must have shape (N, 3) (x, y, heading), got {pose.shape}")
        self.robot = robot
        self._h = np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
        self._q = pose[:, :2].T + robot.offset * self._h

    def set_aerial(self, position: ArrayLike) -> None:
        """The kinematic world has no body for the aerial robot: nothing to move."""

    def contact_stats(self) -> tuple[int, int] | None:
        """No physics, no contacts: None (separation is measured from the reference points instead)."""
        return None

    def poses(self) -> Array:
        """(N, 3): axle centre and heading angle."""
        axle = self._q - self.robot.offset * self._h
        return np.column_stack([axle.T, np.arctan2(self._h[1], self._h[0])])

    def step(self, left: Array, right: Array, dt: float, rows: slice = slice(None)) -> None:
        """Hold the wheel speeds of robots ``rows`` for dt: each axle moves along its exact arc and its
        heading turns by omega dt; the reference point, L ahead of the axle, follows."""
        v, omega = wheels_to_unicycle(left, right, self.robot.wheel_base)
        cos, sin, sinc = half_turn((0.5 * dt) * omega)
        qx, qy = self._q[0, rows], self._q[1, rows]
        c, s = self._h[0, rows], self._h[1, rows]
        # the chord of the arc points along the heading turned by half the step's angle: mid = R(x) h,
        # new = R(x) mid (each sum formed in place on its first product; the same operations)
        mid_c = c * cos
        mid_c -= s * sin
        mid_s = s * cos
        mid_s += c * sin
        new_c = mid_c * cos
        new_c -= mid_s * sin
        new_s = mid_s * cos
        new_s += mid_c * sin
        chord = v * sinc
        chord *= dt
        off = self.robot.offset
        # q += chord mid + L (new - h)
        for q_row, mid, new, old in ((qx, mid_c, new_c, c), (qy, mid_s, new_s, s)):
            turn = new - old
            turn *= off
            move = chord * mid
            move += turn
            np.add(q_row, move, out=q_row)  # into the state (q_row is a view of it)
        c[...] = new_c
        s[...] = new_s
