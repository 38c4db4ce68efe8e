"""The planner's validity test of a state compiled with numba: the same test as the numpy code it replaced.

OMPL asks ``AbstractPlanner.state_valid`` about tens of thousands of states per plan, one at a time, so each
answer must cost microseconds: in numpy, the calls on arrays of a hundred robots cost more than their sums.
These loops do the numpy code's sums in the same order (no fast-math, no fused multiply-adds). Numpy's
matrix product may fuse a multiply and an add where they do not, so a distance can differ in its last bit and
an answer only for a state within that of its threshold; on the built-in scenarios every plan of seeds
0-99 at 25 and 100 robots is the same to the last bit (docs/planning.md). ``tests/test_planning.py`` checks
the answers against a brute force on random states and the loops against numpy.

- ``state_test``: all of ``AbstractPlanner.state_valid`` but the polygons (the packing bound, the symmetric
  map, the pairs, the discs), in one call from Python.
- ``symmetric_map``: the symmetric M with M Sigma0 M = Sigma, from Sigma's three numbers.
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


@_jit
def symmetric_map(s00: float, s01: float, s11: float, team: Array) -> tuple[float, float, float]:
    """(m00, m01, m11) of the symmetric positive definite M with M Sigma0 M = Sigma = [[s00, s01], [s01,
    s11]] (``TeamModel.symmetric_map``); ``team`` as for ``state_test``. Sigma0^(1/2) Sigma Sigma0^(1/2),
    its square root (X + sqrt(det X) I) / sqrt(tr X + 2 sqrt(det X)), and Sigma0^(-1/2) (that)
    Sigma0^(-1/2), in floats (2 x 2: a matrix call costs more than the sums)."""
    h00, h01, h11 = team[0], team[1], team[2]
    t00, t01 = s00 * h00 + s01 * h01, s00 * h01 + s01 * h11
    t10, t11 = s01 * h00 + s11 * h01, s01 * h01 + s11 * h11
    x00 = h00 * t00 + h01 * t10
    x01 = h00 * t01 + h01 * t11
    x11 = h01 * t01 + h11 * t11
    rd = math.sqrt(max(x00 * x11 - x01 * x01, 0.0))
    k = 1.0 / math.sqrt(x00 + x11 + 2 * rd)
    r00, r01, r11 = (x00 + rd) * k, x01 * k, (x11 + rd) * k
    i00, i01, i11 = team[3], team[4], team[5]
    u00, u01 = r00 * i00 + r01 * i01, r00 * i01 + r01 * i11
    u10, u11 = r01 * i00 + r11 * i01, r01 * i01 + r11 * i11
    return i00 * u00 + i01 * u10, i00 * u01 + i01 * u11, i01 * u01 + i11 * u11


@_jit
def state_test(
    x: float,
    y: float,
    theta: float,
    s1: float,
    s2: float,
    s_min: float,
    need: float,
    rigid: bool,
    team: Array,
    norms: Array,
    diffs: Array,
    d: Array,
    centers: Array,
    radii: Array,
    radii2: Array,
) -> tuple[int, float, float, float, float, float]:
    """``AbstractPlanner.state_valid`` but for the polygons, in one call: the packing bound (s_min), the
    symmetric map M with M Sigma0 M = Sigma(a) (``TeamModel.symmetric_map_of``), every pair at least
    ``need`` apart (bounded first by M's eigenvalues, then ``pairs_min_distance`` over the pairs observed
    nearer than need / lambda_min(M)), and every robot mu + M d_i clear of the discs within its reach
    (``touches_discs``). ``team``: (h00, h01, h11, i00, i01, i11, closest, k_max) of ``TeamModel``, with
    Sigma0^(1/2) = [[h00, h01], [h01, h11]] and Sigma0^(-1/2) = [[i00, i01], [i01, i11]]; ``norms`` and
    ``diffs`` its pairs nearest first (empty: not listed). ``rigid``: neither the bound nor the pairs.

    Returns (code, m00, m01, m11, reach, within): code 0 invalid, 1 valid but for the polygons, 2 valid
    but for the polygons and the pairs observed nearer than ``within`` (the team's pairs not listed)."""
    if not rigid and math.sqrt(s1 * s2) < s_min:
        return 0, 0.0, 0.0, 0.0, 0.0, 0.0
    c, s = math.cos(theta), math.sin(theta)
    m00, m01, m11 = symmetric_map(s1 * c * c + s2 * s * s, (s1 - s2) * c * s, s1 * s * s + s2 * c * c, team)
    code, within = 1, 0.0
    if not rigid:
        # every pair is at least lambda_min(M) times its observed distance apart, and the observed closest
        # pair at most lambda_max(M) times it; the pairs are measured only between
        h = 0.5 * (m00 + m11)
        r = math.hypot(0.5 * (m00 - m11), m01)
        closest = team[6]
        if (h + r) * closest < need:
            return 0, m00, m01, m11, 0.0, 0.0
        if not (h - r) * closest >= need:
            within = need / (h - r)
            if diffs.shape[1] == 0:
                code = 2
            elif pairs_min_distance(m00, m01, m01, m11, diffs, int(np.searchsorted(norms, within))) < need:
                return 0, m00, m01, m11, 0.0, within
    # every robot within k_max standard deviations of the mean (Mahalanobis invariance)
    reach = team[7] * math.sqrt(max(s1, s2))
    if touches_discs(d, x, y, m00, m01, m11, x, y, reach, centers, radii, radii2):
        return 0, m00, m01, m11, reach, within
    return code, m00, m01, m11, reach, within


def warm_up() -> None:
    """Compile the kernels (or load them from numba's cache) by one call each on a tiny case."""
    d = np.array([[0.0, 1.0], [1.0, 0.0]])
    pairs_min_distance(1.0, 0.0, 0.0, 1.0, d, 2)
    touches_discs(d, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, math.inf, d, np.ones(2), np.ones(2))
    team = np.array([1.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    state_test(0.0, 0.0, 0.0, 1.0, 1.0, 0.1, 0.5, False, team, np.ones(2), d, d, d, np.ones(2), np.ones(2))
