"""The triad rule of ``skyherd.abstraction.nullspace`` compiled with numba: the same rule, the same numbers.

The rule's irregular parts (the two-hop selection of the acting pairs, rule 2; the search for each pair's
free third, rule 3; the blocking test of rule 5) do not vectorise in numpy without sorts, scatters and
temporary arrays several times the team's size; here they are loops over the near pairs and over a cell
grid of the free robots. Every floating-point operation is the one the numpy code performs, in the same
order (no fast-math, no contraction into fused multiply-adds, every sum over a robot taken in the order of
the pairs), so the result is bit for bit that of ``nullspace._avoidance_numpy``:
``tests/test_avoidance_speed.py`` checks both against results recorded from the rule before this module.

Three kernels, one per phase, so that their times can be reported apart (``skyherd bench --avoidance``):
``select_pairs`` (rules 1-2), ``find_thirds`` (rule 3), ``triad_lambdas`` (rules 4-6 and the sum of u^);
``own_view`` runs the three for one robot's own view in one call (what a robot process decides on).
The world's neighbour sensor uses two more, under the same rules: ``filter_pairs`` and ``max_moved2`` (its
exact test and its Verlet list's staleness test).
Compiled on first use and cached on disk (``cache=True``). ``available()`` is False when numba is missing,
its JIT is disabled (``NUMBA_DISABLE_JIT=1``) or compilation fails; ``nullspace`` then falls back to numpy
with a ``JitFallbackWarning``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

try:
    import numba

    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    _DISABLED = bool(getattr(numba.config, "DISABLE_JIT", False))
    _REASON = "numba's JIT is disabled (NUMBA_DISABLE_JIT)"
except ImportError as _exc:  # pragma: no cover - numba is a dependency

    def _jit(f: Any) -> Any:
        return f

    _DISABLED = True
    _REASON = f"numba is not installed ({_exc})"

_STATE: dict[str, Any] = {}


class JitFallbackWarning(RuntimeWarning):
    """The compiled triad kernels are unavailable; the rule runs in numpy (same result, slower)."""


def _compile() -> dict[str, Callable[..., Any]] | None:
    """The kernels, compiled (or loaded from numba's cache) by one call each on a tiny team."""
    if _DISABLED:
        _STATE["reason"] = _REASON
        return None
    try:
        x = np.array([0.0, 0.43, 0.9])
        y = np.array([0.0, 0.0, 0.3])
        cand = np.array([[0, 1]], np.int64)
        filter_pairs(x, y, cand, 0.25)
        max_moved2(x, y, x, y)
        pairs, dx, dy, d2, mx, my, near, _danger, act = select_pairs(x, y, cand, 0.25, 0.2025)
        ak, ok, _done = find_thirds(x, y, pairs, dx, dy, mx, my, near, act, 1.0, 0.2704, 100)
        triad_lambdas(x, y, pairs, dx, dy, d2, act, ak, ok, 0.8, 0.5, 0.1)
        own_view(
            0.0, 0.0, np.array([[0.43, 0.0], [0.9, 0.3]]), 9.0, 0.25, 0.2025, 1.0, 0.2704, 0.8, 0.5, 0.1, 32
        )
    except Exception as exc:  # noqa: BLE001 - any compiler failure means: use numpy
        _STATE["reason"] = f"numba could not compile the triad kernels ({type(exc).__name__}: {exc})"
        return None
    return {
        "filter_pairs": filter_pairs,
        "max_moved2": max_moved2,
        "select_pairs": select_pairs,
        "find_thirds": find_thirds,
        "triad_lambdas": triad_lambdas,
        "own_view": own_view,
    }


def kernels() -> dict[str, Callable[..., Any]] | None:
    """The compiled kernels, or None (with one ``JitFallbackWarning``) when they are unavailable."""
    if "kernels" not in _STATE:
        _STATE["kernels"] = _compile()
        if _STATE["kernels"] is None:
            warnings.warn(
                f"the triad rule runs in numpy: {_STATE['reason']}", JitFallbackWarning, stacklevel=3
            )
    k: dict[str, Callable[..., Any]] | None = _STATE["kernels"]
    return k


def available() -> bool:
    """Whether the compiled kernels can be used."""
    return kernels() is not None


@_jit
def filter_pairs(x: Array, y: Array, cand: NDArray[np.int64], r2: float) -> NDArray[np.int64]:
    """The candidate pairs whose dx * dx + dy * dy < r2, in their order (``nullspace._exact``)."""
    m = cand.shape[0]
    keep = np.empty(m, np.bool_)
    c = 0
    for e in range(m):
        a, b = cand[e, 0], cand[e, 1]
        dx = x[b] - x[a]
        dy = y[b] - y[a]
        k = dx * dx + dy * dy < r2
        keep[e] = k
        c += k
    out = np.empty((c, 2), np.int64)
    c = 0
    for e in range(m):
        if keep[e]:
            out[c, 0] = cand[e, 0]
            out[c, 1] = cand[e, 1]
            c += 1
    return out


@_jit
def max_moved2(x: Array, y: Array, rx: Array, ry: Array) -> float:
    """max (x - rx)^2 + (y - ry)^2 over the robots (the Verlet list's staleness test)."""
    best = 0.0
    for v in range(x.size):
        dx = x[v] - rx[v]
        dy = y[v] - ry[v]
        d = dx * dx + dy * dy
        if d > best:
            best = d
    return best


@_jit
def _less(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> bool:
    """(a0, a1, a2) < (b0, b1, b2) lexicographically."""
    if a0 != b0:
        return a0 < b0
    if a1 != b1:
        return a1 < b1
    return a2 < b2


@_jit
def select_pairs(x: Array, y: Array, cand: NDArray[np.int64], reach2: float, dang2: float) -> tuple[Any, ...]:
    """The exact distance test and rules 1-2, in three passes over the pairs.

    Keeps the candidate pairs with dx * dx + dy * dy < reach2, in their order (``nullspace._exact``), with
    their dx, dy, d2 and midpoint; marks the robots near and in danger (d2 < dang2). A pair acts when its
    key (d2, m_x, m_y) is the smallest key at both of its robots (r1) and no robot near either of them has
    a smaller one: the two-hop minimum of ``nullspace._lexmin_at``, without building it. Returns
    (pairs, dx, dy, d2, m_x, m_y, near, danger, acting pairs' indices).
    """
    n, mc = x.size, cand.shape[0]
    pairs = np.empty((mc, 2), np.int64)
    dx = np.empty(mc)
    dy = np.empty(mc)
    d2 = np.empty(mc)
    mx = np.empty(mc)
    my = np.empty(mc)
    near = np.zeros(n, np.bool_)
    danger = np.zeros(n, np.bool_)
    r1 = np.empty((n, 3))
    m = 0
    for e in range(mc):
        i, j = cand[e, 0], cand[e, 1]
        xi, yi, xj, yj = x[i], y[i], x[j], y[j]
        ex = xj - xi
        ey = yj - yi
        dd = ex * ex + ey * ey
        if not dd < reach2:
            continue
        cx = 0.5 * (xi + xj)
        cy = 0.5 * (yi + yj)
        pairs[m, 0], pairs[m, 1] = i, j
        dx[m], dy[m], d2[m], mx[m], my[m] = ex, ey, dd, cx, cy
        m += 1
        if dd < dang2:
            danger[i] = True
            danger[j] = True
        if not near[i] or _less(dd, cx, cy, r1[i, 0], r1[i, 1], r1[i, 2]):
            r1[i, 0], r1[i, 1], r1[i, 2] = dd, cx, cy
        if not near[j] or _less(dd, cx, cy, r1[j, 0], r1[j, 1], r1[j, 2]):
            r1[j, 0], r1[j, 1], r1[j, 2] = dd, cx, cy
        near[i] = True
        near[j] = True
    # a robot with a near neighbour whose smallest key is smaller than its own: no pair of it acts
    beaten = np.zeros(n, np.bool_)
    for e in range(m):
        i, j = pairs[e, 0], pairs[e, 1]
        if _less(r1[j, 0], r1[j, 1], r1[j, 2], r1[i, 0], r1[i, 1], r1[i, 2]):
            beaten[i] = True
        elif _less(r1[i, 0], r1[i, 1], r1[i, 2], r1[j, 0], r1[j, 1], r1[j, 2]):
            beaten[j] = True
    act = np.empty(m, np.int64)
    count = 0
    for e in range(m):
        i, j = pairs[e, 0], pairs[e, 1]
        if beaten[i] or beaten[j]:
            continue
        dd, cx, cy = d2[e], mx[e], my[e]
        if dd == r1[i, 0] and dd == r1[j, 0] and cx == r1[i, 1] and cx == r1[j, 1]:
            if cy == r1[i, 2] and cy == r1[j, 2]:
                act[count] = e
                count += 1
    return pairs[:m], dx[:m], dy[:m], d2[:m], mx[:m], my[:m], near, danger, act[:count]


@_jit
def find_thirds(
    x: Array,
    y: Array,
    pairs: NDArray[np.int64],
    dx: Array,
    dy: Array,
    mx: Array,
    my: Array,
    near: NDArray[np.bool_],
    act: NDArray[np.int64],
    rho: float,
    clear: float,
    max_cells: int,
) -> tuple[NDArray[np.int64], NDArray[np.bool_], bool]:
    """Rule 3: per acting pair the free robot k within rho of the midpoint, at least sqrt(clear) from
    i and j, with the largest |dx (m_x - x_k) + dy (m_y - y_k)|, then the smallest x, then the
    smallest y; ``ok`` where that score is positive. The free robots are sorted into square cells of
    side slightly above rho (a counting sort, their coordinates copied in cell order); a midpoint's
    candidates are in its cell and the eight around it, and the exact test of ``nullspace._free_within``
    decides. Returns (k, ok, done): done is False, and nothing computed, when the cells would exceed
    ``max_cells`` (a team spread far wider than it is dense; the caller then uses the numpy search).
    """
    na = act.size
    ak = np.zeros(na, np.int64)
    ok = np.zeros(na, np.bool_)
    n = x.size
    x0 = np.inf
    y0 = np.inf
    x1 = -np.inf
    y1 = -np.inf
    nfree = 0
    for v in range(n):
        if not near[v]:
            nfree += 1
            xv, yv = x[v], y[v]
            if xv < x0:
                x0 = xv
            if xv > x1:
                x1 = xv
            if yv < y0:
                y0 = yv
            if yv > y1:
                y1 = yv
    if nfree == 0 or na == 0:
        return ak, ok, True
    h = rho * (1.0 + 1e-6)
    ncx = int(np.floor((x1 - x0) / h)) + 1
    ncy = int(np.floor((y1 - y0) / h)) + 1
    if ncx * ncy > max_cells:
        return ak, ok, False
    start = np.zeros(ncx * ncy + 1, np.int64)
    cell = np.empty(nfree, np.int64)
    f = 0
    for v in range(n):
        if not near[v]:
            c = int(np.floor((x[v] - x0) / h)) * ncy + int(np.floor((y[v] - y0) / h))
            cell[f] = c
            start[c + 1] += 1
            f += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    fid = np.empty(nfree, np.int64)
    fxs = np.empty(nfree)
    fys = np.empty(nfree)
    f = 0
    for v in range(n):
        if not near[v]:
            c = cell[f]
            p = fill[c]
            fid[p] = v
            fxs[p] = x[v]
            fys[p] = y[v]
            fill[c] += 1
            f += 1
    rr = rho * rho
    for t in range(na):
        e = act[t]
        i, j = pairs[e, 0], pairs[e, 1]
        xi, yi, xj, yj = x[i], y[i], x[j], y[j]
        cx, cy, ex, ey = mx[e], my[e], dx[e], dy[e]
        fx = np.floor((cx - x0) / h)
        fy = np.floor((cy - y0) / h)
        if fx < -1 or fx > ncx or fy < -1 or fy > ncy:
            continue  # no free robot within rho
        gx = int(fx)
        gy = int(fy)
        found = False
        bs = 0.0
        bx = 0.0
        by = 0.0
        bk = 0
        for ux in range(max(gx - 1, 0), min(gx + 2, ncx)):
            lo = start[ux * ncy + max(gy - 1, 0)]
            hi = start[ux * ncy + min(gy + 2, ncy)]
            for p in range(lo, hi):
                kx, ky = fxs[p], fys[p]
                ddx = kx - cx
                ddy = ky - cy
                if not ddx * ddx + ddy * ddy < rr:
                    continue
                sx = xi - kx
                sy = yi - ky
                if not sx * sx + sy * sy >= clear:
                    continue
                sx = xj - kx
                sy = yj - ky
                if not sx * sx + sy * sy >= clear:
                    continue
                sc = abs(ex * (cx - kx) + ey * (cy - ky))
                if not found or _less(-sc, kx, ky, -bs, bx, by):
                    found = True
                    bs, bx, by, bk = sc, kx, ky, fid[p]
        if found:
            ak[t] = bk
            ok[t] = bs > 0
    return ak, ok, True


@_jit
def triad_lambdas(
    x: Array,
    y: Array,
    pairs: NDArray[np.int64],
    dx: Array,
    dy: Array,
    d2: Array,
    act: NDArray[np.int64],
    ak: NDArray[np.int64],
    ok_in: NDArray[np.bool_],
    coef: float,
    big: float,
    cap: float,
) -> tuple[Array, NDArray[np.int64], Array]:
    """Rules 4-6 and the sum: lambda with the sign of Eq. 18, zero when the triad would bring i or j
    closer to another robot near it, capped; u^ (N, 2) summed over the triads in the pairs' order.
    Returns (u^, triads (T, 3), lambdas (T,))."""
    n, m, na = x.size, pairs.shape[0], act.size
    ok = ok_in.copy()
    lam = np.empty(na)
    w = np.empty((na, 6))
    member = np.full(n, -1, np.int64)
    is_act = np.zeros(m, np.bool_)
    wx = np.empty(n)  # read only where member >= 0
    wy = np.empty(n)
    for t in range(na):
        e = act[t]
        a, b, k = pairs[e, 0], pairs[e, 1], ak[t]
        kx, ky = x[k], y[k]
        xa, ya, xb, yb = x[a], y[a], x[b], y[b]
        p = xa - kx
        q = ya - ky
        r = xb - kx
        s = yb - ky
        g = (p * p + q * q) - (r * r + s * s)
        if g == 0:
            ok[t] = False
        gain = coef * (big / math.sqrt(d2[e]) - 1.0)
        if not gain > 0.0:
            gain = 0.0
        sg = 1.0 if g > 0 else (-1.0 if g < 0 else 0.0)
        lam[t] = sg * gain
        w[t, 0], w[t, 1] = xb - kx, yb - ky
        w[t, 2], w[t, 3] = kx - xa, ky - ya
        w[t, 4], w[t, 5] = xa - xb, ya - yb
        member[a] = t
        member[b] = t
        is_act[e] = True
    for t in range(na):
        e = act[t]
        a, b = pairs[e, 0], pairs[e, 1]
        wx[a], wy[a] = w[t, 0], w[t, 1]
        wx[b], wy[b] = w[t, 2], w[t, 3]
    blocked = np.zeros(na, np.bool_)
    for e in range(m):
        if is_act[e]:
            continue
        a, b = pairs[e, 0], pairs[e, 1]
        ta = member[a]
        if ta >= 0:
            # d/dt |q_a - q_b|^2 / 2 = u_a . (q_a - q_b), with q_a - q_b = -(dx, dy)
            rate = lam[ta] * (wx[a] * (-dx[e]) + wy[a] * (-dy[e]))
            if rate < 0:
                blocked[ta] = True
        tb = member[b]
        if tb >= 0:
            rate = lam[tb] * (wx[b] * dx[e] + wy[b] * dy[e])
            if rate < 0:
                blocked[tb] = True
    count = 0
    for t in range(na):
        ok[t] = ok[t] and not blocked[t]
        ni = w[t, 0] * w[t, 0] + w[t, 1] * w[t, 1]
        nj = w[t, 2] * w[t, 2] + w[t, 3] * w[t, 3]
        nk = w[t, 4] * w[t, 4] + w[t, 5] * w[t, 5]
        top = max(ni, nj, nk)
        reach = abs(lam[t]) * math.sqrt(top)
        lam[t] = lam[t] * min(1.0, cap / max(reach, 1e-300))
        if not ok[t]:
            lam[t] = 0.0
        if ok[t] and lam[t] != 0:
            count += 1
    u = np.zeros((n, 2))
    tri = np.empty((count, 3), np.int64)
    out = np.empty(count)
    c = 0
    # u^ summed as numpy's np.bincount sums it: per robot in the order of the triads (a robot of a
    # pair is in one triad only; only a third can be in several)
    for t in range(na):
        if ok[t] and lam[t] != 0:
            e = act[t]
            a, b, k = pairs[e, 0], pairs[e, 1], ak[t]
            tri[c, 0], tri[c, 1], tri[c, 2] = a, b, k
            lt = lam[t]
            out[c] = lt
            u[a, 0] += lt * w[t, 0]
            u[a, 1] += lt * w[t, 1]
            u[b, 0] += lt * w[t, 2]
            u[b, 1] += lt * w[t, 3]
            u[k, 0] += lt * w[t, 4]
            u[k, 1] += lt * w[t, 5]
            c += 1
    return u, tri, out


@_jit
def own_view(
    qx: float,
    qy: float,
    nb: Array,
    radius2: float,
    reach2: float,
    dang2: float,
    rho: float,
    clear: float,
    coef: float,
    big: float,
    cap: float,
    most: int,
) -> tuple[float, float, bool, bool]:
    """One robot's rule on its own view, in one call: (u^_x, u^_y, in danger, done) of the robot at
    (qx, qy) with the neighbours ``nb`` (K, 2) within ``radius2`` (squared) of it.

    The view is the robot first, then its neighbours in their order (``ground.avoidance._view``); its
    candidate pairs are every pair i < j in ``np.triu_indices`` order (``nullspace.near_pairs`` up to
    ``SMALL_TEAM`` robots); then the three phases of ``_avoidance_jit``, the same kernels on the same
    inputs, so the same result to the bit. done is False, and nothing computed, when the view holds more
    than ``most`` robots (``near_pairs`` would search them with a k-d tree, in another order) or the third
    search declined (``find_thirds``): the caller then runs ``nullspace.avoidance_from_pairs``."""
    k = nb.shape[0]
    x = np.empty(k + 1)
    y = np.empty(k + 1)
    x[0], y[0] = qx, qy
    n = 1
    for r in range(k):
        ex = nb[r, 0] - qx
        ey = nb[r, 1] - qy
        if ex * ex + ey * ey <= radius2:
            x[n], y[n] = nb[r, 0], nb[r, 1]
            n += 1
    if n < 2:
        return 0.0, 0.0, False, True
    if n > most:
        return 0.0, 0.0, False, False
    x, y = x[:n], y[:n]
    cand = np.empty((n * (n - 1) // 2, 2), np.int64)
    e = 0
    for i in range(n):
        for j in range(i + 1, n):
            cand[e, 0], cand[e, 1] = i, j
            e += 1
    pairs, dx, dy, d2, mx, my, near, danger, act = select_pairs(x, y, cand, reach2, dang2)
    ak, ok, done = find_thirds(x, y, pairs, dx, dy, mx, my, near, act, rho, clear, 8 * n + 65536)
    if not done:
        return 0.0, 0.0, False, False
    u, _tri, _lam = triad_lambdas(x, y, pairs, dx, dy, d2, act, ak, ok, coef, big, cap)
    return u[0, 0], u[0, 1], danger[0], True
