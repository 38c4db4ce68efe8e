"""Collision avoidance in the null space of d phi, from triads of robots (Section III-B, Eqs. 12-19).

Each robot adds u^_i to its abstract term u~_i (Eqs. 15-16). u^ is a sum of triad motions
u_i = lambda (q_j - q_k), u_j = lambda (q_k - q_i), u_k = lambda (q_i - q_j) (Eqs. 13-14), each of which
leaves the team's mean and covariance unchanged for any N (MATH.md section 3), so avoidance never
disturbs the abstract state. The paper builds one triad; for large teams it leaves the decomposition
open. This module's rule, which every robot applies to what it senses and nothing else:

1. **Danger** (Eq. 12): a pair is in danger when |q_i - q_j| < D = 2 epsilon + delta. The triads act
   ahead of it, on every pair *near*: closer than the reach R = D + ``lookahead``. A robot with no neighbour
   near is *free*.
2. **Which pairs act.** Every near pair has the key (|q_ij|^2, m_x, m_y), m its midpoint, compared
   lexicographically (closest first). A pair *acts* when its key is the smallest among all near pairs
   that touch i, j, or a robot near i or j. So no two acting pairs share a robot or are near each other's
   robots.
3. **Which third.** Among the *free* robots within rho of the midpoint and at least
   R + ``third_clearance`` from both i and j (the triad shortens one of the third's sides as it widens
   the pair), the third k is the one with the largest |(q_j - q_i) . (m - q_k)|: the separation rate of
   MATH.md section 4 is lambda (|q_i - q_k|^2 - |q_j - q_k|^2) = 2 lambda (q_i - q_j) . (m - q_k). Ties
   go to the smallest (x, y). No such free robot off the bisector: the pair does not act.
4. **lambda**: the magnitude of Eq. 19 with R in place of 2 eps + delta, alpha 2 eps / R (R / |q_ij| - 1),
   with the sign of |q_i - q_k|^2 - |q_j - q_k|^2, which makes (u^_i - u^_j) . (q_i - q_j) >= 0 (Eq. 18).
5. **No harm to other pairs** (Eq. 17 for the whole neighbourhood): if the triad would bring i or j closer
   to any other robot near it, lambda = 0. That robot moves by no other triad (rule 2) and the third is
   free, so no near pair (and so no pair in danger) is ever brought closer by u^.
6. **Speed cap**: |lambda| is reduced so that no member of the triad gets more than ``speed_cap`` from it.

Every quantity in the rule depends only on positions within ``required_sensing_radius`` of the robot that
uses it (5 R with the default rho = 2 R), and every member of a triad evaluates the same formulas on the
same numbers, so all three agree on the triad and on lambda bit for bit. ``avoidance_from_pairs`` evaluates
the rule on any set of positions: one robot runs it on its own view (``skyherd.ground.avoidance``), the
simulator once on the whole team (``skyherd.sim.team``); they agree robot by robot.

The abstract term needs limiting too (Eq. 15 with authority): no null-space motion can separate a packed
cluster that the abstract field compresses (the triads conserve the sum of squared distances). A robot in
danger (closer than D to a neighbour; not merely near) therefore keeps only the non-compressive part of
the field, u~_i = mu_dot + A_+ (q_i - mu), with A_+ the positive semi-definite part of the symmetric field
matrix A (``abstraction.field.noncompressive_part``): between two robots in danger the abstract term then
gives (u~_i - u~_j) . q_ij = q_ij^T A_+ q_ij >= 0.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from skyherd.errors import ConfigurationError, ScenarioError

Array = NDArray[np.float64]
Method = Literal["triads", "repulsion", "separation"]


@dataclass(frozen=True)
class AvoidanceConfig:
    """Parameters of the avoidance rule (module docstring).

    ``epsilon`` is the robot's disc radius r + L, ``delta`` the safety margin of Eq. 12, ``lookahead`` how
    far beyond D = 2 eps + delta the triads act (m; default delta), ``alpha`` the
    gain of Eq. 19 (1/s), ``third_radius`` rho (default 2 R), ``third_clearance`` how far beyond R the third
    must be from both robots of the pair (m), ``sensing_radius`` the radius within which
    a robot senses its neighbours (default: the smallest that the rule needs), ``speed_cap`` the largest
    speed one triad gives one robot (m/s). ``method = "repulsion"`` is the baseline: plain pairwise
    repulsion with the same gain, not in the null space. ``method = "separation"`` is that repulsion with
    the harm test of rule 5 for each robot alone (``_separation``): not in the null space either, meant to
    be used with the aerial robot's compensation (``abstract_velocity``, docs/avoidance.md).
    """

    epsilon: float = 0.20
    delta: float = 0.05
    alpha: float = 1.0
    third_radius: float | None = None
    sensing_radius: float | None = None
    speed_cap: float = 0.1
    method: Method = "triads"
    third_clearance: float = 0.02
    lookahead: float | None = None

    def __post_init__(self) -> None:
        if self.lookahead is not None and not self.lookahead >= 0:
            raise ScenarioError(f"avoidance.lookahead must be non-negative, got {self.lookahead!r}")
        if not self.third_clearance >= 0:
            raise ScenarioError(
                f"avoidance.third_clearance must be non-negative, got {self.third_clearance!r}"
            )
        for name in ("epsilon", "alpha", "speed_cap"):
            if not getattr(self, name) > 0:
                raise ScenarioError(f"avoidance.{name} must be positive, got {getattr(self, name)!r}")
        if not self.delta >= 0:
            raise ScenarioError(f"delta must be non-negative, got {self.delta!r}")
        if self.third_radius is not None and not self.third_radius > 0:
            raise ScenarioError(f"avoidance.third_radius must be positive, got {self.third_radius!r}")
        if self.method not in ("triads", "repulsion", "separation"):
            raise ScenarioError(
                f"avoidance.method must be 'triads', 'repulsion' or 'separation', got {self.method!r}"
            )
        if self.sensing_radius is not None and self.sensing_radius < self.required_sensing_radius:
            raise ScenarioError(
                f"avoidance.sensing_radius {self.sensing_radius:g} m is too short: the triad rule needs "
                f"every robot to sense at least {self.required_sensing_radius:.4g} m "
                f"(max(3 R, rho + 2.5 R, 2 rho + R) with R = {self.reach:g} m, rho = {self.rho:g} m)"
            )

    @property
    def danger(self) -> float:
        """D = 2 epsilon + delta (Eq. 12)."""
        return 2 * self.epsilon + self.delta

    @property
    def reach(self) -> float:
        """R = D + lookahead: the triads act on every pair closer than R."""
        return self.danger + (self.delta if self.lookahead is None else self.lookahead)

    @property
    def rho(self) -> float:
        """Radius around a pair's midpoint in which its third is chosen."""
        return 2.0 * self.reach if self.third_radius is None else self.third_radius

    @property
    def required_sensing_radius(self) -> float:
        """The reach of the rule: max(3 R, rho + 2.5 R, 2 rho + R).

        See ``skyherd.ground.avoidance.robot_avoidance``.
        """
        d, rho = self.reach, self.rho
        return max(3 * d, rho + 2.5 * d, 2 * rho + d)

    @property
    def radius(self) -> float:
        """The sensing radius in use."""
        return self.required_sensing_radius if self.sensing_radius is None else self.sensing_radius

    def kernel_numbers(self) -> tuple[float, float, float, float, float, float, float]:
        """(R^2, D^2, rho, (R + third clearance)^2, alpha 2 eps / R, R, speed cap): the compiled rule's
        numbers (``triad_kernel``), formed as ``_avoidance_jit`` forms them; kept once per config."""
        return _kernel_numbers(self)


@functools.cache
def _kernel_numbers(config: AvoidanceConfig) -> tuple[float, float, float, float, float, float, float]:
    eps2, big = 2 * config.epsilon, config.reach
    return (
        float(big * big),
        float(config.danger * config.danger),
        float(config.rho),
        float((big + config.third_clearance) ** 2),
        float(config.alpha * (eps2 / big)),
        float(big),
        float(config.speed_cap),
    )


@dataclass(frozen=True)
class AvoidanceResult:
    """u^ (N, 2), which robots are in danger (closer than D to a neighbour, Eq. 12) (N,), and the triads
    that acted: (T, 3) indices (i, j, k) with their lambdas (T,)."""

    u_hat: Array
    danger: NDArray[np.bool_]
    triads: NDArray[np.int64]
    lam: Array
    seconds: dict[str, float] = field(default_factory=dict, compare=False, repr=False)
    """Wall time of the rule's phases (``select``, ``third``, ``lambda``; ``rule`` in numpy), s, and this
    process's CPU time of each (``select_cpu``, ...)."""


def triad_gain(dist: ArrayLike, config: AvoidanceConfig) -> Array:
    """|lambda| of Eq. 19 with the reach R for 2 eps + delta: alpha 2 eps / R (R / d - 1), zero from R on."""
    dist = np.asarray(dist, dtype=float)
    eps2, big = 2 * config.epsilon, config.reach
    gain: Array = np.maximum(config.alpha * (eps2 / big) * (big / dist - 1.0), 0.0)
    return gain


def danger_pairs(q: Array, config: AvoidanceConfig) -> NDArray[np.int64]:
    """All pairs (i, j), i < j, with |q_i - q_j|^2 < D^2 (in danger, Eq. 12), by a k-d tree."""
    pairs = cKDTree(q).query_pairs(config.danger, output_type="ndarray")
    return _exact(q[:, 0], q[:, 1], pairs.astype(np.int64, copy=False), config.danger)


SMALL_TEAM = 32
"""Up to this many robots (one robot's own view, typically) ``near_pairs`` tests every pair: building a
k-d tree costs more than the N (N - 1) / 2 distances."""


@functools.cache
def _every_pair(n: int) -> NDArray[np.int64]:
    """Every pair (i, j), i < j, of n robots, (n (n - 1) / 2, 2); kept per n (read-only)."""
    i, j = np.triu_indices(n, 1)
    pairs = np.ascontiguousarray(np.column_stack([i, j]).astype(np.int64))
    pairs.setflags(write=False)
    return pairs


def near_pairs(q: Array, config: AvoidanceConfig) -> NDArray[np.int64]:
    """All pairs (i, j), i < j, with |q_i - q_j|^2 < R^2 (the triads' input), by a k-d tree (by testing
    every pair up to ``SMALL_TEAM`` robots). The rule's result does not depend on the pairs' order."""
    if q.shape[0] <= SMALL_TEAM:
        pairs = _every_pair(q.shape[0])
    else:
        pairs = cKDTree(q).query_pairs(config.reach, output_type="ndarray").astype(np.int64, copy=False)
    return _exact(q[:, 0], q[:, 1], pairs, config.reach)


def _exact(x: Array, y: Array, pairs: NDArray[np.int64], radius: float) -> NDArray[np.int64]:
    """The pairs whose squared distance, computed as the rule computes it, is below radius^2."""
    i, j = pairs[:, 0], pairs[:, 1]
    dx = x[j] - x[i]
    dy = y[j] - y[i]
    return pairs[dx * dx + dy * dy < radius * radius]


def _lexmin_at(n: int, idx: NDArray[np.int64], src: NDArray[np.int64], keys: list[Array]) -> list[Array]:
    """Per index in [0, n), the lexicographically smallest key tuple among the entries with that index
    (+inf where there are none), one array per key component. Entry e has index idx[e] and the key
    (keys[0][src[e]], keys[1][src[e]], ...); later components are only compared among entries tied so far.
    """
    out = []
    sel: NDArray[np.int64] | None = None
    for key in keys:
        r = np.full(n, np.inf)
        if sel is None:
            vals = key[src]
            np.minimum.at(r, idx, vals)
            sel = np.flatnonzero(vals == r[idx])
        else:
            ii, vals = idx[sel], key[src[sel]]
            np.minimum.at(r, ii, vals)
            sel = sel[vals == r[ii]]
        out.append(r)
    return out


def avoidance_from_pairs(
    q: ArrayLike, pairs: ArrayLike, config: AvoidanceConfig, exact: bool = False, jit: bool | None = None
) -> AvoidanceResult:
    """The rule of the module docstring, for all robots q (N, 2) given the near pairs (E, 2).

    ``pairs`` may hold extra pairs (they are filtered by the exact distance test, unless ``exact`` says
    they already were, by the same formula) but must contain every pair closer than R, each once.
    ``jit``: evaluate the triads with the compiled kernels of ``skyherd.abstraction.triad_kernel`` (None:
    when they are available) or in numpy (False); both give the same result bit for bit.
    """
    if config.method == "triads" and jit is not False:
        from skyherd.abstraction import triad_kernel

        kern = triad_kernel.kernels()
        if kern is not None:
            return _avoidance_jit(kern, q, pairs, config, exact)
        if jit:
            raise ConfigurationError("the compiled triad kernels are unavailable (see JitFallbackWarning)")
    t0, c0 = time.perf_counter(), time.process_time()
    res = _avoidance_numpy(q, pairs, config, exact)
    res.seconds["rule"] = time.perf_counter() - t0
    res.seconds["rule_cpu"] = time.process_time() - c0
    return res


def _avoidance_jit(
    kern: dict[str, Any], q: ArrayLike, pairs: ArrayLike, config: AvoidanceConfig, exact: bool
) -> AvoidanceResult:
    """``_avoidance_numpy`` for the triads, by the compiled kernels (same operations, same order)."""
    t0, c0 = time.perf_counter(), time.process_time()
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    x, y = np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1])
    cand = np.ascontiguousarray(np.asarray(pairs, dtype=np.int64).reshape(-1, 2))
    reach2, dang2, rho, clear, coef, big, cap = config.kernel_numbers()
    if exact:
        reach2 = np.inf
    near_ij, dx, dy, d2, mx, my, near, danger, act = kern["select_pairs"](x, y, cand, reach2, dang2)
    t1, c1 = time.perf_counter(), time.process_time()
    ak, ok, done = kern["find_thirds"](x, y, near_ij, dx, dy, mx, my, near, act, rho, clear, 8 * n + 65536)
    if not done:
        ak, ok = _thirds_numpy(x, y, near_ij, dx, dy, mx, my, near, act, rho, clear)
    t2, c2 = time.perf_counter(), time.process_time()
    u_hat, triads, lam = kern["triad_lambdas"](x, y, near_ij, dx, dy, d2, act, ak, ok, coef, big, cap)
    t3, c3 = time.perf_counter(), time.process_time()
    seconds = {"select": t1 - t0, "third": t2 - t1, "lambda": t3 - t2}
    seconds |= {"select_cpu": c1 - c0, "third_cpu": c2 - c1, "lambda_cpu": c3 - c2}
    return AvoidanceResult(u_hat, danger, triads, lam, seconds)


def _thirds_numpy(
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
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Rule 3 in numpy (strips and binary searches): (k, ok) per acting pair. The third of a pair is the free
    robot within rho of its midpoint, clear of both, with the largest score, then the smallest x, then the
    smallest y (one robot: free robots are never at the same point)."""
    free = np.flatnonzero(~near)
    ai, aj = pairs[act, 0], pairs[act, 1]
    amx, amy = mx[act], my[act]
    a_of, k_of = _free_within(x[free], y[free], amx, amy, rho)
    k_of = free[k_of]
    cx, cy = x[k_of], y[k_of]
    pi_, pj_ = ai[a_of], aj[a_of]
    room = (x[pi_] - cx) ** 2 + (y[pi_] - cy) ** 2 >= clear
    room &= (x[pj_] - cx) ** 2 + (y[pj_] - cy) ** 2 >= clear
    a_of, k_of, cx, cy = a_of[room], k_of[room], cx[room], cy[room]
    score = np.abs(dx[act][a_of] * (amx[a_of] - cx) + dy[act][a_of] * (amy[a_of] - cy))
    rec = np.arange(a_of.size)
    best = _lexmin_at(act.size, a_of, rec, [-score, cx, cy])
    win = rec[(-score == best[0][a_of]) & (cx == best[1][a_of]) & (cy == best[2][a_of])]
    ok = np.zeros(act.size, dtype=bool)
    ak = np.zeros(act.size, dtype=np.int64)
    ok[a_of[win]] = score[win] > 0
    ak[a_of[win]] = k_of[win]
    return ak, ok


def _avoidance_numpy(q: ArrayLike, pairs: ArrayLike, config: AvoidanceConfig, exact: bool) -> AvoidanceResult:
    """The rule in numpy: the reference the compiled kernels are tested against (and the repulsion)."""
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    x, y = np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1])
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if not exact:
        pairs = _exact(x, y, pairs, config.reach)
    i, j = pairs[:, 0], pairs[:, 1]
    u_hat = np.zeros((n, 2))
    if pairs.shape[0] == 0:
        return AvoidanceResult(u_hat, np.zeros(n, dtype=bool), np.empty((0, 3), np.int64), np.empty(0))
    xi, yi, xj, yj = x[i], y[i], x[j], y[j]
    dx = xj - xi
    dy = yj - yi
    d2 = dx * dx + dy * dy
    danger = np.zeros(n, dtype=bool)
    close = d2 < config.danger * config.danger
    danger[i[close]] = True
    danger[j[close]] = True
    none = AvoidanceResult(u_hat, danger, np.empty((0, 3), np.int64), np.empty(0))
    if config.method == "repulsion":
        return _repulsion(n, i, j, dx, dy, d2, danger, config)
    if config.method == "separation":
        return _separation(_repulsion(n, i, j, dx, dy, d2, danger, config), i, j, dx, dy, close)

    # rule 2: pairs whose key is the smallest of their two-hop neighbourhood
    near = np.zeros(n, dtype=bool)
    near[i] = True
    near[j] = True
    free = np.flatnonzero(~near)
    if free.size == 0:
        return none
    mx = 0.5 * (xi + xj)
    my = 0.5 * (yi + yj)
    keys = [d2, mx, my]
    e_all = np.arange(pairs.shape[0])
    r1 = _lexmin_at(n, np.concatenate([i, j]), np.concatenate([e_all, e_all]), keys)
    near_idx = np.flatnonzero(near)
    r2 = _lexmin_at(n, np.concatenate([near_idx, i, j]), np.concatenate([near_idx, j, i]), r1)
    act = np.flatnonzero((d2 == r2[0][i]) & (d2 == r2[0][j]))
    for key, r in zip(keys[1:], r2[1:], strict=True):
        ka = key[act]
        act = act[(ka == r[i[act]]) & (ka == r[j[act]])]
    if act.size == 0:
        return none

    # rule 3: the third, among the free robots within rho of the midpoint, clear of both robots of the pair
    # (the triad shortens one of its sides as it widens the pair)
    ai, aj = i[act], j[act]
    clear = (config.reach + config.third_clearance) ** 2
    ak, ok = _thirds_numpy(x, y, pairs, dx, dy, mx, my, near, act, config.rho, clear)

    # rule 4: lambda of Eq. 19 with the sign of Eq. 18
    kx, ky = x[ak], y[ak]
    xa, ya, xb, yb = x[ai], y[ai], x[aj], y[aj]
    g = ((xa - kx) ** 2 + (ya - ky) ** 2) - ((xb - kx) ** 2 + (yb - ky) ** 2)
    ok &= g != 0
    lam = np.sign(g) * triad_gain(np.sqrt(d2[act]), config)
    wi = np.column_stack([xb - kx, yb - ky])
    wj = np.column_stack([kx - xa, ky - ya])
    wk = np.column_stack([xa - xb, ya - yb])

    # rule 5: no other pair in danger with i or j is brought closer
    member = np.full(n, -1, dtype=np.int64)
    member[ai] = np.arange(act.size)
    member[aj] = np.arange(act.size)
    blocked = np.zeros(act.size, dtype=bool)
    is_act = np.zeros(pairs.shape[0], dtype=bool)
    is_act[act] = True
    w_of = np.zeros((n, 2))
    w_of[ai], w_of[aj] = wi, wj
    for end, _other, sgn in ((i, j, 1.0), (j, i, -1.0)):
        t = member[end]
        hit = np.flatnonzero((t >= 0) & ~is_act)
        if hit.size:
            e, tt = end[hit], t[hit]
            # d/dt |q_end - q_other|^2 / 2 = u_end . (q_end - q_other), with q_end - q_other = -sgn (dx, dy)
            rate = lam[tt] * (w_of[e, 0] * (-sgn * dx[hit]) + w_of[e, 1] * (-sgn * dy[hit]))
            blocked[tt[rate < 0]] = True
    ok &= ~blocked

    # rule 6: speed cap
    reach = np.abs(lam) * np.sqrt(np.maximum.reduce([(w * w).sum(axis=1) for w in (wi, wj, wk)]))
    lam = lam * np.minimum(1.0, config.speed_cap / np.maximum(reach, 1e-300))
    lam = np.where(ok, lam, 0.0)
    keep = np.flatnonzero(ok & (lam != 0))
    if keep.size == 0:
        return none
    lam, ai, aj, ak = lam[keep], ai[keep], aj[keep], ak[keep]
    wi, wj, wk = wi[keep], wj[keep], wk[keep]
    idx = np.concatenate([ai, aj, ak])
    for c in range(2):
        vals = np.concatenate([lam * wi[:, c], lam * wj[:, c], lam * wk[:, c]])
        u_hat[:, c] = np.bincount(idx, weights=vals, minlength=n)
    return AvoidanceResult(u_hat, danger, np.column_stack([ai, aj, ak]), lam)


def _free_within(
    fx: Array, fy: Array, mx: Array, my: Array, rho: float
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Every (midpoint, free robot) with |free - midpoint|^2 < rho^2, as two index arrays.

    The free robots are sorted by (strip of width rho in x, y); a midpoint's candidates are the free robots
    of its own strip and the two beside it whose y is within rho of its own (two binary searches per
    strip), and the exact test keeps those closer than rho. A sort and searches: cheaper than building
    k-d trees over both sets at every step.
    """
    if fx.size == 0 or mx.size == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    x0 = min(float(fx.min()), float(mx.min()))
    y0 = min(float(fy.min()), float(my.min()))
    span = max(float(fy.max()), float(my.max())) - y0 + 4.0 * rho + 1.0
    fcx = np.floor((fx - x0) / rho)
    key = fcx * span + (fy - y0)
    order = np.argsort(key)
    skey = key[order]
    mcx = np.floor((mx - x0) / rho)
    # the keys round at about 1e-16 of their size; the window is padded far beyond that; the exact test
    # decides
    pad = 1e-6 + 1e-12 * span * (float(max(fcx.max(), mcx.max())) + 2.0)
    probe = ((mcx[None, :] + np.array([-1.0, 0.0, 1.0])[:, None]) * span + (my - y0)[None, :]).ravel()
    lo = np.searchsorted(skey, probe - (rho + pad), "left")
    hi = np.searchsorted(skey, probe + (rho + pad), "right")
    cnt = hi - lo
    total = int(cnt.sum())
    idx = np.repeat(lo - (np.cumsum(cnt) - cnt), cnt) + np.arange(total)
    a_of = np.repeat(np.tile(np.arange(mx.size, dtype=np.int64), 3), cnt)
    k_of = order[idx].astype(np.int64, copy=False)
    ddx = fx[k_of] - mx[a_of]
    ddy = fy[k_of] - my[a_of]
    inside = ddx * ddx + ddy * ddy < rho * rho
    return a_of[inside], k_of[inside]


def _repulsion(
    n: int,
    i: NDArray[np.int64],
    j: NDArray[np.int64],
    dx: Array,
    dy: Array,
    d2: Array,
    danger: NDArray[np.bool_],
    config: AvoidanceConfig,
) -> AvoidanceResult:
    """Baseline: u^_i = sum_j lambda(|q_ij|) (q_i - q_j), lambda of Eq. 19, capped at ``speed_cap``.

    It separates every pair in danger but is not in the null space of d phi (it inflates the ellipse)."""
    lam = triad_gain(np.sqrt(d2), config)
    u_hat = np.empty((n, 2))
    for c, comp in enumerate((dx, dy)):
        push = lam * comp
        u_hat[:, c] = np.bincount(j, weights=push, minlength=n) - np.bincount(i, weights=push, minlength=n)
    speed = np.hypot(u_hat[:, 0], u_hat[:, 1])
    u_hat *= np.minimum(1.0, config.speed_cap / np.maximum(speed, 1e-300))[:, None]
    return AvoidanceResult(u_hat, danger, np.empty((0, 3), np.int64), np.empty(0))


def _separation(
    rep: AvoidanceResult,
    i: NDArray[np.int64],
    j: NDArray[np.int64],
    dx: Array,
    dy: Array,
    close: NDArray[np.bool_],
) -> AvoidanceResult:
    """The repulsion, kept only by robots it does not move towards any neighbour in danger with them.

    Each robot decides alone from its own view: with u^_i . (q_i - q_j) >= 0 for every j closer than D
    (else u^_i = 0), every pair in danger has (u^_i - u^_j) . (q_i - q_j) >= 0, and with the limited
    abstract term of the robots in danger (``ground.law``) u never brings such a pair closer (Eq. 17,
    robot by robot instead of triad by triad).
    """
    u = rep.u_hat
    ci, cj = i[close], j[close]
    cx, cy = dx[close], dy[close]
    # q_i - q_j = -(dx, dy)
    bad = np.zeros(u.shape[0], dtype=bool)
    bad[ci[u[ci, 0] * cx + u[ci, 1] * cy > 0]] = True
    bad[cj[u[cj, 0] * cx + u[cj, 1] * cy < 0]] = True
    u[bad] = 0.0
    return rep


def abstract_velocity(q: ArrayLike, a: ArrayLike, u: ArrayLike) -> Array:
    """d phi u (Eq. 9): the abstract velocity (mu_x, mu_y, theta, s1, s2 rates) that velocities u (N, 2)
    of the reference points q give the team, at the description a of its ellipse. O(N), no Jacobian built
    (``skyherd.abstraction.phi.jacobian`` @ u, row by row: MATH.md section 2)."""
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    a = np.asarray(a, dtype=float)
    n = q.shape[0]
    d = q - q.mean(axis=0)
    m = (u.T @ d) / (n - 1)
    sig_dot = m + m.T
    c, s = np.cos(a[2]), np.sin(a[2])
    r = np.array([[c, -s], [s, c]])
    body = r.T @ sig_dot @ r
    return np.array(
        [u[:, 0].sum() / n, u[:, 1].sum() / n, body[0, 1] / (a[3] - a[4]), body[0, 0], body[1, 1]]
    )


def null_space_residual(q: ArrayLike, u: ArrayLike) -> Array:
    """d phi u without the theta row's 1/(s1 - s2): (mu_x, mu_y, Sigma_xx, Sigma_xy, Sigma_yy) rates
    (5,), zero exactly when u is in the null space of d phi. O(N), no Jacobian built."""
    q = np.asarray(q, dtype=float)
    u = np.asarray(u, dtype=float)
    n = q.shape[0]
    d = q - q.mean(axis=0)
    m = (u.T @ d) / (n - 1)
    return np.array([u[:, 0].sum() / n, u[:, 1].sum() / n, 2 * m[0, 0], m[0, 1] + m[1, 0], 2 * m[1, 1]])
