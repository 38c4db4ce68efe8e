"""A fixed-step kinematic world of differential-drive robots, the whole team stepped in one call.

Each robot's axle centre moves by the exact unicycle solution for wheel speeds held over the step (an
arc of a circle), so the only error of a step is that the commands are held constant over it. The state
is every robot's reference point q_i and heading unit vector, stored component by component.

The step is one compiled pass over the robots (numba, ``cache=True``; numba is a dependency): each robot's
update reads only its own state and wheel speeds, a few dozen floating-point operations that as numpy
calls over the team would cost more in calls than in arithmetic. Without numba's JIT
(``NUMBA_DISABLE_JIT=1``) the same function runs as Python, with the same results.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.errors import ConfigurationError
from skyherd.model.diffdrive import DiffDrive
from skyherd.world.state import PlanarState

try:
    import numba

    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
except ImportError:  # pragma: no cover - numba is a dependency

    def _jit(f: Any) -> Any:
        return f


Array = NDArray[np.float64]

_SERIES = np.array(
    [
        [1 / 2, 1 / 12, 1 / 30, 1 / 56, 1 / 90, 1 / 132],  # cos x = 1 - x^2/2 (1 - x^2/12 (1 - ...))
        [1 / 6, 1 / 20, 1 / 42, 1 / 72, 1 / 110, 1 / 156],  # sin(x)/x = 1 - x^2/6 (1 - x^2/20 (1 - ...))
    ]
)
"""The nested coefficients of the cos and sinc series: term k multiplies by x^2 / ((2k+1)(2k+2)), or
by x^2 / ((2k+2)(2k+3))."""

SERIES_MAX = 0.25
"""Half-turns below this size take the series (six terms: x^14 / 14! < 1e-19 there); larger ones
math.cos and math.sin."""


@_jit
def half_turn(x: float, series: Array) -> tuple[float, float, float]:
    """cos x, sin x and sin(x)/x of the half-step turn x = omega dt / 2.

    The turn per step is small; for |x| < ``SERIES_MAX`` six terms of the Taylor series (a fixed count,
    so every robot takes the same branch-free path) are cheaper than sin and cos; larger turns use them.
    """
    if abs(x) < SERIES_MAX:
        x2 = x * x
        cos = 1.0 - x2 * series[0, 5]
        sinc = 1.0 - x2 * series[1, 5]
        for k in range(4, -1, -1):
            cos = 1.0 - x2 * series[0, k] * cos
            sinc = 1.0 - x2 * series[1, k] * sinc
        return cos, x * sinc, sinc
    sin = math.sin(x)
    return math.cos(x), sin, sin / x


@_jit
def arc_step(
    q: Array,
    h: Array,
    left: Array,
    right: Array,
    start: int,
    wheel_base: float,
    dt: float,
    offset: float,
    series: Array,
) -> None:
    """Hold each robot's wheel speeds for dt, in place on q and h (2, N) from column ``start``.

    (v, omega) from the wheels; the axle moves along its arc, whose chord points along the heading turned
    by half the step's angle (mid = R(x) h), and the heading turns by the whole angle (new = R(x) mid);
    the reference point, L ahead of the axle, follows: q += v dt sinc(x) mid + L (new - h).
    """
    for j in range(left.size):
        i = start + j
        v = 0.5 * (left[j] + right[j])
        x = (0.5 * dt) * ((right[j] - left[j]) / wheel_base)
        cos, sin, sinc = half_turn(x, series)
        c, s = h[0, i], h[1, i]
        mid_c = c * cos - s * sin
        mid_s = s * cos + c * sin
        new_c = mid_c * cos - mid_s * sin
        new_s = mid_s * cos + mid_c * sin
        chord = v * sinc * dt
        q[0, i] += chord * mid_c + offset * (new_c - c)
        q[1, i] += chord * mid_s + offset * (new_s - s)
        h[0, i] = new_c
        h[1, i] = new_s


class KinematicWorld(PlanarState):
    """N differential-drive robots: reference points ``q`` (N, 2) and heading unit vectors (N, 2)."""

    def __init__(self, pose: ArrayLike, robot: DiffDrive) -> None:
        pose = np.asarray(pose, dtype=float)
        if pose.ndim != 2 or pose.shape[1] != 3:
            raise ConfigurationError(f"poses must have shape (N, 3) (x, y, heading), got {pose.shape}")
        self.robot = robot
        self._h = np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
        self._q = np.ascontiguousarray(pose[:, :2].T + robot.offset * self._h)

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
        heading turns by omega dt; the reference point, L ahead of the axle, follows (``arc_step``)."""
        start, stop, step = rows.indices(self._q.shape[1])
        left = np.ascontiguousarray(left, dtype=np.float64).reshape(-1)
        right = np.ascontiguousarray(right, dtype=np.float64).reshape(-1)
        if step != 1 or left.size != stop - start or right.size != left.size:
            raise ConfigurationError(
                f"wheel speeds for rows {rows} must be {stop - start} contiguous robots' values, got "
                f"{left.size} and {right.size}"
            )
        robot = self.robot
        arc_step(self._q, self._h, left, right, start, robot.wheel_base, dt, robot.offset, _SERIES)
