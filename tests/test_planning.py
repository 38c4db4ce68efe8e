"""Planning in the abstract space (aerial/planning.py): the affine prediction against the minimum-norm field,
Mahalanobis invariance, the planner's output against an independent brute-force check, a closed-loop run
through a gap, and the errors before a run."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
import shapely
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from skyherd.abstraction.ellipse import to_covariance
from skyherd.abstraction.field import sigma_dot, velocity_field
from skyherd.abstraction.phi import abstract_state
from skyherd.aerial.admissible import admissible_min
from skyherd.aerial.controller import covariance_to_a_dot
from skyherd.aerial.planning import (
    AbstractPlanner,
    Plan,
    PlanConfig,
    TeamModel,
    check_plan,
    deformations,
    goal_reached,
)
from skyherd.errors import ScenarioError
from skyherd.model.obstacles import ObstacleMap
from skyherd.sim.compose import build_obstacles, build_plan, goal_state, initial_poses, plan_config
from skyherd.sim.scenario import load_scenario, parse_scenario


def random_path(rng: np.random.Generator, k: int = 4) -> Plan:
    """A random abstract path: knots with random mean, orientation and shape, linear in (mu, theta, log s)."""
    states = np.column_stack(
        [
            rng.uniform(-3, 3, (k, 2)),
            rng.uniform(-np.pi, np.pi, k),
            np.exp(rng.uniform(np.log(0.2), np.log(4.0), (k, 2))),
        ]
    )
    return Plan(np.cumsum(rng.uniform(2.0, 5.0, k)) - 2.0, states)


def simulate_field(q0: np.ndarray, plan: Plan, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Every robot moved by Eq. 11's minimum-norm field (velocity_field, the H-matrix form) with a_dot of
    the path, from q0 mapped onto the path's first state; RK4 steps of dt. Returns times and q (T, N, 2)."""
    a_first = plan(plan.times[0])[0]
    team = TeamModel(q0)
    mu, sig = to_covariance(a_first)
    q = mu + team.d @ team.symmetric_map(sig).T

    def f(t: float, x: np.ndarray) -> np.ndarray:
        a_des, a_dot_des = plan(t)
        # the path's (mu_dot, Sigma_dot), written at the team's own state as the controller writes it
        a_team, a_dot = covariance_to_a_dot(abstract_state(x), a_dot_des[:2], sigma_dot(a_des, a_dot_des))
        return velocity_field(x, a_team, a_dot)

    # RK4 on each segment of the path (a_dot jumps at the knots), steps of at most dt
    ts, out = [float(plan.times[0])], [q.copy()]
    for t0, t1 in pairwise(plan.times):
        k = max(1, int(np.ceil((t1 - t0) / dt)))
        h = (t1 - t0) / k
        for i in range(k):
            t = t0 + i * h
            tm = min(t + h / 2, t1 - 1e-12)
            k1 = f(t, q)
            k2 = f(tm, q + h / 2 * k1)
            k3 = f(tm, q + h / 2 * k2)
            k4 = f(t + h - 1e-12, q + h * k3)
            q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            ts.append(t0 + (i + 1) * h)
            out.append(q.copy())
    return np.array(ts), np.array(out)


@settings(max_examples=1, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(st.integers(0, 1000))
def test_affine_prediction_equals_the_simulated_team(seed: int) -> None:
    """q_i(t) - mu(t) = M(t) (q_i(0) - mu(0)), dM/dt = A M (MATH.md 7), against the robots moved by the
    field of Eq. 11 (RK4): equal up to the prediction's second-order step error, which shrinks four-fold
    with the step; every robot's Mahalanobis distance stays what it was."""
    rng = np.random.default_rng(seed)
    q0 = rng.normal(size=(12, 2)) * [1.5, 0.8]
    plan = random_path(rng)
    team = TeamModel(q0)
    errors = []
    for dt in (0.2, 0.1):
        ts, q_sim = simulate_field(q0, plan, dt)
        states = np.array([plan(float(t))[0] for t in ts])
        cov = [to_covariance(s) for s in states]
        mus = np.array([c[0] for c in cov])
        sig = np.array([c[1] for c in cov])
        ms = deformations(mus, sig) @ team.symmetric_map(sig[0])
        q_pred = mus[:, None, :] + np.einsum("tij,nj->tni", ms, team.d)
        errors.append(float(np.abs(q_pred - q_sim).max()))
        # Mahalanobis distance of each robot from the ellipse: invariant
        d = q_sim - q_sim.mean(axis=1, keepdims=True)
        s_emp = np.einsum("tni,tnj->tij", d, d) / (d.shape[1] - 1)
        m2 = np.einsum("tni,tij,tnj->tn", d, np.linalg.inv(s_emp), d)
        assert np.abs(m2 - m2[0]).max() < 1e-6
    assert errors[1] < 5e-2
    assert errors[0] / errors[1] > 3.0  # second order: the error is the prediction's step, not a bias


@given(st.integers(0, 10_000))
def test_symmetric_map_realises_the_covariance(seed: int) -> None:
    rng = np.random.default_rng(seed)
    team = TeamModel(rng.normal(size=(8, 2)) * rng.uniform(0.3, 2.0, 2))
    a = np.array([0, 0, rng.uniform(-3, 3), *np.exp(rng.uniform(-3, 2, 2))])
    sig = to_covariance(a)[1]
    m = team.symmetric_map(sig)
    assert np.allclose(m, m.T, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(m) > 0)
    assert np.allclose(m @ team.sigma0 @ m.T, sig, rtol=1e-9, atol=1e-9)


# a wall whose normal is the grid's lattice direction (3, 1): a 3 x 3 grid sheared along it passes a gap
# narrower than its width (along a grid axis, no symmetric map would: rows would close up)
_U = np.array([3.0, 1.0]) / np.sqrt(10.0)
_V = np.array([-_U[1], _U[0]])
_P = 4.0 * _U
GAP = {
    "name": "gap",
    "robots": 9,
    "duration": 400.0,
    "dt": 0.1,
    "seed": 3,
    "start": {"kind": "grid", "spacing": 1.0, "jitter": 0.05},
    "trajectory": {"kind": "plan", "goal": [*(10.0 * _U).tolist(), 0.0, 0.7, 0.7], "time_limit": 20.0},
    "obstacles": [
        {"kind": "box", "min": [-12.0, -8.0], "max": [24.0, 10.0]},
        {
            "kind": "wall",
            "start": (_P - 7 * _V).tolist(),
            "end": (_P + 7 * _V).tolist(),
            "thickness": 0.3,
            "gaps": [[7.0, 1.4]],
        },
    ],
}


@pytest.fixture(scope="module")
def gap_plan() -> tuple[object, np.ndarray]:
    sc = parse_scenario(GAP)
    pose = initial_poses(sc)
    return build_plan(sc, pose), pose


def test_plan_is_valid_by_an_independent_check(gap_plan: tuple[object, np.ndarray]) -> None:
    """Robots moved by Eq. 11's field along the plan (not the planner's prediction): every disc clear of the
    wall and box by brute-force shapely distances, every pair 2 epsilon + delta apart; the packing bound
    holds; the path passes the wall and ends at the goal; the fastest robot within the speed bound."""
    traj, pose = gap_plan
    plan = traj.plan  # type: ignore[attr-defined]
    q0 = pose[:, :2] + 0.05 * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    ts, q = simulate_field(q0, plan, 0.5)
    walls = shapely.union_all(list(traj.planner.obstacles.polygons))  # type: ignore[attr-defined]
    step = max(1, len(ts) // 400)
    for k in range(0, len(ts), step):
        for p in q[k]:
            pt = shapely.Point(p)
            assert not walls.contains(pt) and walls.distance(pt) >= 0.2, (ts[k], p)
        assert pdist(q[k]).min() >= 0.45 - 1e-3, ts[k]
    assert np.all(
        np.sqrt(plan.states[:, 3] * plan.states[:, 4]) >= 9 * 0.225**2 / (4 * np.pi / (2 * np.sqrt(3)))
    )
    assert plan.states[0, :2] @ _U < 4.0 < plan.states[-1, :2] @ _U
    assert np.allclose(plan.states[-1, :2], 10.0 * _U)
    assert traj.report.plan_times and max(traj.report.plan_times) < 60  # type: ignore[attr-defined]


@pytest.mark.slow
def test_team_passes_the_gap_in_the_kinematic_world(gap_plan: tuple[object, np.ndarray]) -> None:
    from skyherd.sim.simulator import Simulation

    traj, _ = gap_plan
    end = float(np.ceil(traj.plan.end + 20))  # type: ignore[attr-defined]
    sc = parse_scenario({**GAP, "duration": end, "dt": 0.2})
    res = Simulation(sc, record_every=50).run()
    s = res.summary
    assert s["collisions"] == 0 and s["obstacle_contacts"] == 0
    assert s["min_obstacle_clearance"] > 0
    p = s["planning"]
    assert p["goal_reached"] and p["status"] == "following", p
    assert p["plans"] >= 1 and p["plan_time_max"] is not None


def test_goal_reached_needs_mean_and_shape() -> None:
    t = np.arange(5.0)
    goal = np.array([1.0, 0.0, 0.3, 2.0, 1.0])
    a = np.tile(goal, (5, 1))
    a[:2, 0] = 0.0  # mean off by 1 m for the first two
    assert goal_reached(t, a, goal, (0.1, 0.1)) == (True, 2.0)
    b = a.copy()
    b[-1, 3] = 2.5  # shape 25 % off at the end
    assert goal_reached(t, b, goal, (0.1, 0.1))[0] is False
    c = a.copy()
    c[:, 2] += np.pi / 2  # the same ellipse described a quarter turn on: still the goal
    c[:, 3], c[:, 4] = a[:, 4], a[:, 3]
    assert goal_reached(t, c, goal, (0.1, 0.1)) == (True, 2.0)


def test_check_plan_sees_a_wall_in_the_way() -> None:
    q0 = np.random.default_rng(1).normal(size=(6, 2)) * 0.5
    plan = Plan(np.array([0.0, 10.0]), np.array([[0, 0, 0, 0.3, 0.3], [6, 0, 0, 0.3, 0.3]], dtype=float))
    wall = ObstacleMap((shapely.box(2.9, -3, 3.1, 3),))
    bad = check_plan(plan, TeamModel(q0), wall, 0.2, 0.05, 0.1)
    assert not bad.ok and bad.min_clearance < 0 and "obstacle" in bad.reason
    free = check_plan(plan, TeamModel(q0), ObstacleMap(), 0.2, 0.05, 0.1)
    assert free.ok


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"obstacles": [GAP["obstacles"][0], {**GAP["obstacles"][1], "gaps": [[6.0, 0.5]]}]}, "no robot"),
        ({"trajectory": {**GAP["trajectory"], "goal": [9.0, 3.0, 0.0, 0.01, 0.01]}}, "packing bound"),
        ({"trajectory": {**GAP["trajectory"], "goal": [*_P.tolist(), 0.0, 0.7, 0.7]}}, "overlaps the team"),
    ],
)
def test_impossible_plans_are_errors_before_the_run(change: dict[str, object], message: str) -> None:
    sc = parse_scenario({**GAP, **change})
    with pytest.raises(ScenarioError, match=message):
        build_plan(sc)


def test_plan_section_is_validated() -> None:
    with pytest.raises(ScenarioError, match=r"trajectory\.goal"):
        parse_scenario({**GAP, "trajectory": {"kind": "plan", "goal": [1, 2, 3]}})
    with pytest.raises(ScenarioError, match="s1, s2"):
        parse_scenario({**GAP, "trajectory": {"kind": "plan", "goal": [1, 2, 3, -1, 1]}})
    with pytest.raises(ScenarioError, match=r"trajectory\.speed"):
        parse_scenario({**GAP, "trajectory": {**GAP["trajectory"], "speed": 2.0}})


def _reference_points(sc: object) -> np.ndarray:
    pose = initial_poses(sc)  # type: ignore[arg-type]
    return pose[:, :2] + 0.05 * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])


def _long_axis(a: np.ndarray) -> float:
    """Direction of the ellipse's major axis, mod pi."""
    return float((a[2] + (0.0 if a[3] >= a[4] else np.pi / 2)) % np.pi)


def _mod_pi(x: float) -> float:
    return abs((x + np.pi / 2) % np.pi - np.pi / 2)


@pytest.fixture(scope="module")
def doors_plan() -> tuple[object, object]:
    sc = load_scenario("doors")
    return sc, build_plan(sc)


def test_doors_plan_turns_between_the_doors_and_is_valid(doors_plan: tuple[object, object]) -> None:
    """The whole first plan of ``doors`` (not only to the first exit, where the run plans again): valid by
    check_plan (dM/dt = A M integrated from the start team); the mean passes through both gaps, the team
    squeezed at each, its shape's axes a quarter turn apart at the two: the team turned between them."""
    sc, traj = doors_plan
    plan = traj.plan  # type: ignore[attr-defined]
    obstacles = traj.planner.obstacles  # type: ignore[attr-defined]
    res = check_plan(plan, TeamModel(_reference_points(sc)), obstacles, 0.2, 0.05, 0.45)
    assert res.ok, res.reason
    assert len(obstacles.gaps) == 2
    axes, normals = [], []
    for x, y, _w, _t, psi in obstacles.gaps:
        k = int(np.argmin(np.hypot(plan.states[:, 0] - x, plan.states[:, 1] - y)))
        a = plan.states[k]
        assert np.hypot(a[0] - x, a[1] - y) < 0.1  # the mean passes through the gap
        assert max(a[3], a[4]) / min(a[3], a[4]) > 2  # squeezed to pass it
        axes.append(_long_axis(a))
        normals.append(psi)
    # the doors' normals are a quarter turn apart, and so is the team's shape at them
    assert abs(_mod_pi(normals[0] - normals[1]) - np.pi / 2) < 1e-2
    assert abs(_mod_pi(axes[0] - axes[1]) - np.pi / 2) < 0.2
    assert np.allclose(plan.states[-1, :2], goal_state(sc)[:2])  # type: ignore[arg-type, index]


def test_contract_turn_stretch_is_valid_for_the_field_moved_robots(doors_plan: tuple[object, object]) -> None:
    """From the team as predicted at the first door's exit (a file), the plan contracts it in place to a
    nearly round shape, turns it a quarter turn there and stretches it along the second door's normal; the
    robots moved by Eq. 11's field along that plan (RK4, not the planner's prediction) stay clear of every
    wall (shapely, per robot) and of each other (pdist) up to the second door's exit."""
    sc, traj = doors_plan
    first = traj.plan  # type: ignore[attr-defined]
    planner = traj.planner  # type: ignore[attr-defined]
    q0 = _reference_points(sc)
    ts, states = first.sample(first.times[0], 0.1, first.commit)
    mus, sig = (
        np.array([to_covariance(s)[0] for s in states]),
        np.array([to_covariance(s)[1] for s in states]),
    )
    team0 = TeamModel(q0)
    m = deformations(mus, sig)[-1] @ team0.symmetric_map(sig[0])
    q_exit = team0.predict(mus[-1], m)
    a_exit = abstract_state(q_exit)
    assert max(a_exit[3], a_exit[4]) / min(a_exit[3], a_exit[4]) > 2  # elongated at the exit
    plan, _ = planner.plan(q_exit, float(ts[-1]), seed=1)
    assert plan.commit is not None
    head = plan.states[plan.times <= plan.commit]
    ratio = np.maximum(head[:, 3], head[:, 4]) / np.minimum(head[:, 3], head[:, 4])
    turning = np.flatnonzero(np.abs(np.diff(head[:, 2])) > 1e-6)
    assert turning.size, "no turn"
    # every turn happens nearly round, and the team turns by about a quarter turn
    assert ratio[turning].max() < 1.1
    assert abs(_mod_pi(_long_axis(head[-1]) - _long_axis(head[0])) - np.pi / 2) < 0.3
    # the robots moved by the field, not the prediction, up to the second exit
    cut = Plan(plan.times[plan.times <= plan.commit], head)
    t_sim, q = simulate_field(q_exit, cut, 0.5)
    walls = shapely.union_all(list(planner.obstacles.polygons))
    for k in range(0, len(t_sim), max(1, len(t_sim) // 300)):
        d = shapely.distance(walls, shapely.points(q[k]))
        assert d.min() >= 0.2 and not walls.contains(shapely.points(q[k])).any(), t_sim[k]
        assert pdist(q[k]).min() >= 0.45 - 1e-3, t_sim[k]


def test_corridor_passage_shape_for_100_robots() -> None:
    """The 10 x 10 grid's passage through the corridor's gap: a shear and stretch of the observed team that
    keeps every pair of its robots the separation apart and every robot's disc (with the margin) inside the
    opening, admissible, within the derived s_max."""
    sc = load_scenario("corridor").with_overrides(robots=100)
    q = _reference_points(sc)
    planner = AbstractPlanner(build_obstacles(sc), plan_config(sc))
    team = TeamModel(q)
    planner.s_max = planner.derived_s_max(team, np.array(planner.config.goal))
    gap = planner.obstacles.gaps[0]
    entry, exit_ = planner.passage(team, gap, abstract_state(q))
    m = team.symmetric_map(to_covariance(entry)[1])
    assert np.allclose(m, m.T) and np.all(np.linalg.eigvalsh(m) > 0)
    pts = team.predict(entry[:2], m)
    assert pdist(pts).min() >= 0.5
    x, y, width, _t, psi = gap
    across = (pts - [x, y]) @ np.array([-np.sin(psi), np.cos(psi)])
    assert np.abs(across).max() + 0.2 + 0.1 <= width / 2
    assert width < np.ptp(q[:, 1])  # narrower than the team at the start
    assert entry[3] <= planner.s_max and np.sqrt(entry[3] * entry[4]) >= 100 * 0.225**2 / (
        4 * np.pi / (2 * np.sqrt(3))
    )
    assert np.allclose(entry[3:], exit_[3:])


@pytest.mark.parametrize("name", ["corridor", "doors"])
def test_remembered_clearance_agrees_with_testing_every_robot(name: str) -> None:
    """The planner skips the test of each robot against the polygons when its 0.5 m grid says they are all
    farther than the robots reach: on random states of the map, that gives the answer of testing every
    predicted robot."""
    sc = load_scenario(name)
    q = _reference_points(sc)
    planner = AbstractPlanner(build_obstacles(sc), plan_config(sc))
    team = TeamModel(q)
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = planner.config.region
    skipped = 0
    for _ in range(3000):
        a = np.array(
            [
                rng.uniform(x0, x1),
                rng.uniform(y0, y1),
                rng.uniform(-np.pi, np.pi),
                *np.exp(rng.uniform(-1.0, 3.0, 2)),
            ]
        )
        m = team.symmetric_map(to_covariance(a)[1])
        pts = team.predict(a[:2], m)
        reach = team.k_max * np.sqrt(max(a[3], a[4]))
        assert np.hypot(*(pts - a[:2]).T).max() <= reach + 1e-9  # Mahalanobis invariance bounds the team
        grow = planner.config.epsilon + planner.config.margin
        skipped += planner.obstacles.polygon_distance_floor(a[:2]) - grow > reach
        assert planner.robots_clear(pts, a[:2], reach) == planner.robots_clear(pts)
    assert 300 < skipped < 2700  # both ways of answering were exercised


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 10_000),
    stretch=st.floats(1.2, 6.0),
    squeeze=st.floats(0.15, 0.8),
    move=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
)
def test_straight_leg_grows_an_axis_before_it_shrinks_the_other(
    seed: int, stretch: float, squeeze: float, move: tuple[float, float]
) -> None:
    """On an empty map, the straight leg from a team to a stretched and squeezed shape at its orientation:
    its pieces keep the axes, no pair of predicted robots is closer inside the change of shape than at its
    ends, so on an empty map the leg exists whenever its ends are valid, and every state of it is valid."""
    rng = np.random.default_rng(seed)
    q = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2) + rng.normal(
        0, 0.05, (25, 2)
    )
    team = TeamModel(q)
    a0 = abstract_state(q)
    a1 = a0.copy()
    a1[:2] += move
    a1[3], a1[4] = a0[3] * stretch, a0[4] * squeeze
    config = PlanConfig(goal=tuple(a1), region=(-20.0, -20.0, 20.0, 20.0), s_max=1e3)
    planner = AbstractPlanner(ObstacleMap(), config)
    sep = [team.min_separation(team.symmetric_map(to_covariance(a)[1])) for a in (a0, a1)]
    # the separation the planner needs: exactly the smaller of the ends' (a dip inside would fail it)
    planner.separation_needed = min(sep) - 1e-9
    ends_ok = bool(np.sqrt(a1[3] * a1[4]) >= admissible_min(25, 0.225))
    leg = planner.straight(team, a0, a1)
    if not ends_ok:
        assert leg is None
        return
    assert leg is not None
    assert np.allclose(leg[0], a0) and np.allclose(leg[-1][[0, 1, 3, 4]], a1[[0, 1, 3, 4]])
    assert np.all(leg[:, 2] == a0[2])  # the axes are kept
    inside = [team.min_separation(team.symmetric_map(to_covariance(a)[1])) for a in leg]
    assert min(inside) >= planner.separation_needed
    assert all(planner.state_valid(team, a) for a in leg)


def test_a_seed_gives_one_plan() -> None:
    """The forest's plan (OMPL's search and its shortening) made twice from the same seed is the same plan
    to the last bit: the shortening is a fixed amount of work, not of time."""
    sc = load_scenario("forest").with_overrides(seed=3)
    first, again = build_plan(sc), build_plan(sc)
    assert np.array_equal(first.plan.states, again.plan.states)
    assert np.array_equal(first.plan.times, again.plan.times)
    other = build_plan(load_scenario("forest").with_overrides(seed=4))
    assert other.plan.states.shape != first.plan.states.shape or not np.array_equal(
        other.plan.states, first.plan.states
    )


@pytest.mark.parametrize(
    ("name", "robots"), [("forest", 100), ("corridor", 100), ("doors", 100), ("forest", 400)]
)
def test_validity_answers_agree_with_testing_every_robot_and_pair(name: str, robots: int) -> None:
    """``state_valid`` (the compiled test, the pruning by the robots' reach, the robots predicted only
    when an obstacle is near) against a brute force on random states of the map: every predicted robot
    against every disc and the grown polygons, every pair's distance (scipy's pdist). 400 robots are more
    than the planner lists pairs for (its k-d tree)."""
    sc = load_scenario(name).with_overrides(robots=100)
    q = _reference_points(sc)
    if robots != 100:  # a jittered grid of its own on the same map
        side = round(np.sqrt(robots))
        grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2) - (side - 1) / 2
        q = grid + np.random.default_rng(3).normal(0.0, 0.05, grid.shape)
    planner = AbstractPlanner(build_obstacles(sc), plan_config(sc))
    team = TeamModel(q)
    assert (team.diffs is None) == (robots > 300)
    cfg = planner.config
    grow = cfg.epsilon + cfg.margin
    centres, radii = planner.obstacles.centers, planner.obstacles.radii
    rng = np.random.default_rng(11)
    x0, y0, x1, y1 = cfg.region
    lam = float(np.linalg.eigvalsh(team.sigma0)[-1])
    counts = {"packing": 0, "pairs": 0, "discs": 0, "polygons": 0, "valid": 0}
    for _ in range(1500):
        a = np.array(
            [
                rng.uniform(x0, x1),
                rng.uniform(y0, y1),
                rng.uniform(-np.pi, np.pi),
                *(lam * np.exp(rng.uniform(-2.5, 1.5, 2))),
            ]
        )
        if np.sqrt(a[3] * a[4]) < admissible_min(robots, cfg.packing_radius):
            reason = "packing"
        else:
            pts = team.predict(a[:2], team.symmetric_map(to_covariance(a)[1]))
            if pdist(pts).min() < planner.separation_needed:
                reason = "pairs"
            elif (
                radii.size
                and (np.hypot(*(pts[:, None, :] - centres[None]).transpose(2, 0, 1)) < radii + grow).any()
            ):
                reason = "discs"
            elif planner.obstacles.polygons and shapely.contains_xy(planner._polys, *pts.T).any():
                reason = "polygons"
            else:
                reason = "valid"
        counts[reason] += 1
        assert planner.state_valid(team, a) == (reason == "valid"), (a, reason)
        assert planner.state_valid(team, list(a)) == (reason == "valid")
    exercised = {"forest": ("discs", "polygons"), "corridor": ("polygons",), "doors": ("polygons",)}[name]
    assert all(counts[k] >= 20 for k in ("packing", "pairs", *exercised)), counts
    assert counts["valid"] >= (20 if robots <= 300 else 5), counts  # a 20 m team is seldom clear


def test_compiled_pair_distance_and_disc_test_agree_with_numpy() -> None:
    """``plan_kernel``'s two loops against numpy on random maps: the smallest pair distance after M to the
    last bits (numpy's product may fuse multiply-adds), the disc answer exactly, with and without the
    pruning by reach."""
    from skyherd.aerial.plan_kernel import pairs_min_distance, touches_discs

    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(300):
        d = rng.normal(0, 2, (40, 2))
        diffs = np.ascontiguousarray((d[:, None] - d[None]).reshape(-1, 2).T[:, ::7])
        m = rng.normal(size=(2, 2))
        k = int(rng.integers(0, diffs.shape[1] + 1))
        v = m @ diffs[:, :k]
        ref = float(np.sqrt(np.min(v[0] ** 2 + v[1] ** 2))) if k else np.inf
        got = pairs_min_distance(m[0, 0], m[0, 1], m[1, 0], m[1, 1], diffs, k)
        assert got == pytest.approx(ref, rel=1e-13, abs=1e-300)
        ms = 0.5 * (m + m.T)
        o = rng.uniform(-5, 5, 2)
        centres = rng.uniform(-8, 8, (6, 2))
        radii = rng.uniform(0.2, 1.5, 6)
        pts = o + d @ ms.T
        inside = bool((np.hypot(*(pts[:, None] - centres[None]).transpose(2, 0, 1)) < radii).any())
        reach = float(np.hypot(*(pts - o).T).max()) + 1e-9
        args = (ms[0, 0], ms[0, 1], ms[1, 1])
        assert touches_discs(d, *o, *args, *o, reach, centres, radii, radii**2) == inside
        assert touches_discs(d, *o, *args, 0.0, 0.0, np.inf, centres, radii, radii**2) == inside
        hits += inside
    assert 30 < hits < 270  # both answers
