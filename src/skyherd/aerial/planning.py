"""Planning in the abstract space: the aerial robot plans a(t) through the obstacles (Section I of the paper).

The team is steered by five numbers, so the aerial robot plans in their space: mu in R^2, the orientation
theta, and the shape as (log s1, log s2), with the packing bound sqrt(s1 s2) >= s_min (``admissible``) as
a constraint. A state is valid only if the team's **actual robots** are clear in it, as the aerial robot
predicts them from one observation: without avoidance the minimum-norm field moves the team by an affine
map, q_i - mu = M (q_i(0) - mu(0)) with dM/dt = A M (MATH.md section 7). In a state alone the planner
predicts M as the symmetric map with M Sigma0 M = Sigma (exact on a path of fixed axes); a finished path is
then checked independently by integrating dM/dt = A M along it (``check_plan``), and replanned if that
check fails. Every predicted robot's disc, grown by ``margin`` (the room left for avoidance and estimation
error), must be clear of the obstacles and of every other robot.

A wall's gap is passed at a **passage shape** (a shear and stretch of the team that fits the opening with
every pair apart, ``AbstractPlanner.passage``); an elongated team contracts in place to a nearly round
shape before it turns (a turning file would sweep its ends through the walls), so a path through doors
at different angles is: contract, turn nearly round, stretch to the next door's shape, pass it.

The planner is OMPL's (RRT-Connect by default; ``ompl.base`` / ``ompl.geometric``). The path is
time-parameterised so that the fastest robot (bounded from the abstract state as the controller bounds it,
``controller.fastest_robot_speed``) moves at ``speed`` times the controller's speed limit, and it is
tracked by Eq. 20 through the ``Trajectory`` interface. ``PlannedTrajectory.observe`` sees the team every
control period; every ``check_every`` seconds it checks the rest of the plan against the observed robots,
and replans from them if the plan became invalid. If no plan is found, the team holds still where it is
and ``report()`` says why.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from skyherd.abstraction.ellipse import from_covariance, nearest_representative, rotation, to_covariance
from skyherd.abstraction.phi import abstract_state, team_statistics
from skyherd.aerial.admissible import admissible_min
from skyherd.aerial.controller import fastest_robot_speed
from skyherd.aerial.plan_kernel import state_test, touches_discs, warm_up
from skyherd.aerial.plan_kernel import symmetric_map as kernel_symmetric_map
from skyherd.errors import ScenarioError
from skyherd.model.observation import Observation
from skyherd.model.obstacles import ObstacleMap

Array = NDArray[np.float64]

PAIRS_BELOW = 300
"""Teams of up to this many robots check separation on every pair (N (N - 1) / 2 of them, 44850 at 300);
larger ones with a k-d tree."""

SIMPLIFY_ROUNDS = 3
"""Rounds of OMPL's path shortening of a leg (vertex reduction, partial shortcuts, close vertices
collapsed; each a number of tries set by the path's length), stopped early when a round changes nothing."""

PASSAGE_SLACK = 1.05
"""A passage shape keeps every pair this many times the needed separation apart."""

ROUNDISH = 1.1
"""Largest max(s1, s2) / min(s1, s2) of a team that turns in place; a more elongated one contracts first."""

TURN_RATIO = 1.05
"""Shape ratio a team contracts to before a turn: nearly round (a turn sweeps almost nothing and shears
the robots by about (r - 1) / (r + 1) per radian), but not exactly round (theta is singular there)."""


class PlanningError(ScenarioError):
    """No valid abstract path to the goal was found (the message says what was tried)."""


class PlanningTimeout(PlanningError):
    """The sampling planner found no path within its time: another attempt may."""


@dataclass(frozen=True)
class PlanConfig:
    """What the aerial robot's planner needs: the goal and its tolerance, the planner's budget, the margin,
    the robots' size and separation, the packing radius and the controller's speed bound."""

    goal: tuple[float, float, float, float, float]
    tolerance: tuple[float, float] = (0.1, 0.1)
    planner: str = "rrtconnect"
    time_limit: float = 2.0
    margin: float = 0.1
    speed: float = 0.6
    check_every: float = 5.0
    max_replans: int = 10
    rigid: bool = False
    region: tuple[float, float, float, float] = (-10.0, -10.0, 10.0, 10.0)
    s_max: float | None = None
    """Largest variance an axis may have, m^2 (None: derived from the team, ``derived_s_max``)."""
    epsilon: float = 0.2
    separation: float = 0.45
    """Smallest allowed distance between two predicted reference points (2 epsilon + delta), m."""
    packing_radius: float = 0.225
    speed_limit: float = 0.215
    extent_sigmas: float = 2.5
    seed: int = 0


class TeamModel:
    """The team as one observation shows it, and its affine prediction (MATH.md section 7)."""

    def __init__(self, q: Array) -> None:
        q = np.asarray(q, dtype=float)
        self.mu0, self.sigma0 = team_statistics(q)
        self.d = q - self.mu0
        w, v = np.linalg.eigh(self.sigma0)
        half = (v * np.sqrt(w)) @ v.T
        ihalf = (v / np.sqrt(w)) @ v.T
        self._h = (float(half[0, 0]), float(half[0, 1]), float(half[1, 1]))
        self._ih = (float(ihalf[0, 0]), float(ihalf[0, 1]), float(ihalf[1, 1]))
        m2 = np.einsum("ni,ij,nj->n", self.d, np.linalg.inv(self.sigma0), self.d)
        self.k_max = float(np.sqrt(m2.max()))
        """The largest Mahalanobis distance of a robot: invariant under the affine motion."""
        n = q.shape[0]
        if n <= PAIRS_BELOW:
            i, j = np.triu_indices(n, 1)
            diffs = self.d[i] - self.d[j]
            norms = np.hypot(diffs[:, 0], diffs[:, 1])
            order = np.argsort(norms)
            self.diffs: Array | None = diffs[order].T.copy()
            """(2, P) differences of every pair, nearest pairs first."""
            self._norms = norms[order]
        else:
            self.diffs = None
            self._norms = np.empty(0)
        self.closest = self.min_separation(np.eye(2))
        """The smallest distance between two observed robots, m: after a map M every pair is at least
        lambda_min(M) times it apart and the closest is at most lambda_max(M) times it apart."""
        self.consts = np.array([*self._h, *self._ih, self.closest, self.k_max])
        """(h00, h01, h11, i00, i01, i11, closest, k_max): Sigma0^(1/2), Sigma0^(-1/2), the closest pair and
        the largest Mahalanobis distance, for ``plan_kernel``."""
        self.pairs = (self._norms, np.empty((2, 0)) if self.diffs is None else self.diffs)
        """(norms, diffs) of the listed pairs for ``plan_kernel`` (diffs (2, 0): not listed)."""

    @property
    def n(self) -> int:
        return int(self.d.shape[0])

    def symmetric_map(self, sigma: Array) -> Array:
        """The symmetric positive definite M with M Sigma0 M = Sigma: the affine map of a path that keeps the
        ellipse's axes (its A commute along it)."""
        m00, m01, m11 = self.symmetric_map_of(float(sigma[0, 0]), float(sigma[0, 1]), float(sigma[1, 1]))
        return np.array([[m00, m01], [m01, m11]])

    def symmetric_map_of(self, s00: float, s01: float, s11: float) -> tuple[float, float, float]:
        """``symmetric_map`` of Sigma = [[s00, s01], [s01, s11]], as floats (m00, m01, m11)."""
        m: tuple[float, float, float] = kernel_symmetric_map(s00, s01, s11, self.consts)
        return m

    def predict(self, mu: Array, m: Array) -> Array:
        """(N, 2) reference points mu + M d_i."""
        out: Array = mu + self.d @ m.T
        return out

    def min_separation(self, m: Array, within: float = math.inf) -> float:
        """Smallest distance between two robots after the map M. With ``within`` (m; M's smallest
        eigenvalue times it bounds from below what a pair observed farther apart than it can become), only
        the pairs observed nearer are measured; the result is then exact if it is below
        lambda_min(M) ``within``, and a lower bound above it."""
        if self.diffs is not None:
            k = self.diffs.shape[1] if math.isinf(within) else int(np.searchsorted(self._norms, within))
            if k == 0:
                return math.inf
            v = m @ self.diffs[:, :k]
            return float(np.sqrt(np.min(v[0] ** 2 + v[1] ** 2)))
        pts = self.d @ m.T
        dist, _ = cKDTree(pts).query(pts, k=2)
        return float(dist[:, 1].min())

    def min_separations(self, ms: Array, chunk: int = 64) -> Array:
        """``min_separation`` of every map of a stack (T, 2, 2), vectorised over the pairs (in chunks of
        maps to bound the memory)."""
        if self.diffs is None:
            return np.array([self.min_separation(m) for m in ms])
        out = np.empty(ms.shape[0])
        for s in range(0, ms.shape[0], chunk):
            v = ms[s : s + chunk] @ self.diffs  # (t, 2, P)
            out[s : s + chunk] = np.sqrt(np.min(v[:, 0] ** 2 + v[:, 1] ** 2, axis=1))
        return out

    def moved(self, mu: Array, m: Array) -> TeamModel:
        """The team as predicted after the map M with mean mu, as a new observation (the next leg's
        symmetric maps are taken from it)."""
        return TeamModel(self.predict(mu, m))


def deformations(mu: Array, sigma: Array) -> Array:
    """M along a sampled path of covariances (T, 2, 2), M_0 = I: each step exp(A dt) with A the minimum-norm
    field's matrix, A Sigma + Sigma A = dSigma (MATH.md sections 2 and 7), at the step's midpoint.

    Vectorised over the steps: A dt as ``solve_symmetric_lyapunov`` finds it (A_jk = rate_jk / (lambda_j +
    lambda_k) in the eigenbasis of Sigma), and exp of the symmetric 2 x 2 A dt = h I + B in closed form,
    e^h (cosh(r) I + sinh(r) / r B) with r^2 = -det B; then the running product."""
    out = np.empty_like(sigma)
    out[0] = np.eye(2)
    if sigma.shape[0] < 2:
        return out
    mid = 0.5 * (sigma[1:] + sigma[:-1])
    rate = np.diff(sigma, axis=0)
    lam, vec = np.linalg.eigh(mid)
    body = np.swapaxes(vec, 1, 2) @ rate @ vec
    a_dt = vec @ (body / (lam[:, :, None] + lam[:, None, :])) @ np.swapaxes(vec, 1, 2)
    h = 0.5 * (a_dt[:, 0, 0] + a_dt[:, 1, 1])
    b = a_dt - h[:, None, None] * np.eye(2)
    r = np.sqrt(np.maximum(b[:, 0, 0] ** 2 + b[:, 0, 1] * b[:, 1, 0], 0.0))
    shr = np.where(r > 1e-12, np.sinh(r) / np.where(r > 1e-12, r, 1.0), 1.0)
    step = np.exp(h)[:, None, None] * (np.cosh(r)[:, None, None] * np.eye(2) + shr[:, None, None] * b)
    m = np.eye(2)
    for k in range(step.shape[0]):
        m = step[k] @ m
        out[k + 1] = m
    return out


@dataclass
class Plan:
    """A time-parameterised abstract path: knots (times, states), linear in (mu, theta, log s) between."""

    times: Array
    """(K,) knot times, s, increasing."""
    states: Array
    """(K, 5) abstract states at the knots."""
    commit: float | None = None
    """Time the plan is checked up to (the exit of its first passage); beyond it the plan is made again
    from the team as observed then (None: the whole plan is checked)."""

    def _coords(self) -> Array:
        c = self.states.copy()
        c[:, 3:] = np.log(c[:, 3:])
        return c

    def __call__(self, t: float) -> tuple[Array, Array]:
        """a_des(t) and a_dot_des(t); before the first knot and after the last, the end states held."""
        ts, c = self.times, self._coords()
        if t < ts[0]:
            return self.states[0].copy(), np.zeros(5)
        if t >= ts[-1]:
            return self.states[-1].copy(), np.zeros(5)
        k = int(np.searchsorted(ts, t, side="right")) - 1
        h = ts[k + 1] - ts[k]
        rate = (c[k + 1] - c[k]) / h
        x = c[k] + (t - ts[k]) * rate
        a = x.copy()
        a[3:] = np.exp(x[3:])
        a_dot = rate.copy()
        a_dot[3:] = a[3:] * rate[3:]
        return a, a_dot

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def sample(self, t0: float, step: float, t1: float | None = None) -> tuple[Array, Array]:
        """Times from t0 to the end (or to ``t1``) every ``step`` and the states there ((T,), (T, 5)),
        interpolated as ``__call__`` does (linear in mu, theta, log s), for all times at once."""
        end = self.end if t1 is None else min(self.end, t1)
        ts = np.arange(t0, end + step, step)
        ts[-1] = min(ts[-1], end)
        c = self._coords()
        x = np.column_stack([np.interp(ts, self.times, c[:, j]) for j in range(5)])
        x[:, 3:] = np.exp(x[:, 3:])
        return ts, x

    def length(self) -> float:
        """Length of the mean's path, m."""
        return float(np.hypot(*np.diff(self.states[:, :2], axis=0).T).sum())


def ellipse_points(a: Array, k: float, count: int = 64) -> Array:
    """(count, 2) points of the k-sigma ellipse of a."""
    mu, _ = to_covariance(a)
    ang = np.linspace(0, 2 * np.pi, count, endpoint=False)
    z = np.column_stack([np.cos(ang), np.sin(ang)]) * (k * np.sqrt(a[3:5]))
    out: Array = mu + z @ rotation(float(a[2])).T
    return out


def _covariances(states: Array) -> tuple[Array, Array]:
    """(mu (T, 2), Sigma (T, 2, 2)) of abstract states (T, 5), Sigma = R diag(s1, s2) R^T."""
    c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
    s1, s2 = states[:, 3], states[:, 4]
    sig = np.empty((states.shape[0], 2, 2))
    sig[:, 0, 0] = s1 * c * c + s2 * s * s
    sig[:, 1, 1] = s1 * s * s + s2 * c * c
    sig[:, 0, 1] = sig[:, 1, 0] = (s1 - s2) * c * s
    return states[:, :2].copy(), sig


def _ratio(a: Array) -> float:
    """max(s1, s2) / min(s1, s2) of a state: 1 for a round team."""
    return float(max(a[3], a[4]) / min(a[3], a[4]))


def turn(a: Array, theta: float, step: float = 0.05) -> Array:
    """States that turn a in place to the orientation theta (by the nearer way, on the ellipse's pi
    symmetry), shape and mean held."""
    target = theta + math.pi * round((float(a[2]) - theta) / math.pi)
    k = max(2, int(abs(target - float(a[2])) / step) + 1)
    out = np.repeat(a[None, :], k, axis=0)
    out[:, 2] = np.linspace(float(a[2]), target, k)
    return out


@dataclass
class CheckResult:
    """An independent check of a plan on the predicted robots."""

    ok: bool
    min_clearance: float
    """Smallest distance from a predicted robot's disc to an obstacle, m."""
    min_separation: float
    """Smallest distance between two predicted reference points, m."""
    reason: str = ""


def check_plan(
    plan: Plan,
    team: TeamModel,
    obstacles: ObstacleMap,
    epsilon: float,
    clearance: float,
    separation: float,
    t0: float | None = None,
    step: float = 0.2,
    t1: float | None = None,
) -> CheckResult:
    """Predict every robot along ``plan`` from ``t0`` by integrating dM/dt = A M (the path's own affine
    map, not the planner's symmetric guess) and check each robot's disc ``clearance`` (m) clear of the
    obstacles and every pair at least ``separation`` apart."""
    _, states = plan.sample(plan.times[0] if t0 is None else t0, step, None if t1 is None else t1 + step)
    mus, sig = _covariances(states)
    # the path starts from the plan's state at t0; the team from its observation: map the team's
    # covariance onto the path's first one, then follow the path
    m0 = team.symmetric_map(sig[0])
    ms = deformations(mus, sig) @ m0
    pts = mus[:, None, :] + np.einsum("tij,nj->tni", ms, team.d)
    # exact near the obstacles; elsewhere at least `far` (a containment test instead of a distance)
    far = epsilon + clearance + 1.0
    flat = pts.reshape(-1, 2)
    clear = obstacles.clearance_within(flat, far) - epsilon if not obstacles.empty else np.array([np.inf])
    seps = team.min_separations(ms)
    min_clear, min_sep = float(clear.min()), float(seps.min())
    reasons = []
    if min_clear < clearance:
        reasons.append(f"a robot comes within {min_clear:.3f} m of an obstacle (needs {clearance:.3f} m)")
    if min_sep < separation:
        reasons.append(f"two robots come {min_sep:.3f} m apart (needs {separation:.3f} m)")
    return CheckResult(not reasons, min_clear, min_sep, "; ".join(reasons))


class AbstractPlanner:
    """OMPL in the abstract space R^2 x theta x (log s1, log s2) (rigid: R^2 x theta), validity on the
    predicted robots."""

    def __init__(self, obstacles: ObstacleMap, config: PlanConfig) -> None:
        self.obstacles = obstacles
        self.config = config
        warm_up()  # compiled (or loaded) now, not inside the first plan's time
        grow = config.epsilon + config.margin
        self._polys = None
        if obstacles.polygons:
            import shapely

            self._polys = shapely.union_all(list(obstacles.polygons)).buffer(grow, quad_segs=8)
            shapely.prepare(self._polys)
        self._grow = grow
        self._centers = obstacles.centers
        self._reach = obstacles.radii + grow
        self._reach2 = self._reach**2
        self.checks = 0
        self.passage_axis = 0.0
        """The orientation u (rad) of the last passage shape found (a search again looks near it)."""
        self.s_max = 50.0 if config.s_max is None else float(config.s_max)
        """Largest variance of an axis in the current plan (``derived_s_max``), m^2."""
        self.separation_needed = config.separation + 0.5 * config.margin
        """Smallest predicted separation a state may have: 2 epsilon + delta + margin / 2, or less (never
        below 2 epsilon + delta) for a team observed closer than that (a replan starts where the team is)."""

    def robots_clear(self, pts: Array, center: Array | None = None, reach: float = math.inf) -> bool:
        """Every disc of radius epsilon + margin at ``pts`` clear of every obstacle. With ``center`` and
        ``reach`` (every point within ``reach`` of ``center``), only the discs near enough are measured."""
        pts = np.ascontiguousarray(pts, dtype=float).reshape(-1, 2)
        cx, cy = (0.0, 0.0) if center is None else (float(center[0]), float(center[1]))
        if self._touches_discs(pts, 0.0, 0.0, (1.0, 0.0, 1.0), cx, cy, reach):
            return False
        return not self._polygons_near(cx, cy, reach) or self._clear_of_polygons(pts)

    def _touches_discs(
        self,
        d: Array,
        ox: float,
        oy: float,
        m: tuple[float, float, float],
        cx: float,
        cy: float,
        reach: float,
    ) -> bool:
        """Whether a point o + M d_i is inside a grown disc (``plan_kernel.touches_discs``)."""
        if not self._centers.shape[0]:
            return False
        return bool(touches_discs(d, ox, oy, *m, cx, cy, reach, self._centers, self._reach, self._reach2))

    def _polygons_near(self, x: float, y: float, reach: float) -> bool:
        """Whether points within ``reach`` of (x, y) may touch the grown polygons: the grid's remembered
        distance from (x, y) does not rule it out."""
        if self._polys is None:
            return False
        return self.obstacles.polygon_distance_floor_xy(x, y) - self._grow <= reach

    def _clear_of_polygons(self, pts: Array) -> bool:
        import shapely

        return not shapely.contains_xy(self._polys, pts[:, 0], pts[:, 1]).any()

    def state_valid(self, team: TeamModel, a: Array | list[float]) -> bool:
        """The packing bound, and the predicted robots clear of obstacles and of each other (a: the abstract
        state (5,), as an array or a list of floats).

        In a state alone, M is the symmetric map (``TeamModel.symmetric_map``). Every pair is at least
        lambda_min(M) times its observed distance apart and the observed closest pair at most lambda_max(M)
        times it, so the pairs are measured only between; every robot is within k_max standard deviations
        of the mean (Mahalanobis invariance), so only the obstacles within that reach are measured, and the
        robots are predicted for the polygons only if they are that near (``plan_kernel.state_test``)."""
        self.checks += 1
        cfg = self.config
        x, y, theta, s1, s2 = a.tolist() if isinstance(a, np.ndarray) else a
        s_min = admissible_min(team.n, cfg.packing_radius)
        code, m00, m01, m11, reach, within = state_test(
            x, y, theta, s1, s2, s_min, self.separation_needed, cfg.rigid, team.consts, *team.pairs,
            team.d, self._centers, self._reach, self._reach2,
        )  # fmt: skip
        if code == 0:
            return False
        m = np.array([[m00, m01], [m01, m11]])  # only for what is not compiled, below
        if code == 2 and team.min_separation(m, within=within) < self.separation_needed:
            return False  # the pairs of a team too large to list them: a k-d tree
        if not self._polygons_near(x, y, reach):
            return True
        return self._clear_of_polygons(team.predict(np.array([x, y]), m))

    def derived_s_max(self, team: TeamModel, goal: Array) -> float:
        """The largest variance an axis may have: ``config.s_max``, or four times the variance of one file of
        the team's N robots at the needed separation ((N d)^2 / 12, the longest shape a gap can need), at
        least twice the team's and the goal's largest variance."""
        if self.config.s_max is not None:
            return float(self.config.s_max)
        file = (team.n * self.separation_needed) ** 2 / 12.0
        lam = float(np.linalg.eigvalsh(team.sigma0)[-1])
        return max(4.0 * file, 2.0 * lam, 2.0 * float(max(goal[3], goal[4])))

    def plan(self, q: Array, t0: float = 0.0, seed: int | None = None) -> tuple[Plan, float]:
        """A plan from the team at q (observed at time t0) to the goal; returns it and the seconds it took.

        The path is made of legs. For each wall gap it must pass (in order along the way to the goal): an
        elongated team first contracts in place to a nearly round shape at its orientation, turns in place
        to the passage's orientation (``approach``), OMPL takes it to the entry of the gap, and the passage
        itself is a straight translation at a shape found by ``passage`` (so the affine map is constant
        through the gap). Then OMPL from the last exit to the goal. Every leg is planned from the team as
        predicted at its start (``TeamModel.moved``). Raises PlanningError naming what failed."""
        from ompl import util as ou

        cfg = self.config
        wall0 = time.perf_counter()
        ou.setLogLevel(ou.LOG_NONE)
        if seed is not None:
            ou.RNG.setSeed(int(seed) + 1)  # 0 would mean "choose one"
        team = TeamModel(q)
        a0 = abstract_state(q)
        a0[2] = ((a0[2] + math.pi) % (2 * math.pi)) - math.pi
        now = team.closest
        self.separation_needed = max(cfg.separation, min(cfg.separation + 0.5 * cfg.margin, 0.98 * now))
        goal = np.asarray(cfg.goal, dtype=float).copy()
        if cfg.rigid:
            goal[3:] = a0[3:]
        self.s_max = self.derived_s_max(team, goal)
        s_min = admissible_min(team.n, cfg.packing_radius)
        if not cfg.rigid and math.sqrt(goal[3] * goal[4]) < s_min:
            raise PlanningError(
                f"the goal's shape sqrt(s1 s2) = {math.sqrt(goal[3] * goal[4]):.4g} m^2 is below the packing "
                f"bound {s_min:.4g} m^2 of {team.n} robots"
            )
        if not self.robots_clear(team.predict(a0[:2], np.eye(2))):
            raise PlanningError(
                f"the team's start is within epsilon + margin = {cfg.epsilon + cfg.margin:g} m of an obstacle"
            )
        if not self.state_valid(team, a0):
            raise PlanningError(
                "the team's observed state is not valid for the planner (robots closer than the separation "
                f"{cfg.separation:g} m + margin / 2)"
            )
        deadline = wall0 + cfg.time_limit
        legs: list[Array] = []
        here = a0
        model = team  # the team as predicted at `here`
        commit = None
        if not cfg.rigid:
            for gap in self.gaps_on_the_way(here, goal):
                pre, model, entry, exit_ = self.approach(model, gap, here, deadline)
                legs += pre
                here = legs[-1][-1]
                legs.append(self._ompl(model, here, entry, deadline, fixed_theta=True))
                legs.append(np.linspace(entry, exit_, max(2, int(np.hypot(*(exit_[:2] - entry[:2])) / 0.05))))
                commit = sum(len(leg) for leg in legs) - 1 if commit is None else commit
                model = model.moved(exit_[:2], model.symmetric_map(to_covariance(exit_)[1]))
                here = exit_
        if cfg.rigid:
            legs.append(self._ompl(team, here, goal, deadline))
        else:
            # at the axes the team has: a round goal in the same description; else turn at the end
            g = nearest_representative(goal, float(here[2]))
            if abs(g[3] - g[4]) <= 1e-9 * (g[3] + g[4]):
                g[2] = here[2]
                if abs(here[3] - here[4]) <= 0.2 * (here[3] + here[4]):
                    # a roundish team turns (almost freely) to face the way: it may then stretch along it
                    g[2] = math.atan2(float(g[1] - here[1]), float(g[0] - here[0]))
            if abs(g[2] - here[2]) > 1e-9:
                pre, model = self.turn_in_place(model, here, float(g[2]), g[:2], deadline)
                legs += pre
            else:
                legs.append(here[None, :])
            legs.append(self._ompl(model, legs[-1][-1], g, deadline, fixed_theta=True))
        for prev, leg in pairwise(legs):  # one description along the path: theta continuous (mod pi)
            leg[:, 2] += math.pi * round((float(prev[-1, 2]) - float(leg[0, 2])) / math.pi)
        states = np.vstack(legs)
        plan = self.time_parameterise(states, t0)
        plan.commit = None if commit is None else float(plan.times[commit])
        return plan, time.perf_counter() - wall0

    def approach(
        self, team: TeamModel, gap: tuple[float, float, float, float, float], here: Array, deadline: float
    ) -> tuple[list[Array], TeamModel, Array, Array]:
        """The legs before a gap's entry: contract (if elongated) and turn in place to the passage's
        orientation (``turn_in_place``); returns them, the team as predicted after them, and the passage's
        entry and exit (``passage`` of that team). The passage is found again for the turned team until its
        orientation is the one turned to (a nearly round team's turn shears it slightly)."""
        legs: list[Array] = []
        if _ratio(here) > ROUNDISH:
            leg, team = self.contract(team, here, np.array(gap[:2]), deadline)
            legs.append(leg)
            here = leg[-1]
        entry, exit_ = self.passage(team, gap, here)
        turned = team
        leg = here[None, :]
        for _ in range(2):
            leg, turned = self._turn_checked(team, here, float(entry[2]))
            try:
                e2, x2 = self.passage(turned, gap, leg[-1], around=self.passage_axis)
            except PlanningError:  # none near the axis found before: search all round again
                e2, x2 = self.passage(turned, gap, leg[-1])
            moved = abs((float(e2[2] - entry[2]) + math.pi / 2) % math.pi - math.pi / 2)
            entry, exit_ = e2, x2
            if moved < 2e-3:
                break
        else:
            leg, turned = self._turn_checked(team, here, float(entry[2]))
        # the passage at exactly the orientation turned to (it differs by less than the search's step), so
        # that the path is continuous, if it stays valid so
        theta = float(leg[-1][2])
        wrap = (float(entry[2]) - theta + math.pi / 2) % math.pi - math.pi / 2
        if wrap:
            e_r, x_r = entry.copy(), exit_.copy()
            e_r[2] -= wrap
            x_r[2] -= wrap
            if self._blocked(turned, e_r, x_r) is None:
                entry, exit_ = e_r, x_r
        legs.append(leg)
        return legs, turned, entry, exit_

    def turn_in_place(
        self, team: TeamModel, here: Array, theta: float, toward: Array, deadline: float
    ) -> tuple[list[Array], TeamModel]:
        """Legs that turn the team in place to ``theta``: an elongated team (max(s1, s2) / min(s1, s2) above
        ``ROUNDISH``) first contracts at its orientation to a nearly round shape (``contract``), since a
        turning file sweeps its ends through the room. Returns the legs and the team as predicted after."""
        legs: list[Array] = []
        if _ratio(here) > ROUNDISH:
            leg, team = self.contract(team, here, toward, deadline)
            legs.append(leg)
            here = leg[-1]
        leg, team = self._turn_checked(team, here, theta)
        legs.append(leg)
        return legs, team

    def _turn_checked(self, team: TeamModel, here: Array, theta: float) -> tuple[Array, TeamModel]:
        """``turn`` from ``here`` to ``theta``, every robot predicted along it by dM/dt = A M (a turn is not a
        path of fixed axes): each clear of the obstacles and the others; the turn and the team after it."""
        leg = turn(here, theta)
        mus, sig = _covariances(leg)
        ms = deformations(mus, sig) @ team.symmetric_map(sig[0])
        pts = mus[:, None, :] + np.einsum("tij,nj->tni", ms, team.d)
        self.checks += len(leg)
        if not self.robots_clear(pts.reshape(-1, 2)) or (
            not self.config.rigid and float(team.min_separations(ms).min()) < self.separation_needed
        ):
            raise PlanningError(
                f"the team cannot turn in place at ({here[0]:.2f}, {here[1]:.2f}) to theta = {theta:.3f} "
                "rad: its predicted robots touch an obstacle or each other"
            )
        return leg, team.moved(mus[-1], ms[-1])

    def contract(
        self, team: TeamModel, here: Array, toward: Array, deadline: float
    ) -> tuple[Array, TeamModel]:
        """Contract an elongated team at its orientation to a nearly round shape (ratio ``TURN_RATIO``)
        whose robots are at least twice the separation apart (the variance scaled up from the same area
        until they are): in place if that shape is valid there, else at the first valid point on the way
        to ``toward`` (every metre, up to 40 m); the leg by ``_ompl`` at fixed orientation (straight if it
        can be). Along fixed axes the symmetric map is the path's own. Returns the leg and the team as
        predicted at its end."""
        cfg = self.config
        s1, s2 = float(here[3]), float(here[4])
        geo = math.sqrt(s1 * s2)
        root = math.sqrt(TURN_RATIO)

        def shaped(scale: float) -> Array:
            a = here.copy()
            big, small = geo * scale * root, geo * scale / root
            a[3], a[4] = (big, small) if s1 >= s2 else (small, big)
            return a

        sep1 = team.min_separation(team.symmetric_map(to_covariance(shaped(1.0))[1]))
        scale = max(1.0, (2.0 * cfg.separation / max(sep1, 1e-9)) ** 2)
        scale = min(scale, self.s_max / (geo * root))
        target = shaped(scale)
        way = np.asarray(toward, dtype=float) - here[:2]
        dist = float(np.hypot(*way))
        unit = way / dist if dist > 0 else np.zeros(2)
        for step in np.arange(0.0, min(dist, 40.0) + 1e-9, 1.0):
            target[:2] = here[:2] + step * unit
            if self.state_valid(team, target):
                break
        else:
            raise PlanningError(
                f"the team cannot contract to turn near ({here[0]:.2f}, {here[1]:.2f}): no room for a round "
                f"shape of s = {geo * scale:.3g} m^2 within 40 m on the way"
            )
        leg = self._ompl(team, here, target, deadline, fixed_theta=True)
        end = leg[-1]
        return leg, team.moved(end[:2], team.symmetric_map(to_covariance(end)[1]))

    def gaps_on_the_way(self, a0: Array, goal: Array) -> list[tuple[float, float, float, float, float]]:
        """The wall gaps between the team and the goal, in order along the way: every gap whose wall the
        straight line from the team's mean to the goal's crosses (of a wall with several gaps, the one
        nearest that line)."""
        p0, p1 = a0[:2], goal[:2]
        seg = p1 - p0
        length = float(np.hypot(*seg))
        if length == 0 or not self.obstacles.gaps:
            return []
        out: dict[tuple[float, float], tuple[float, tuple[float, float, float, float, float]]] = {}
        for gap in self.obstacles.gaps:
            x, y, _w, _t, psi = gap
            n = np.array([math.cos(psi), math.sin(psi)])
            den = float(n @ seg)
            if abs(den) < 1e-9:
                continue
            s = float(n @ (np.array([x, y]) - p0)) / den  # where the line crosses the wall's line
            if not 0 < s < 1:
                continue
            hit = p0 + s * seg
            miss = float(np.hypot(*(hit - (x, y))))
            key = (round(psi, 6), round(float(n @ (x, y)), 6))  # one wall: its normal and offset
            if key not in out or miss < out[key][0]:
                out[key] = (miss, gap)
        return [g for _, g in sorted(out.values(), key=lambda mg: float((np.array(mg[1][:2]) - p0) @ seg))]

    def passage(
        self,
        team: TeamModel,
        gap: tuple[float, float, float, float, float],
        here: Array,
        around: float | None = None,
    ) -> tuple[Array, Array]:
        """Entry and exit states of a gap: the team sheared and stretched by a symmetric map
        M = alpha u u^T + beta v v^T (the map of a path at fixed axes) so that every robot's disc, grown by
        the margin, fits the opening while the robots stay ``separation_needed`` apart and the shape is
        admissible (sqrt(s1 s2) >= s_min, each variance within [s_min^2 / s_max, s_max]); entry and exit
        on either side of the wall along its normal. Of the maps that fit, the one that makes the team
        shortest along the way.

        The search is over the orientation u (coarse all round, fine near the wall's normal, where a
        stretched team must point) and beta; for each, the smallest alpha that keeps every pair apart is
        exact (alpha^2 (u . d_ij)^2 + beta^2 (v . d_ij)^2 >= sep^2, the upper envelope over the pairs that
        are not dominated), the ones that fit the opening an interval, and the team is shortest at the
        smallest alpha."""
        cfg = self.config
        x, y, width, thickness, psi = gap
        g = np.array([x, y])
        n = np.array([math.cos(psi), math.sin(psi)])
        if float(n @ (g - here[:2])) < 0:
            n = -n
        w = np.array([-n[1], n[0]])
        half = 0.5 * width - cfg.epsilon - cfg.margin
        if half <= 0:
            raise PlanningError(
                f"the gap at ({x:.2f}, {y:.2f}) is {width:g} m wide: no robot (2 (epsilon + margin) = "
                f"{2 * (cfg.epsilon + cfg.margin):g} m) passes it"
            )
        d = team.d
        diffs = team.diffs if team.diffs is not None else (d[:, None] - d[None]).reshape(-1, 2).T
        diffs = diffs[:, np.any(diffs != 0, axis=0)]
        # a little room inside both bounds, so that the states of the passage stay valid for the team as
        # predicted at its exit (rounding) and the robots' own avoidance does not start in the file
        need = (PASSAGE_SLACK * self.separation_needed) ** 2
        half -= 0.1 * cfg.margin
        s_min = admissible_min(team.n, cfg.packing_radius)
        lam = np.linalg.eigvalsh(team.sigma0)
        root_det = math.sqrt(float(lam[0] * lam[1]))
        # stretches that keep each variance within [s_min^2 / s_max, s_max]
        a_hi = math.sqrt(self.s_max / lam[0])
        b_lo = math.sqrt(s_min**2 / self.s_max / lam[1])
        betas = np.geomspace(b_lo, 1.5, 64)
        b2 = betas**2
        if around is None:
            thetas = psi + np.concatenate(
                [np.linspace(-math.pi / 2, math.pi / 2, 90, endpoint=False), np.linspace(-0.05, 0.05, 101)]
            )
        else:  # a search again for a slightly changed team: near the axis found before
            thetas = around + np.linspace(-0.02, 0.02, 41)
        best: tuple[float, float, float, float] | None = None
        for th in thetas:
            u = np.array([math.cos(th), math.sin(th)])
            v = np.array([-u[1], u[0]])
            du, dv = d @ u, d @ v
            pu2 = np.maximum((u @ diffs) ** 2, 1e-300)
            pv2 = (v @ diffs) ** 2
            # alpha^2 >= max over pairs of (need - beta^2 pv2) / pu2: only pairs not dominated (a larger
            # need / pu2 with a smaller pv2 / pu2) can be the maximum
            big, slope = need / pu2, pv2 / pu2
            order = np.argsort(-big)
            sl = slope[order]
            keep = sl <= np.minimum.accumulate(sl)
            big_k, sl_k = big[order][keep], sl[keep]
            a_sep = np.sqrt(np.maximum((big_k[None, :] - b2[:, None] * sl_k[None, :]).max(axis=1), 0.0))
            a_adm = s_min / (betas * root_det)
            # across the opening: |alpha p_i + beta q_i| <= half, an interval of alpha for each beta
            p = (w @ u) * du
            c = betas[:, None] * ((w @ v) * dv)[None, :]
            flat = np.abs(p) < 1e-12
            ps = np.where(flat, 1.0, p)
            lo_i = np.where(p > 0, (-half - c) / ps, (half - c) / ps)
            hi_i = np.where(p > 0, (half - c) / ps, (-half - c) / ps)
            lo_i = np.where(flat, np.where(np.abs(c) <= half, -np.inf, np.inf), lo_i)
            hi_i = np.where(flat, np.where(np.abs(c) <= half, np.inf, -np.inf), hi_i)
            alpha = np.maximum.reduce([a_sep, a_adm, lo_i.max(axis=1), np.full_like(betas, 1e-6)])
            ok = alpha <= np.minimum(hi_i.min(axis=1), a_hi)
            if not ok.any():
                continue
            along = alpha[ok, None] * ((n @ u) * du)[None, :] + betas[ok, None] * ((n @ v) * dv)[None, :]
            length = np.abs(along).max(axis=1)
            k = int(np.argmin(length))
            if best is None or length[k] < best[0]:
                best = (float(length[k]), float(th), float(alpha[ok][k]), float(betas[ok][k]))
        if best is None:
            raise PlanningError(
                f"no admissible shape passes the {width:g} m gap at ({x:.2f}, {y:.2f}): no shear and stretch "
                f"of the team fits it with every robot {cfg.separation:g} m apart, margin {cfg.margin:g} m"
            )
        reach, th, al, be = best
        self.passage_axis = th
        u = np.array([math.cos(th), math.sin(th)])
        v = np.array([-u[1], u[0]])
        m = al * np.outer(u, u) + be * np.outer(v, v)
        sigma = m @ team.sigma0 @ m
        clear = reach + cfg.epsilon + cfg.margin + 0.5 * thickness + 0.2
        entry = from_covariance(g - clear * n, sigma, theta_ref=psi)
        exit_ = from_covariance(g + clear * n, sigma, theta_ref=psi)
        for a in (entry, exit_):
            a[2] = ((a[2] + math.pi) % (2 * math.pi)) - math.pi
        blocked = self._blocked(team, entry, exit_)
        if blocked is not None:
            raise PlanningError(
                f"the passage through the gap at ({x:.2f}, {y:.2f}) is blocked near "
                f"({blocked[0]:.2f}, {blocked[1]:.2f}) (another obstacle in the way)"
            )
        return entry, exit_

    def _blocked(self, team: TeamModel, entry: Array, exit_: Array) -> Array | None:
        """The first invalid state of the straight passage from entry to exit (60 of them), or None."""
        for s in np.linspace(0, 1, 60):
            a: Array = entry + s * (exit_ - entry)
            if not self.state_valid(team, a):
                return a
        return None

    def straight(self, team: TeamModel, a_from: Array, a_to: Array) -> Array | None:
        """A leg of straight pieces from ``a_from`` to ``a_to`` at a_from's orientation, a state every 0.05 m
        of the mean and every 0.02 of log s: the straight line (the mean linear, the shape linear in log s),
        else the move and then the change of shape, else the change of shape and then the move; the first
        whose every state is valid, or None. Each piece keeps the axes (its affine map is the symmetric one
        the validity check predicts), and a change of shape grows an axis before it shrinks the other:
        while one axis grows every pair of robots moves apart, while one shrinks every pair comes closer, so
        no pair is closer inside the change than at its ends (along the line in log s a pair can be)."""
        c0, c1 = np.array(a_from, dtype=float), np.array(a_to, dtype=float)
        c1[2] = c0[2]
        c0[3:], c1[3:] = np.log(c0[3:]), np.log(c1[3:])

        def at(mu: Array, shape: Array) -> Array:
            c = c0.copy()
            c[:2], c[3:] = mu, shape
            return c

        grown = np.maximum(c0[3:], c1[3:])
        candidates = (
            (c0, c1),
            (c0, at(c1[:2], c0[3:]), at(c1[:2], grown), c1),
            (c0, at(c0[:2], grown), at(c0[:2], c1[3:]), c1),
        )
        for corners in candidates:
            pieces = [c0[None, :]]
            for p, q in pairwise(corners):
                d = float(np.hypot(*(q[:2] - p[:2])))
                k = max(2, int(max(float(np.abs(q[3:] - p[3:]).max()) / 0.02, d / 0.05)) + 1)
                pieces.append(np.linspace(p, q, k)[1:])
            leg = np.vstack(pieces)
            leg[:, 3:] = np.exp(leg[:, 3:])
            if all(self.state_valid(team, a) for a in leg[::-1]):  # far end first: mostly blocked there
                return leg
        return None

    def _ompl(
        self, team: TeamModel, a_from: Array, a_to: Array, deadline: float, fixed_theta: bool = False
    ) -> Array:
        """OMPL (``config.planner``) from ``a_from`` to ``a_to`` (any of its descriptions theta + k pi/2),
        in R^2 x theta x (log s1, log s2), states checked by ``state_valid``; the path simplified and
        interpolated, as abstract states (K, 5). At a fixed orientation the ``straight`` leg, if it is
        valid, without a search.

        ``fixed_theta``: theta held at a_from's (R^2 x (log s1, log s2)): along a path of fixed axes the
        team's affine map is the symmetric one the validity check predicts (exact from a round team)."""
        from ompl import base as ob
        from ompl import geometric as og

        cfg = self.config
        if fixed_theta and not cfg.rigid:
            line = self.straight(team, a_from, a_to)
            if line is not None:  # the shortest leg there is, and no search
                return line
        s_min = admissible_min(team.n, cfg.packing_radius)
        dim = 3 if cfg.rigid else 4 if fixed_theta else 5
        x0, y0, x1, y1 = cfg.region
        space = ob.RealVectorStateSpace(dim)
        bounds = ob.RealVectorBounds(dim)
        lows = [x0, y0] + ([] if fixed_theta else [-math.pi])
        highs = [x1, y1] + ([] if fixed_theta else [math.pi])
        if not cfg.rigid:
            # the shapes this leg may take: up to twice its ends' largest variance or four times the team's
            # (a squeeze to half its width and a stretch to twice its length), within s_max: a space no
            # wider than the leg needs samples valid shapes more often
            lam = float(np.linalg.eigvalsh(team.sigma0)[-1])
            top = max(2.0 * float(max(a_from[3], a_from[4], a_to[3], a_to[4])), 4.0 * lam)
            hi = min(self.s_max, top)
            lo = math.log(s_min**2 / hi)
            lows += [lo, lo]
            highs += [math.log(hi)] * 2
        for i, (lo_i, hi_i) in enumerate(zip(lows, highs, strict=True)):
            bounds.setLow(i, lo_i)
            bounds.setHigh(i, hi_i)
        space.setBounds(bounds)
        shape0 = a_from[3:].copy()
        theta0 = float(a_from[2])
        j = 2 if fixed_theta else 3  # index of log s1

        def values(s: Any) -> list[float]:  # an OMPL state's abstract state, as floats (asked of many)
            if cfg.rigid:
                return [s[0], s[1], s[2], float(shape0[0]), float(shape0[1])]
            return [s[0], s[1], theta0 if fixed_theta else s[2], math.exp(s[j]), math.exp(s[j + 1])]

        def to_a(s: Any) -> Array:
            return np.array(values(s))

        def state(a: Array) -> Any:
            s = space.allocState()
            vals = [a[0], a[1]] + ([] if fixed_theta else [a[2]])
            vals += [] if cfg.rigid else [math.log(a[3]), math.log(a[4])]
            for i, v in enumerate(vals):
                s[i] = float(v)
            return s

        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: self.state_valid(team, values(s)))
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(0.002)
        ss.setStartState(state(a_from))
        goals = ob.GoalStates(si)
        found = 0
        for k in [0] if fixed_theta else range(-4, 5):
            g = np.array(a_to, dtype=float)
            g[2] += k * math.pi / 2
            if k % 2:
                g[3], g[4] = g[4], g[3]
            if -math.pi <= g[2] <= math.pi and self.state_valid(team, g):
                goals.addState(state(g))
                found += 1
        if not found:
            raise PlanningError(
                f"the state ({', '.join(f'{v:.3g}' for v in a_to)}) is not valid: its predicted robots touch "
                f"an obstacle or each other (epsilon + margin = {cfg.epsilon + cfg.margin:g} m, separation "
                f"{cfg.separation:g} m)"
            )
        goals.setThreshold(1e-6)
        ss.setGoal(goals)
        planners = {"rrtconnect": og.RRTConnect, "rrt": og.RRT, "prm": og.PRM}
        ss.setPlanner(planners[cfg.planner](si))
        budget = max(0.05, deadline - time.perf_counter())
        status = ss.solve(budget)
        if not ss.haveExactSolutionPath():
            raise PlanningTimeout(
                f"no valid abstract path to ({', '.join(f'{v:.3g}' for v in a_to)}) within the planning "
                f"time {cfg.time_limit:g} s ({status}): the goal may be unreachable, or no admissible shape "
                f"passes with margin {cfg.margin:g} m"
            )
        path = ss.getSolutionPath()
        # shortened by a fixed amount of work, not of time, so that a seed gives one plan on any machine
        shorten = ss.getPathSimplifier()
        for _ in range(SIMPLIFY_ROUNDS):
            changed = shorten.reduceVertices(path)
            changed = shorten.partialShortcutPath(path) or changed
            changed = shorten.collapseCloseVertices(path) or changed
            if not changed:
                break
        path.interpolate(max(2, int(path.length() / 0.1)))
        out = np.array([to_a(s) for s in path.getStates()])
        del ss, goals
        return out

    def time_parameterise(self, states: Array, t0: float) -> Plan:
        """Knot times such that, on each segment, the fastest robot moves at ``speed`` x the speed limit."""
        cfg = self.config
        c = states.copy()
        c[:, 3:] = np.log(c[:, 3:])
        dts = []
        for k in range(len(states) - 1):
            rate = c[k + 1] - c[k]  # per unit time over the segment
            mid = 0.5 * (c[k] + c[k + 1])
            a = mid.copy()
            a[3:] = np.exp(mid[3:])
            a_dot = rate.copy()
            a_dot[3:] = a[3:] * rate[3:]
            fastest = fastest_robot_speed(a, a_dot, cfg.extent_sigmas)
            dts.append(max(fastest / (cfg.speed * cfg.speed_limit), 1e-3))
        times = t0 + np.concatenate([[0.0], np.cumsum(dts)])
        return Plan(times, states)


@dataclass
class PlanningReport:
    """What the planner did in a run: its plans' times, the replans, and how it ended."""

    plan_times: list[float] = field(default_factory=list)
    """Wall time of each plan attempt (the planner and the independent check), s."""
    plan_cpu_times: list[float] = field(default_factory=list)
    """CPU time of the same attempts (the process's), s: what the plan costs on a loaded machine."""
    replans: int = 0
    """Plans made again because the rest of the plan became invalid for the observed team."""
    continued: int = 0
    """Plans made at the exit of a passage, for the rest of the way."""
    status: str = "planning"
    reason: str = ""
    path_length: float | None = None
    checks: list[dict[str, float]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        times = self.plan_times
        return {
            "plans": len(times),
            "replans": self.replans,
            "continued": self.continued,
            "plan_time_median": float(np.median(times)) if times else None,
            "plan_time_max": float(np.max(times)) if times else None,
            "plan_cpu_median": float(np.median(self.plan_cpu_times)) if self.plan_cpu_times else None,
            "plan_cpu_max": float(np.max(self.plan_cpu_times)) if self.plan_cpu_times else None,
            "status": self.status,
            "reason": self.reason,
            "path_length": self.path_length,
            "predicted_min_clearance": min((c["clearance"] for c in self.checks), default=None),
            "predicted_min_separation": min((c["separation"] for c in self.checks), default=None),
        }


class PlannedTrajectory:
    """The ``Trajectory`` of ``kind = "plan"``: a_des(t) from the aerial robot's plan, replanned from what it
    observes. Planned once at construction from the start q (raises PlanningError if that fails)."""

    def __init__(self, planner: AbstractPlanner, q0: Array, t0: float = 0.0, attempts: int = 4) -> None:
        self.planner = planner
        self.config = planner.config
        self.report = PlanningReport()
        self.attempts = attempts
        self.horizon = 60.0
        """Seconds of the plan ahead that each check during the run predicts."""
        self.plan = self._plan(np.asarray(q0, dtype=float), t0)
        self.first_plan = self.plan
        self._next_check = t0 + self.config.check_every
        self._hold: Array | None = None
        self.report.status = "following"

    def _plan(self, q: Array, t0: float) -> Plan:
        """Plan and check the plan independently; a few attempts (new samples) before giving up."""
        cfg = self.config
        last = ""
        team = TeamModel(q)
        for attempt in range(self.attempts):
            wall0, cpu0 = time.perf_counter(), time.process_time()
            try:
                plan, _ = self.planner.plan(
                    q, t0, seed=cfg.seed * 1000 + len(self.report.plan_times) + attempt
                )
            except PlanningTimeout as err:
                self.report.plan_times.append(time.perf_counter() - wall0)
                self.report.plan_cpu_times.append(time.process_time() - cpu0)
                last = str(err)
                continue
            check = check_plan(
                plan,
                team,
                self.planner.obstacles,
                cfg.epsilon,
                0.5 * cfg.margin,
                cfg.separation,
                t1=plan.commit,
            )
            # a plan's time is the planner's and its independent check's
            self.report.plan_times.append(time.perf_counter() - wall0)
            self.report.plan_cpu_times.append(time.process_time() - cpu0)
            self.report.checks.append({"clearance": check.min_clearance, "separation": check.min_separation})
            if check.ok or (cfg.rigid and check.min_clearance >= 0.5 * cfg.margin):
                self.report.path_length = plan.length()
                return plan
            last = check.reason
        raise PlanningError(f"no valid plan in {self.attempts} attempts: {last}")

    def observe(self, obs: Observation) -> None:
        """Every control period: the team as observed. Checks the rest of the plan every ``check_every`` s
        and replans if it became invalid; holds the team still if no plan can be found."""
        t = obs.t
        if self._hold is not None:
            return
        cfg = self.config
        if self.plan.commit is not None and t >= self.plan.commit:
            # past the first passage's exit: the rest is planned again from the team as it is now
            q = np.asarray(obs.q, dtype=float)
            try:
                self.plan = self._plan(q[np.all(np.isfinite(q), axis=1)], t)
                self.report.continued += 1
            except PlanningError as err:
                self._stop(t, q, f"planning beyond the passage failed: {err}")
            return
        if t < self._next_check or t >= self.plan.end:
            return
        self._next_check = t + self.config.check_every
        q = np.asarray(obs.q, dtype=float)
        q = q[np.all(np.isfinite(q), axis=1)]
        if q.shape[0] < 3:
            return
        check = check_plan(
            self.plan,
            TeamModel(q),
            self.planner.obstacles,
            cfg.epsilon,
            0.25 * cfg.margin,
            cfg.separation,
            t0=t,
            t1=min(self.plan.end if self.plan.commit is None else self.plan.commit, t + self.horizon),
            step=0.5,
        )
        if check.ok or (cfg.rigid and check.min_clearance >= 0.25 * cfg.margin):
            return
        if self.report.replans >= cfg.max_replans:
            self._stop(t, q, f"the plan became invalid ({check.reason}) after {self.report.replans} replans")
            return
        self.report.replans += 1
        try:
            self.plan = self._plan(q, t)
        except PlanningError as err:
            self._stop(t, q, f"replanning failed: {err}")

    def _stop(self, t: float, q: Array, reason: str) -> None:
        self._hold = abstract_state(q)
        self.report.status = "stopped"
        self.report.reason = f"t = {t:.2f} s: {reason}"

    def __call__(self, t: float) -> tuple[Array, Array]:
        if self._hold is not None:
            return self._hold.copy(), np.zeros(5)
        return self.plan(t)

    def segments(self, duration: float) -> list[tuple[float, float]]:
        return [(0.0, duration)]


def goal_reached(
    t: Array, a: Array, goal: Array, tolerance: tuple[float, float], rigid: bool = False
) -> tuple[bool, float | None]:
    """(reached at the end, first time from which the team stayed within tolerance of the goal).

    Within tolerance: |mu - mu_goal| <= tolerance[0] and each of s1, s2 within tolerance[1] of the goal's
    (relative; the goal's description nearest the team's theta; rigid: mean only)."""
    if t.size == 0:
        return False, None
    mu_err = np.hypot(*(a[:, :2] - goal[:2]).T)
    ok = mu_err <= tolerance[0]
    if not rigid:
        _, gs = to_covariance(goal)
        ev = np.linalg.eigvalsh(gs)
        # eigenvalues of the team's covariance, sorted, against the goal's
        sig = np.array([to_covariance(x)[1] for x in a])
        tev = np.linalg.eigvalsh(sig)
        ok &= np.all(np.abs(tev - ev) <= tolerance[1] * ev, axis=1)
    if not ok[-1]:
        return False, None
    bad = np.flatnonzero(~ok)
    return True, float(t[bad[-1] + 1]) if bad.size else float(t[0])
