"""The per-robot navigation baseline (sim/navigation.py): the goal slots are the method's affine map of the
start, the guidance field leads around a wall, the avoidance keeps robots driven head-on apart, a small
seeded run reaches its goal, and bad input is an error naming the problem."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from skyherd.abstraction.ellipse import to_covariance
from skyherd.abstraction.phi import team_statistics
from skyherd.errors import ScenarioError
from skyherd.model.obstacles import ObstacleMap, frame, wall_pieces
from skyherd.sim.navigation import GuidanceField, NavigationConfig, avoid, goal_slots, run_navigation
from skyherd.sim.scenario import load_scenario, parse_scenario


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slots_are_the_affine_map_of_the_start(seed: int) -> None:
    """slot_i = mu_g + M (q_i - mu_0): the slots' mean and covariance are the goal's, every slot's
    Mahalanobis distance is its robot's; re-assigning keeps the set and never lengthens the total way."""
    rng = np.random.default_rng(seed)
    q0 = rng.normal(size=(20, 2)) * [2.0, 0.7] + [1.0, -3.0]
    goal = np.array([12.0, 4.0, rng.uniform(-1.5, 1.5), 1.7, 0.4])
    slots = goal_slots(q0, goal)
    mu_g, sig_g = to_covariance(goal)
    mu, sig = team_statistics(slots)
    np.testing.assert_allclose(mu, mu_g, atol=1e-9)
    np.testing.assert_allclose(sig, sig_g, atol=1e-9)
    mu0, sig0 = team_statistics(q0)
    m0 = np.einsum("ni,ij,nj->n", q0 - mu0, np.linalg.inv(sig0), q0 - mu0)
    m1 = np.einsum("ni,ij,nj->n", slots - mu_g, np.linalg.inv(sig_g), slots - mu_g)
    np.testing.assert_allclose(m1, m0, rtol=1e-9)
    # the method's assignment is the one of least total squared distance (a symmetric positive definite
    # map is the gradient of a convex function)
    _, cols = linear_sum_assignment(cdist(q0, slots, "sqeuclidean"))
    np.testing.assert_array_equal(cols, np.arange(20))
    moved = goal_slots(q0, goal, assign=True)
    np.testing.assert_allclose(np.sort(moved, axis=0), np.sort(slots, axis=0))
    assert np.hypot(*(moved - q0).T).sum() <= np.hypot(*(slots - q0).T).sum() + 1e-9


def walled_map() -> ObstacleMap:
    """A 12 x 8 m arena cut by a wall at x = 2 with one 1.2 m gap near its top (centre y = 2)."""
    wall = wall_pieces((2.0, -4.0), (2.0, 4.0), 0.2, [[6.0, 1.2]])
    return ObstacleMap((frame((-4.0, -4.0), (8.0, 4.0)), *wall))


def test_the_guidance_field_leads_through_the_gap() -> None:
    """A robot behind the wall (its goal not in sight) that follows the field's carrot reaches the goal
    beyond the gap, never touching an obstacle; the straight way would cross the wall."""
    obs = walled_map()
    start, goal = np.array([[0.0, -2.0]]), np.array([[4.0, -2.0]])
    field = GuidanceField(obs, goal, (-4.5, -4.5, 8.5, 4.5), inflate=0.3, resolution=0.1)
    assert not field.visible(start, goal)[0]
    assert np.isfinite(field.geodesic(start)[0])
    q, path = start.copy(), [start[0].copy()]
    for _ in range(2000):
        target = goal if field.visible(q, goal)[0] else field.carrot(q, 1.0)
        d = target - q
        q = q + 0.05 * d / max(float(np.hypot(*d[0])), 0.05)
        path.append(q[0].copy())
        if np.hypot(*(q - goal)[0]) < 0.05:
            break
    pts = np.array(path)
    assert np.hypot(*(q - goal)[0]) < 0.05
    assert obs.clearance(pts).min() > 0.2  # at least the robot's radius everywhere
    crossing = pts[np.argmin(np.abs(pts[:, 0] - 2.0))]
    assert 1.4 < crossing[1] < 2.6  # through the gap, not the wall
    # the geodesic distance is the way round the wall's end, longer than the straight 4 m
    assert field.geodesic(start)[0] > 7.0
    # the grid's free cells are those whose centre is epsilon + margin clear, by the exact clearance
    centres = field.centre(np.arange(field.free.size))
    exact = obs.clearance(centres).reshape(field.shape)
    np.testing.assert_array_equal(field.free, exact >= 0.3)
    near = np.abs(exact) < 1.0
    np.testing.assert_allclose(field.clearance_grid[near], exact[near], atol=1e-12)


def drive_head_on(avoidance: bool) -> tuple[float, np.ndarray, np.ndarray]:
    """Two robots 4 m apart, each preferring to drive straight through the other to 3 m beyond its start,
    moved as points at the velocity chosen; returns their smallest distance, their positions then and at
    the end."""
    cfg = NavigationConfig()
    q = np.array([[-2.0, 0.0], [2.0, 0.0]])
    goals = np.array([[3.0, 0.0], [-3.0, 0.0]])
    v = np.zeros_like(q)
    dt, closest, there = 0.05, np.inf, q
    for _ in range(1200):
        d = goals - q
        dist = np.hypot(*d.T)
        v_pref = d / np.maximum(dist, 1e-9)[:, None] * np.minimum(0.17, dist / 2.0)[:, None]
        v = avoid(q, v, v_pref, 0.215, 0.45, cfg) if avoidance else v_pref
        q = q + dt * v
        if np.hypot(*(q[0] - q[1])) < closest:
            closest, there = float(np.hypot(*(q[0] - q[1]))), q
    return closest, there, q


def test_avoidance_keeps_two_robots_driven_head_on_apart() -> None:
    """Driven head-on, the two robots pass each other (on the right) with their centres never closer than
    2 epsilon; without avoidance the same preferred velocities drive them into each other."""
    closest, there, q = drive_head_on(avoidance=True)
    assert closest >= 0.4
    assert q[0, 0] > 2.5 and q[1, 0] < -2.5
    assert there[0, 1] < -0.1 and there[1, 1] > 0.1  # each dodged to its own right
    closest, _, _ = drive_head_on(avoidance=False)
    assert closest < 0.1


TINY: dict[str, Any] = {
    "name": "tiny",
    "robots": 9,
    "duration": 160.0,
    "dt": 0.1,
    "seed": 4,
    "start": {"kind": "grid", "spacing": 1.0, "jitter": 0.05},
    "trajectory": {"kind": "plan", "goal": [7.0, 0.0, 0.0, 0.5, 0.5], "margin": 0.1, "speed": 0.8},
    "obstacles": [
        {"kind": "box", "min": [-4.0, -5.0], "max": [11.0, 5.0]},
        {"kind": "wall", "start": [3.5, -5.0], "end": [3.5, 5.0], "thickness": 0.2, "gaps": [[5.0, 2.0]]},
    ],
    "metrics": {"settle": 5.0},
}


def test_a_small_seeded_run_reaches_its_goal() -> None:
    """9 robots through a 2 m gap to their slots: goal reached (the method's own test), no contacts,
    stopped once the goal was held for metrics.settle; twice the same."""
    sc = parse_scenario(TINY)
    out = run_navigation(sc)
    assert out.reached and out.success, out.reason
    assert out.collisions == 0 and out.obstacle_contacts == 0
    assert out.min_separation >= 0.4 and out.min_obstacle_clearance >= 0.0
    assert out.time_to_goal is not None and out.time_to_goal < sc.duration
    assert out.steps * sc.dt == pytest.approx(out.time_to_goal + 5.0, abs=2 * sc.dt)
    assert out.path_length >= 7.0 - 1.0 and out.team_path_length == pytest.approx(7.0, abs=0.5)
    again = run_navigation(sc)
    assert (again.steps, again.path_length) == (out.steps, out.path_length)


def test_bad_input_is_an_error_naming_the_problem() -> None:
    """Not a planning scenario; a goal cut off by a wall without a gap."""
    with pytest.raises(ScenarioError, match='kind = "plan"'):
        run_navigation(load_scenario("sinusoid"))
    sealed = {**TINY, "obstacles": [TINY["obstacles"][0], {**TINY["obstacles"][1], "gaps": []}]}
    with pytest.raises(ScenarioError, match="cannot reach the goal"):
        run_navigation(parse_scenario(sealed))
    narrow = {**TINY, "obstacles": [TINY["obstacles"][0], {**TINY["obstacles"][1], "gaps": [[5.0, 0.5]]}]}
    with pytest.raises(ScenarioError, match="epsilon \\+ margin"):
        run_navigation(parse_scenario(narrow))
