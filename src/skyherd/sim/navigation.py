"""The per-robot navigation baseline (issue 12, 4(b)): every robot to its own goal slot, no abstraction.

On the same map and start as a planning scenario (``[trajectory] kind = "plan"``), with no aerial robot,
each robot drives to its own **goal slot**, the places the method would put the team: the team's start
mapped onto the goal ellipse by the symmetric map M with M Sigma0 M = Sigma_goal
(``TeamModel.symmetric_map``), slot_i = mu_goal + M (q_i(0) - mu_0), so the slots' mean and covariance
are the goal's exactly. Every ``reassign`` seconds the same slots are assigned again from where the robots
are (scipy's ``linear_sum_assignment``), so that robots arriving out of order do not block each other's
slots.

Each robot's preferred velocity comes from **global guidance**: one geodesic distance field to the goal
region on an occupancy grid of the obstacle map inflated by epsilon + margin (the cells' signed clearance
from ``ObstacleMap.clearance`` near the obstacles, a distance transform further away; scipy's
``csgraph.dijkstra`` on the 8-connected grid, all slots as sources at once, with predecessors). A robot
whose own slot is in sight (the straight segment to it free on the grid) drives straight at it, slowing
down over its last ``arrive`` seconds; otherwise it aims at the furthest point it sees up to
``lookahead`` metres ahead of its cell along the shortest path to the goal region.

**Local avoidance** is sampling-based reciprocal velocity obstacles (RVO, van den Berg, Lin and Manocha,
ICRA 2008), vectorised over robots, candidates and neighbours: every robot scores a fixed set of candidate
velocities (its preferred velocity at three speeds, standstill, and a polar grid up to the speed limit) by
``weight / t_c + |v_pref - v|`` plus a small cost for dodging left (robots pass on the right), where t_c
is the time to the first contact (centres 2 epsilon + delta apart) with any of its nearest neighbours
(scipy's ``cKDTree``) under the reciprocal relative velocity 2 v - v_i - v_j (each robot takes half the
avoidance), ignored beyond ``horizon``; a candidate that would bring the robot's disc within
``obstacle_margin`` of an obstacle at any of ``obstacle_times`` (and closer than it is now) is not
allowed. The best candidate is the reference point's velocity, mapped to the wheels by Eq. 3
(``skyherd.ground.motor``) under the motors' limits, in the world that ``skyherd.sim.compose.build_world``
builds; contacts and separation are counted by the run record's own ``Recorder`` (``skyherd.sim.record``),
so they mean what ``summary.json``'s do. Apart from the slots and their reassignment (central steps, made
from every robot's position), a robot sees only its own pose and slot, the map, and its neighbours'
positions and velocities.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from skyherd.abstraction.ellipse import to_covariance
from skyherd.abstraction.phi import abstract_state
from skyherd.aerial.planning import TeamModel, goal_reached
from skyherd.errors import ScenarioError
from skyherd.ground.motor import apply_motor_limits, reference_to_unicycle, unicycle_to_wheels
from skyherd.model.obstacles import ObstacleMap
from skyherd.sim.compose import build_obstacles, build_world, goal_state, initial_poses, plan_config
from skyherd.sim.record import Recorder, StepRecord
from skyherd.sim.scenario import PlanSection, Scenario

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NavigationConfig:
    """The baseline's knobs (module docstring); the defaults are the ones measured in docs/planning.md."""

    resolution: float = 0.1
    """Grid cell, m (coarsened so that the grid has at most ``max_cells`` cells)."""
    max_cells: int = 600_000
    lookahead: float = 1.0
    """How far ahead along the shortest path a robot aims, m."""
    arrive: float = 2.0
    """Time constant of the final approach to the slot, s (speed = distance / arrive, capped)."""
    at_slot: float = 0.05
    """A robot this close to its slot counts as arrived (never as stuck), m."""
    headings: int = 16
    speeds: int = 4
    """Candidate velocities: a polar grid of ``headings`` directions x ``speeds`` speeds up to the limit."""
    neighbours: int = 10
    horizon: float = 5.0
    """Contacts predicted later than this are ignored, s."""
    weight: float = 0.4
    """Weight of 1 / t_c against the distance from the preferred velocity, m."""
    side_bias: float = 0.1
    """Pass on the right: a candidate's velocity component to the left of the preferred direction costs
    this much per m/s (breaks the symmetry of a head-on meeting, where both robots would dodge alike)."""
    obstacle_times: tuple[float, ...] = (0.5, 1.0)
    obstacle_margin: float = 0.02
    """Clearance a candidate must keep from the obstacles (beyond epsilon), m."""
    stuck_window: float = 30.0
    stuck_distance: float = 0.1
    """A robot away from its slot that moved less than this over the last ``stuck_window`` s is stuck."""
    assign: bool = False
    """Re-assign the slots to the robots by ``linear_sum_assignment`` on the straight-line distances
    (False: each robot to the slot the method's affine map gives it, which is also the assignment of least
    total squared distance, since a symmetric positive definite map is the gradient of a convex function)."""
    reassign: float | None = 5.0
    """Every this many seconds, assign the same slots again from the robots' current positions
    (``linear_sum_assignment`` on the straight-line distances): robots arrive in any order, and a robot
    whose own slot lies behind slots already filled takes a free one instead (100 robots jam in the
    corridor's goal region without it); None: each robot keeps the slot it started with."""


@dataclass(frozen=True)
class NavigationResult:
    """What a run of the per-robot baseline measured."""

    success: bool
    """Goal reached (``aerial.planning.goal_reached`` on the team's abstract state: mean within tolerance,
    shape within tolerance) and 0 collisions and 0 obstacle contacts."""
    reached: bool
    """Goal reached regardless of contacts."""
    time_to_goal: float | None
    """First time from which the team stayed within the tolerance, s."""
    collisions: int
    """Robot-steps whose nearest neighbour was closer than 2 epsilon (summary.json's ``collisions``)."""
    obstacle_contacts: int
    """Robot-steps whose disc touches an obstacle (summary.json's ``obstacle_contacts``)."""
    min_obstacle_clearance: float
    min_separation: float
    path_length: float
    """Mean over robots of each robot's travelled distance (its reference point's), m."""
    team_path_length: float
    """The team mean's travelled distance, m."""
    steps: int
    wall_time: float
    reason: str
    """"" or why it stopped short of the goal (e.g. "timeout: 3 robots not at their slots (3 stuck)")."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def goal_slots(q0: Array, goal: Array, assign: bool = False) -> Array:
    """(N, 2) goal slots: slot_i = mu_goal + M (q_i(0) - mu_0), M the symmetric map with
    M Sigma0 M = Sigma_goal (``TeamModel.symmetric_map``); with ``assign``, the same slots re-assigned to
    the robots to minimise the total straight-line distance (``assign_slots``)."""
    team = TeamModel(q0)
    mu, sigma = to_covariance(np.asarray(goal, dtype=float))
    slots = team.predict(mu, team.symmetric_map(sigma))
    return assign_slots(q0, slots) if assign else slots


def assign_slots(q: Array, slots: Array) -> Array:
    """The slots reordered so that robot i goes to row i, of least total straight-line distance
    (scipy's ``linear_sum_assignment``)."""
    _, cols = linear_sum_assignment(cdist(np.asarray(q, dtype=float), slots))
    out: Array = slots[cols]
    return out


class GuidanceField:
    """The obstacle map on a grid: each cell's signed clearance, the free cells (clearance >= ``inflate``),
    and the geodesic distance from every free cell to the nearest of ``sources`` with the next cell on the
    way (scipy's Dijkstra on the 8-connected free cells; a diagonal step only between two free cells)."""

    def __init__(
        self,
        obstacles: ObstacleMap,
        sources: Array,
        bounds: tuple[float, float, float, float],
        inflate: float,
        resolution: float = 0.1,
        max_cells: int = 600_000,
    ) -> None:
        x0, y0, x1, y1 = bounds
        res = max(resolution, float(np.sqrt((x1 - x0) * (y1 - y0) / max_cells)))
        self.res = res
        self.origin = np.array([x0, y0])
        self.shape = (max(2, int(np.ceil((x1 - x0) / res))), max(2, int(np.ceil((y1 - y0) / res))))
        nx, ny = self.shape
        xs = x0 + res * (np.arange(nx) + 0.5)
        ys = y0 + res * (np.arange(ny) + 0.5)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        centres = np.column_stack([gx.ravel(), gy.ravel()])
        self.clearance_grid = self._clearance(obstacles, centres, inflate + 1.0)
        self.free = self.clearance_grid >= inflate
        if not self.free.any():
            raise ScenarioError(f"no free space on the map once the obstacles are grown by {inflate:g} m")
        # every cell's nearest free cell (a robot pushed into the grown obstacles starts from there)
        self._nearest = ndimage.distance_transform_edt(
            ~self.free, return_distances=False, return_indices=True
        )
        self.graph = self._graph()
        src = np.unique(self.cell_of(sources))
        dist, pred, _ = dijkstra(
            self.graph, directed=False, indices=src, min_only=True, return_predecessors=True
        )
        self.distance = dist
        """Geodesic distance (m) from each cell (flat index) to the nearest source; inf if unreachable."""
        self.pred = pred
        """The next cell towards the nearest source (flat index; negative at a source or unreachable)."""

    def _clearance(self, obstacles: ObstacleMap, centres: Array, band: float) -> Array:
        """Signed clearance of the cell centres: exact (``ObstacleMap.clearance``) within ``band`` of an
        obstacle's boundary, elsewhere the distance transform of the blocked cells (scipy's
        ``distance_transform_edt``; its error, under a cell, cannot change whether such a cell is free)."""
        if obstacles.empty:
            return np.full(self.shape, 1e6)
        blocked = shapely.contains_xy(obstacles.geometry(), centres[:, 0], centres[:, 1]).reshape(self.shape)
        outside = ndimage.distance_transform_edt(~blocked) * self.res
        inside = ndimage.distance_transform_edt(blocked) * self.res
        clear = np.where(blocked, -inside, outside)
        near = (np.abs(clear) < band + self.res).ravel()
        flat = clear.ravel()
        flat[near] = obstacles.clearance(centres[near])
        out: Array = np.minimum(flat, 1e6).reshape(self.shape)
        return out

    def _graph(self) -> Any:
        nx, ny = self.shape
        idx = np.arange(nx * ny).reshape(self.shape)
        f = self.free
        rows, cols, w = [], [], []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
            a = (slice(0, nx - dx), slice(max(0, -dy), ny - max(0, dy)))
            b = (slice(dx, nx), slice(max(0, dy), ny - max(0, -dy)))
            ok = f[a] & f[b]
            if dx and dy:  # no corner cutting: both orthogonal neighbours free
                ok &= f[a[0], b[1]] & f[b[0], a[1]]
            rows.append(idx[a][ok])
            cols.append(idx[b][ok])
            w.append(np.full(int(ok.sum()), self.res * float(np.hypot(dx, dy))))
        n = nx * ny
        return coo_matrix(
            (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()

    def _ij(self, points: Array) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        ij = np.floor((np.asarray(points, dtype=float) - self.origin) / self.res).astype(np.intp)
        return np.clip(ij[..., 0], 0, self.shape[0] - 1), np.clip(ij[..., 1], 0, self.shape[1] - 1)

    def cell_of(self, points: Array) -> NDArray[np.intp]:
        """Flat index of the free cell nearest each point's cell."""
        i, j = self._ij(points)
        fi, fj = self._nearest[0][i, j], self._nearest[1][i, j]
        out: NDArray[np.intp] = fi * self.shape[1] + fj
        return out

    def centre(self, cells: NDArray[np.intp]) -> Array:
        """(..., 2) centres of flat-indexed cells."""
        i, j = np.divmod(cells, self.shape[1])
        out: Array = self.origin + self.res * (np.stack([i, j], axis=-1) + 0.5)
        return out

    def geodesic(self, points: Array) -> Array:
        """Geodesic distance from each point's cell to the goal region, m (inf if cut off)."""
        out: Array = self.distance[self.cell_of(points)]
        return out

    def carrot(self, points: Array, lookahead: float) -> Array:
        """The furthest point, up to ``lookahead`` m ahead of each point's cell along its shortest path to
        the sources, that the point sees (so that the straight way to it cuts no corner)."""
        cell = self.cell_of(points)
        chain = [cell]
        for _ in range(max(1, round(lookahead / self.res))):
            nxt = self.pred[chain[-1]]
            chain.append(np.where(nxt >= 0, nxt, chain[-1]))
        ahead = self.centre(np.stack(chain[1:], axis=1))  # (N, L, 2)
        n, m = ahead.shape[:2]
        seen = self.visible(np.repeat(points, m, axis=0), ahead.reshape(-1, 2)).reshape(n, m)
        seen[:, 0] = True  # the next cell at least
        last = m - 1 - np.argmax(seen[:, ::-1], axis=1)
        out: Array = ahead[np.arange(n), last]
        return out

    def visible(self, a: Array, b: Array) -> NDArray[np.bool_]:
        """Whether each straight segment a_k -> b_k runs through free cells only (sampled every half cell)."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        length = float(np.max(np.hypot(*(b - a).T), initial=0.0))
        s = np.linspace(0.0, 1.0, max(2, int(np.ceil(2 * length / self.res)) + 1))
        pts = a[:, None, :] + s[None, :, None] * (b - a)[:, None, :]
        i, j = self._ij(pts)
        ok: NDArray[np.bool_] = np.asarray(self.free[i, j].all(axis=1), dtype=bool)
        return ok

    def clearance(self, points: Array) -> Array:
        """Signed clearance of points from the obstacles, m (bilinear between the cells' exact values)."""
        p = np.asarray(points, dtype=float)
        u = (p - self.origin) / self.res - 0.5
        flat = u.reshape(-1, 2).T
        out: Array = ndimage.map_coordinates(self.clearance_grid, flat, order=1, mode="nearest")
        return out.reshape(p.shape[:-1])


def time_to_contact(p: Array, w: Array, radius: float) -> Array:
    """Time until |p - w t| = radius first (p the neighbour's position relative to the robot, w the robot's
    velocity relative to it; (..., 2)): 0 if already closer and approaching, inf if never."""
    pw = np.einsum("...i,...i->...", p, w)
    ww = np.einsum("...i,...i->...", w, w)
    c = np.einsum("...i,...i->...", p, p) - radius * radius
    disc = pw * pw - ww * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (pw - np.sqrt(np.maximum(disc, 0.0))) / ww
    out = np.where((disc > 0) & (pw > 0) & (ww > 0), t, np.inf)
    out = np.where(c <= 0, np.where(pw > 0, 0.0, np.inf), out)
    return np.maximum(out, 0.0)


def candidate_set(headings: int, speeds: int) -> Array:
    """(C, 2) unit-speed candidate velocities: standstill and a polar grid (fractions of the limit)."""
    ang = np.linspace(0.0, 2 * np.pi, headings, endpoint=False)
    sp = np.arange(1, speeds + 1) / speeds
    grid = (sp[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)[None]).reshape(-1, 2)
    return np.vstack([np.zeros((1, 2)), grid])


def avoid(
    q: Array,
    v: Array,
    v_pref: Array,
    v_max: float,
    radius: float,
    config: NavigationConfig,
    clearance: Callable[[Array], Array] | None = None,
    epsilon: float = 0.2,
) -> Array:
    """Sampling-based RVO (module docstring), all robots at once: (N, 2) velocities from positions q,
    current velocities v and preferred velocities v_pref. ``radius``: centre distance of a contact;
    ``clearance``: signed clearance of points (..., 2) from the obstacles (None: no obstacles)."""
    n = q.shape[0]
    base = candidate_set(config.headings, config.speeds) * v_max
    pref = v_pref[:, None, :] * np.array([1.0, 2 / 3, 1 / 3])[None, :, None]
    cand = np.concatenate([pref, np.broadcast_to(base, (n, *base.shape))], axis=1)  # (N, C, 2)
    penalty = np.hypot(*(cand - v_pref[:, None, :]).transpose(2, 0, 1))
    along = v_pref / np.maximum(np.hypot(*v_pref.T), 1e-12)[:, None]
    left = along[:, None, 0] * cand[..., 1] - along[:, None, 1] * cand[..., 0]
    penalty += config.side_bias * np.maximum(left, 0.0)
    k = min(config.neighbours, n - 1)
    if k > 0:
        reach = 2 * v_max * config.horizon + radius
        dist, idx = cKDTree(q).query(q, k=k + 1, distance_upper_bound=reach)
        idx, dist = idx[:, 1:], dist[:, 1:]
        real = np.isfinite(dist)
        j = np.where(real, idx, 0)
        p = np.where(real[..., None], q[j] - q[:, None, :], 1e6)  # (N, K, 2); absent: far away
        vj = np.where(real[..., None], v[j], 0.0)
        w = 2 * cand[:, :, None, :] - v[:, None, None, :] - vj[:, None, :, :]  # (N, C, K, 2)
        tc = time_to_contact(np.broadcast_to(p[:, None], w.shape), w, radius).min(axis=2)
        with np.errstate(divide="ignore"):
            penalty = penalty + np.where(tc <= config.horizon, config.weight / np.maximum(tc, 1e-3), 0.0)
    if clearance is not None:
        now = clearance(q)[:, None]
        floor = epsilon + config.obstacle_margin
        for t in config.obstacle_times:
            c = clearance(q[:, None, :] + t * cand)
            penalty = np.where((c >= floor) | (c >= now - 1e-9), penalty, np.inf)
    best = np.argmin(penalty, axis=1)
    out: Array = cand[np.arange(n), best]
    out[~np.isfinite(penalty[np.arange(n), best])] = 0.0
    return out


def _bounds(obstacles: ObstacleMap, points: Array) -> tuple[float, float, float, float]:
    lo, hi = points.min(axis=0) - 5.0, points.max(axis=0) + 5.0
    b = obstacles.bounds()
    if b is not None:
        lo, hi = np.minimum(lo, b[:2]), np.maximum(hi, b[2:])
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def run_navigation(
    scenario: Scenario,
    progress: Callable[[int], None] | None = None,
    config: NavigationConfig = NavigationConfig(),
) -> NavigationResult:
    """Run the per-robot baseline (module docstring) on ``scenario``'s map and start for its duration, or
    until the goal has been held ``metrics.settle`` s or every robot away from its slot is stuck.

    Raises ScenarioError if the scenario is not a plan (``[trajectory] kind = "plan"``) or a robot's slot
    cannot be reached on the grown map."""
    wall0 = time.perf_counter()
    if not isinstance(scenario.trajectory, PlanSection):
        raise ScenarioError(
            'the per-robot navigation baseline needs a planning scenario: [trajectory] kind = "plan" with a '
            f"goal and a tolerance (got kind = {scenario.trajectory.kind!r})"
        )
    plan = scenario.trajectory
    robot = scenario.robot
    eps = robot.epsilon
    goal = goal_state(scenario)
    assert goal is not None
    pose = initial_poses(scenario)
    obstacles = build_obstacles(scenario, pose)
    world = build_world(scenario, pose, obstacles)
    q0 = world.q.copy()
    slots = goal_slots(q0, goal, config.assign)
    limit = plan_config(scenario).speed_limit
    cruise = plan.speed * limit
    inflate = eps + plan.margin
    field = GuidanceField(
        obstacles,
        slots,
        _bounds(obstacles, np.vstack([q0, slots])),
        inflate,
        config.resolution,
        config.max_cells,
    )
    cut = ~np.isfinite(field.geodesic(q0))
    if cut.any():
        raise ScenarioError(
            f"{int(cut.sum())} robots (first: robot {int(np.flatnonzero(cut)[0])}) cannot reach the goal "
            f"region: no way on the map with the obstacles grown by epsilon + margin = {inflate:g} m"
        )
    clearance = None if obstacles.empty else field.clearance
    recorder = Recorder(2 * eps, scenario.steps + 1, obstacles, eps)
    radius = 2 * eps + scenario.delta
    dt, settle = scenario.dt, scenario.metrics.settle
    every = max(1, round(1.0 / dt))
    regroup = None if config.reassign is None else max(1, round(config.reassign / dt))
    history: deque[Array] = deque(maxlen=round(config.stuck_window) + 1)
    nan5, nan3 = np.full(5, np.nan), np.full(3, np.nan)
    v = np.zeros_like(q0)
    travelled = np.zeros(q0.shape[0])
    team_travelled = 0.0
    held_since: float | None = None
    reason = ""
    steps = 0
    mu_prev = q0.mean(axis=0)
    for k in range(scenario.steps):
        t = k * dt
        q = world.q.copy()
        if regroup is not None and k and k % regroup == 0:
            slots = assign_slots(q, slots)
        a = abstract_state(q)
        # where each robot aims: its slot when in sight, else ahead along the shortest way to the goal region
        to_slot = slots - q
        gap = np.hypot(*to_slot.T)
        sees = field.visible(q, slots)
        target = np.where(sees[:, None], slots, field.carrot(q, config.lookahead))
        d = target - q
        dn = np.maximum(np.hypot(*d.T), 1e-9)
        speed = np.where(sees, np.minimum(cruise, gap / config.arrive), cruise)
        speed = np.where(gap < 1e-3, 0.0, speed)
        v_pref = d * (speed / dn)[:, None]
        u = avoid(q, v, v_pref, limit, radius, config, clearance, eps)
        heading = world.heading
        lin, omega = reference_to_unicycle(u, heading, robot.offset)
        left, right = apply_motor_limits(*unicycle_to_wheels(lin, omega, robot.wheel_base), robot)
        recorder.add(
            StepRecord(
                t=t,
                q=q,
                pose=world.poses(),
                a=a,
                a_des=goal,
                a_est=nan5,
                a_dot_cmd=nan5,
                u_tilde=u,
                u_hat=np.zeros_like(u),
                wheels=np.column_stack([left, right]),
                aerial=nan3,
                n_seen=q.shape[0],
            )
        )
        steps += 1
        if progress is not None:
            progress(1)
        ok, _ = goal_reached(np.array([t]), a[None, :], goal, plan.tolerance)
        held_since = (t if held_since is None else held_since) if ok else None
        if held_since is not None and t - held_since >= settle:
            break
        if k % every == 0:
            history.append(q)
            if len(history) == history.maxlen and held_since is None:
                away = gap > config.at_slot
                stuck = away & (np.hypot(*(q - history[0]).T) < config.stuck_distance)
                if away.any() and np.array_equal(stuck, away):
                    reason = (
                        f"stalled at t = {t:.1f} s: {int(stuck.sum())} robots stuck (moved less than "
                        f"{config.stuck_distance:g} m in {config.stuck_window:g} s)"
                    )
                    break
        world.step(left, right, dt)
        q1 = world.q
        v = (q1 - q) / dt
        travelled += np.hypot(*(q1 - q).T)
        mu = q1.mean(axis=0)
        team_travelled += float(np.hypot(*(mu - mu_prev)))
        mu_prev = mu
    series = recorder.stats().series
    reached, when = goal_reached(series["t"], series["a"], goal, plan.tolerance)
    collisions = int(series["collisions"].sum())
    contacts = int(series["obstacle_contacts"].sum()) if "obstacle_contacts" in series else 0
    min_clear = float(series["obstacle_clearance"].min()) if "obstacle_clearance" in series else float("inf")
    if not reached and not reason:
        q = world.q
        away = np.hypot(*(slots - q).T) > config.at_slot
        stuck = away & (np.hypot(*(q - history[0]).T) < config.stuck_distance) if history else away
        reason = (
            f"timeout: {int(away.sum())} robots not at their slots after {steps * dt:g} s "
            f"({int(stuck.sum())} stuck)"
        )
    return NavigationResult(
        success=reached and collisions == 0 and contacts == 0,
        reached=reached,
        time_to_goal=when,
        collisions=collisions,
        obstacle_contacts=contacts,
        min_obstacle_clearance=min_clear,
        min_separation=float(series["min_separation"].min()),
        path_length=float(travelled.mean()),
        team_path_length=team_travelled,
        steps=steps,
        wall_time=time.perf_counter() - wall0,
        reason=reason,
    )
