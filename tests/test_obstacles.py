"""Obstacles (model/obstacles.py): the vectorised clearance against a per-point brute force, walls with gaps,
the bounding box, convex pieces, the record's counts, MuJoCo's walls, and the scenario's errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from skyherd.errors import ScenarioError
from skyherd.model.obstacles import ObstacleMap, frame, random_discs, wall_pieces
from skyherd.sim.compose import build_obstacles
from skyherd.sim.record import Recorder, StepRecord
from skyherd.sim.scenario import parse_scenario


def random_map(seed: int) -> ObstacleMap:
    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(rng.integers(0, 4)):
        c = rng.uniform(-4, 4, 2)
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.2, 1.5, k)  # a star-shaped polygon: non-convex in general
        pts = c + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])
        p = shapely.Polygon(pts)
        if p.is_valid and p.area > 1e-3:
            polys.append(p)
    nd = int(rng.integers(0, 5))
    return ObstacleMap(tuple(polys), rng.uniform(-4, 4, (nd, 2)), rng.uniform(0.1, 1.0, nd))


def brute_clearance(m: ObstacleMap, p: np.ndarray) -> float:
    """Per-point, per-obstacle: the exact disc distance, and shapely's on each polygon alone."""
    best = math.inf
    for c, r in zip(m.centers, m.radii, strict=True):
        best = min(best, math.hypot(p[0] - c[0], p[1] - c[1]) - r)
    pt = shapely.Point(p)
    for poly in m.polygons:
        d = poly.exterior.distance(pt) if poly.contains(pt) else poly.distance(pt)
        if poly.contains(pt):
            d = -min(
                [poly.exterior.distance(pt)] + [shapely.LinearRing(h).distance(pt) for h in poly.interiors]
            )
        best = min(best, d)
    return best


@given(st.integers(0, 10_000))
def test_clearance_equals_brute_force_on_random_maps(seed: int) -> None:
    m = random_map(seed)
    pts = np.random.default_rng(seed + 1).uniform(-6, 6, (40, 2))
    got = m.clearance(pts)
    want = np.array([brute_clearance(m, p) for p in pts])
    if m.empty:
        assert np.all(np.isinf(got))
        return
    # where polygons overlap, the union's boundary distance inside differs from the nearest single
    # polygon's; the sign (inside or not) and the distance outside must agree exactly
    outside = want >= 0
    assert np.allclose(got[outside], want[outside], atol=1e-9)
    assert np.all(got[~outside] < 0)


def test_wall_with_gaps_leaves_the_gaps_open() -> None:
    pieces = wall_pieces((0, -5), (0, 5), 0.2, [(5.0, 1.5), (8.0, 1.0)])
    m = ObstacleMap(tuple(pieces))
    # the gap centres (0, 0) and (0, 3) are free; their half widths minus epsilon are the clearance
    c = m.clearance([[0, 0], [0, 3], [0, 1.5], [0.5, -4]])
    assert c[0] == pytest.approx(0.75) and c[1] == pytest.approx(0.5)
    assert c[2] < 0  # inside the wall between the gaps
    assert c[3] == pytest.approx(0.4)
    with pytest.raises(ScenarioError, match="gap"):
        wall_pieces((0, 0), (1, 0), 0.2, [(0.9, 0.5)])


def test_bounding_box_blocks_outside() -> None:
    m = ObstacleMap((frame((-1, -1), (1, 1)),))
    c = m.clearance([[0, 0], [0.9, 0], [1.2, 0], [5, 5]])
    assert c[0] == pytest.approx(1.0) and c[1] == pytest.approx(0.1)
    assert c[2] < 0
    assert c[3] > 0  # beyond the band (a finite frame, 0.5 m thick)


def test_convex_pieces_cover_a_non_convex_polygon() -> None:
    u = shapely.Polygon([(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)])
    pieces = ObstacleMap((u,)).convex_pieces()
    polys = [shapely.Polygon(p) for p in pieces]
    assert all(p.equals(p.convex_hull) for p in polys)
    assert shapely.union_all(polys).symmetric_difference(u).area < 1e-9


def test_random_discs_keep_their_gap_and_the_keep_out() -> None:
    keep = shapely.Point(0, 0).buffer(2.0)
    c, r = random_discs(np.random.default_rng(3), 30, (0.2, 0.5), (-8, -8, 8, 8), 0.4, keep)
    d = np.hypot(*(c[:, None] - c[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.4
    assert np.all(np.hypot(*c.T) - r >= 2.0 + 0.4 - 1e-9)
    with pytest.raises(ScenarioError, match="fit"):
        random_discs(np.random.default_rng(3), 500, (0.5, 0.6), (-2, -2, 2, 2), 0.4, tries=2000)


def test_clearance_is_vectorised_at_a_thousand_robots() -> None:
    m = ObstacleMap(
        tuple(wall_pieces((5, -30), (5, 30), 0.3, [(30, 1.5)])), np.array([[0.0, 20.0]]), np.array([1.0])
    )
    pts = np.random.default_rng(0).uniform(-30, 30, (1000, 2))
    c = m.clearance(pts)
    assert c.shape == (1000,)
    near_wall = np.abs(pts[:, 0] - 5) < 0.15
    assert np.all(c[near_wall & (np.abs(pts[:, 1]) > 0.75)] < 0)


def _step(q: np.ndarray, t: float = 0.0) -> StepRecord:
    n = q.shape[0]
    z = np.zeros((n, 2))
    return StepRecord(
        t, q, np.zeros((n, 3)), np.zeros(5), np.zeros(5), np.zeros(5), np.zeros(5), z, z, z, np.zeros(3), n
    )


def test_recorder_counts_robot_steps_that_touch_an_obstacle() -> None:
    m = ObstacleMap((), np.array([[0.0, 0.0]]), np.array([1.0]))
    rec = Recorder(0.4, obstacles=m, epsilon=0.2)
    rec.add(_step(np.array([[1.1, 0.0], [5.0, 0.0], [0.0, 3.0]])))  # first robot's disc overlaps
    rec.add(_step(np.array([[1.3, 0.0], [5.0, 0.0], [0.0, 3.0]]), 0.1))
    s = rec.series()
    assert s["obstacle_contacts"].tolist() == [1, 0]
    assert s["obstacle_clearance"][0] == pytest.approx(-0.1)
    assert s["obstacle_clearance"][1] == pytest.approx(0.1)
    assert "obstacle_contacts" not in Recorder(0.4).series()


BASE = {
    "robots": 9,
    "duration": 1.0,
    "start": {"kind": "grid", "spacing": 1.0, "jitter": 0.0},
    "trajectory": {"kind": "waypoints", "points": [[0, 0, 0, 1, 1]]},
}


def test_scenario_obstacles_are_validated_with_their_field() -> None:
    bad = [
        ({"kind": "disc", "center": [9, 9], "radius": -1}, "obstacles[0].radius"),
        ({"kind": "polygon", "points": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "simple polygon"),
        ({"kind": "wall", "start": [5, 0], "end": [5, 1], "gaps": [[3, 1]]}, "gap"),
        ({"kind": "box", "min": [1, 1], "max": [0, 5]}, "must exceed"),
        ({"kind": "disc", "center": [9, 9], "radius": float("nan")}, "finite"),
        ({"kind": "hexagon"}, "obstacles[0]"),
    ]
    for ob, msg in bad:
        with pytest.raises(ScenarioError, match=msg.replace("[", r"\[").replace("]", r"\]")):
            parse_scenario({**BASE, "obstacles": [ob]})


def test_an_obstacle_on_the_start_is_an_error_before_running() -> None:
    sc = parse_scenario({**BASE, "obstacles": [{"kind": "disc", "center": [0.0, 0.0], "radius": 0.3}]})
    with pytest.raises(ScenarioError, match=r"obstacles\[0\] \(disc\) overlaps the team"):
        build_obstacles(sc)
    ok = parse_scenario({**BASE, "obstacles": [{"kind": "disc", "center": [9.0, 0.0], "radius": 0.3}]})
    assert len(build_obstacles(ok)) == 1


@pytest.mark.slow
def test_mujoco_stops_a_robot_at_a_wall_and_counts_the_contacts() -> None:
    pytest.importorskip("mujoco")
    from skyherd.model.diffdrive import DiffDrive
    from skyherd.world.physics import MujocoWorld

    wall = ObstacleMap(tuple(wall_pieces((1.0, -2.0), (1.0, 2.0), 0.2)))
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-2.0, -1.5, 0.0]])
    world = MujocoWorld(poses, DiffDrive(), obstacles=wall)
    ahead = np.array([0.3, 0.3, 0.0])
    for _ in range(150):  # 3 s at 0.3 m/s: without the wall the first two would reach x = 0.9
        world.step(ahead, ahead, 0.02)
    axle_x = world.poses()[:, 0]
    assert np.all(axle_x[:2] < 1.0 - 0.1 - 0.05)  # stopped at the wall's face (x = 0.9) by the body
    assert axle_x[2] == pytest.approx(-2.0)  # never driven
    assert world.obstacle_contacts is not None and world.obstacle_contacts > 0
    assert world.contacts == 0
    free = MujocoWorld(poses, DiffDrive())
    assert free.obstacle_contacts is None


def test_random_discs_start_again_when_they_wedge() -> None:
    """Placed one by one, discs can leave no room for the last; the placement then starts again from the
    same stream. A map that fits at once is the same with or without the restarts."""
    args = ((0.3, 0.6), (0.0, 0.0, 8.0, 10.0), 3.0)
    wedged = 0
    for seed in range(40):
        try:
            once = random_discs(np.random.default_rng(seed), 6, *args, tries=3000, restarts=0)
        except ScenarioError:
            c, r = random_discs(np.random.default_rng(seed), 6, *args, tries=3000, restarts=8)
            d = np.hypot(*(c[:, None] - c[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
            np.fill_diagonal(d, np.inf)
            assert len(r) == 6 and d.min() >= 3.0
            wedged += 1
            continue
        again = random_discs(np.random.default_rng(seed), 6, *args, tries=3000, restarts=8)
        assert np.array_equal(once[0], again[0]) and np.array_equal(once[1], again[1])
    assert 0 < wedged < 40


@pytest.mark.parametrize("seed", range(6))
def test_nearest_gives_what_clearance_gives(seed: int) -> None:
    """``nearest`` (the polygons measured only for the points that can be nearest or touch) equals the
    smallest clearance and the count below epsilon of ``clearance``, bit for bit, on random maps of walls,
    boxes and discs, for teams inside obstacles, near them, far from them and off the map's grid."""
    rng = np.random.default_rng(seed)
    polys = tuple(wall_pieces((rng.uniform(-5, 5), -10), (rng.uniform(-5, 5), 10), 0.3, [(10.0, 1.5)]))
    polys += (shapely.box(*rng.uniform(-8, -6, 2), *rng.uniform(6, 8, 2)).exterior.buffer(0.25),)
    centers, radii = rng.uniform(-6, 6, (5, 2)), rng.uniform(0.2, 0.8, 5)
    m = ObstacleMap(polys, centers, radii)
    for _ in range(40):
        q = rng.uniform(-1.5, 1.5, (rng.integers(1, 60), 2)) + rng.uniform(-12, 12, 2)
        c = m.clearance(q)
        assert m.nearest(q, 0.2) == (float(c.min()), int(np.count_nonzero(c < 0.2)))
