"""The planner's two innermost tests compiled with numba: the same tests, the same numbers.

OMPL asks ``AbstractPlanner.state_valid`` about tens of thousands of states per plan, one at a time, so each
answer must cost microseconds: in numpy, the calls on arrays of a hundred robots cost more than their sums.
These loops do the sums of the numpy code they replaced, in the same order (no fast-math, no fused
multiply-adds), so a state gets the same answer and a seed the same plan (``tests/test_planning.py``
replays recorded states).

- ``pairs_min_distance``: the smallest distance between two robots after a map M
  (``TeamModel.min_separation``).
- ``touches_discs``: whether a robot, at o + M d_i, is inside a grown disc obstacle; only the discs whose
  centre is nearer than their radius + ``reach`` to (cx, cy) are measured (``AbstractPlanner.robots_clear``).

Compiled on first use and cached on disk (``cache=True``); ``warm_up`` compiles (or loads) them before a
plan is timed. Without numba (or with ``NUMBA_DISABLE_JIT=1``) they run as Python, with the same answers.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

try:
    import numba

    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
except ImportError:  # pragma: no cover - numba is a dependency

    def _jit(f: Any) -> Any:
        return f


@_jit
def pairs_min_distance(m00: float, m01: float, m10: float, m11: float, diffs: Array, k: int) -> float:
    """sqrt of min over the first k pairs p of |M diffs[:, p]|^2, M = [[m00, m01], [m10, m11]] (inf if
    k = 0): the rows of M diffs as numpy's product computes them, then the min of their squares."""
    best = math.inf
    for p in range(k):
        dx = diffs[0, p]
        dy = diffs[1, p]
        vx = m00 * dx + m01 * dy
        vy = m10 * dx + m11 * dy
        d2 = vx * vx + vy * vy
        if d2 < best:
            best = d2
    return math.sqrt(best)


@_jit
def touches_discs(
    d: Array,
    ox: float,
    oy: float,
    m00: float,
    m01: float,
    m11: float,
    cx: float,
    cy: float,
    reach: float,
    centers: Array,
    radii: Array,
    radii2: Array,
) -> bool:
    """Whether some point o + M d_i (M = [[m00, m01], [m01, m11]]) is strictly inside a disc (centre
    centers[k], squared radius radii2[k]). Every point is within ``reach`` of (cx, cy), so a disc whose
    centre is at least radii[k] + reach from it is not measured."""
    for k in range(centers.shape[0]):
        ex = centers[k, 0]
        ey = centers[k, 1]
        if not math.hypot(ex - cx, ey - cy) < radii[k] + reach:
            continue
        r2 = radii2[k]
        for i in range(d.shape[0]):
            px = ox + (d[i, 0] * m00 + d[i, 1] * m01)
            py = oy + (d[i, 0] * m01 + d[i, 1] * m11)
            qx = px - ex
            qy = py - ey
            if qx * qx + qy * qy < r2:
                return True
    return False


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) by one call each on a tiny case."""
    d = np.array([[0.0, 1.0], [1.0, 0.0]])
    pairs_min_distance(1.0, 0.0, 0.0, 1.0, d, 2)
    touches_discs(d, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, math.inf, d, np.ones(2), np.ones(2))
