"""Collision avoidance in the null space of d phi (Section III-B, Eqs. 12-19): the triad motion, the
decentralised rule (each robot alone agrees with the team), superposition with authority, the packing
bound, the keyframe trajectory and the neighbour sensor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from skyherd.abstraction.field import noncompressive_part
from skyherd.abstraction.nullspace import (
    AvoidanceConfig,
    avoidance_from_pairs,
    danger_pairs,
    near_pairs,
    null_space_residual,
    triad_gain,
)
from skyherd.abstraction.phi import jacobian
from skyherd.aerial.admissible import PACKING_DENSITY, admissible_command, admissible_min
from skyherd.aerial.keyframes import Keyframes
from skyherd.errors import ScenarioError
from skyherd.ground.avoidance import in_danger, robot_avoidance
from skyherd.ground.law import GroundConfig, robot_step
from skyherd.sim.team import TeamView, team_avoidance
from skyherd.transport.broadcast import Broadcast
from skyherd.world.neighbours import NeighbourSensor

seeds = st.integers(min_value=0, max_value=2**32 - 1)
CFG = AvoidanceConfig()


def packed(rng: np.random.Generator, n: int, spacing: float, jitter: float) -> np.ndarray:
    """A jittered hexagonal patch of n reference points, rotated and shifted at random."""
    side = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    row, col = idx // side, idx % side
    q = np.column_stack([col + 0.5 * (row % 2), row * np.sqrt(3) / 2]) * spacing
    q += rng.uniform(-jitter, jitter, q.shape)
    ang = rng.uniform(-np.pi, np.pi)
    r = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    return q @ r.T + rng.uniform(-3, 3, 2)


def packed_team(seed: int, n: int = 120) -> np.ndarray:
    rng = np.random.default_rng(seed)
    spacing = rng.uniform(0.40, 0.62)
    return packed(rng, n, spacing, rng.uniform(0.0, 0.12))


def rel_null_residual(q: np.ndarray, u: np.ndarray) -> float:
    """|d phi u| / |u| with the analytic Jacobian (0 if u = 0)."""
    norm = float(np.linalg.norm(u))
    return float(np.linalg.norm(jacobian(q) @ u.ravel())) / norm if norm else 0.0


@given(seed=seeds, n=st.integers(3, 60), lam=st.floats(-5, 5))
def test_a_triad_motion_is_in_the_null_space_for_any_n(seed: int, n: int, lam: float) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 2)) * np.array([2.0, 1.0])
    i, j, k = rng.choice(n, 3, replace=False)
    u = np.zeros((n, 2))
    u[i], u[j], u[k] = lam * (q[j] - q[k]), lam * (q[k] - q[i]), lam * (q[i] - q[j])
    assert np.linalg.norm(jacobian(q) @ u.ravel()) <= 1e-9 * max(np.linalg.norm(u), 1e-300)


def test_the_gain_is_eq19() -> None:
    """Without lookahead the gain is the paper's Eq. 19, zero at D; with it, Eq. 19 with R for D."""
    eps, delta, alpha = CFG.epsilon, CFG.delta, CFG.alpha
    d = np.array([0.30, 0.40, 0.44, 0.45, 0.48, 0.6])
    paper = AvoidanceConfig(lookahead=0.0)
    expect = alpha * (2 * eps / (2 * eps + delta)) * ((2 * eps + delta) / d - 1)
    np.testing.assert_allclose(triad_gain(d, paper), np.maximum(expect, 0.0))
    assert triad_gain(0.45, paper) == 0.0 and triad_gain(0.40, paper) > triad_gain(0.44, paper) > 0
    big = 2 * eps + 2 * delta  # the default lookahead is delta
    assert CFG.reach == pytest.approx(big)
    expect = alpha * (2 * eps / big) * (big / d - 1)
    np.testing.assert_allclose(triad_gain(d, CFG), np.maximum(expect, 0.0))
    assert triad_gain(big, CFG) == 0.0 and triad_gain(0.48, CFG) > 0


@settings(max_examples=25)
@given(seed=seeds)
def test_team_avoidance_is_in_the_null_space_of_dphi(seed: int) -> None:
    q = packed_team(seed)
    u = team_avoidance(q, CFG)
    assert rel_null_residual(q, u) <= 1e-9
    assert np.linalg.norm(null_space_residual(q, u)) <= 1e-12 * max(1.0, float(np.linalg.norm(u)))


def test_avoidance_acts_on_packed_teams_and_not_on_sparse_ones() -> None:
    acted = [np.count_nonzero(np.any(team_avoidance(packed_team(s), CFG) != 0, axis=1)) for s in range(8)]
    assert sum(acted) > 20
    rng = np.random.default_rng(3)
    sparse = packed(rng, 100, 0.7, 0.05)
    assert not np.any(team_avoidance(sparse, CFG))


@pytest.mark.parametrize("seed", range(6))
def test_each_robot_alone_agrees_with_the_team(seed: int) -> None:
    """robot_avoidance from one robot's own neighbour view (within the sensing radius) equals the team's
    vectorised u_hat, robot by robot, and the robots it moves are exactly the team's."""
    q = packed_team(seed, n=150)
    team = team_avoidance(q, CFG)
    tree = cKDTree(q)
    alone = np.empty_like(team)
    for i in range(q.shape[0]):
        seen = [k for k in tree.query_ball_point(q[i], CFG.radius) if k != i]
        rng = np.random.default_rng([seed, i])
        view = q[rng.permutation(seen)]  # anonymous: the order carries no identity
        alone[i] = robot_avoidance(q[i], view, CFG)
    np.testing.assert_allclose(alone, team, rtol=1e-12, atol=1e-15)
    assert np.array_equal(np.any(alone != 0, axis=1), np.any(team != 0, axis=1))


def test_a_robot_that_sees_too_little_disagrees() -> None:
    """The sensing radius is not decorative: with views cut at D the rule no longer agrees."""
    cut = []
    for seed in range(6):
        q = packed_team(seed, n=150)
        team = team_avoidance(q, CFG)
        tree = cKDTree(q)
        for i in range(q.shape[0]):
            seen = [k for k in tree.query_ball_point(q[i], CFG.danger) if k != i]
            cut.append(np.allclose(robot_avoidance(q[i], q[seen], CFG), team[i], atol=1e-15))
    assert not all(cut)


def test_a_sensing_radius_below_the_rule_s_reach_is_refused() -> None:
    with pytest.raises(ScenarioError, match="sensing_radius"):
        AvoidanceConfig(sensing_radius=1.0)
    assert AvoidanceConfig().radius == pytest.approx(5 * CFG.reach)
    assert AvoidanceConfig(lookahead=0.0).radius == pytest.approx(5 * CFG.danger)
    with pytest.raises(ScenarioError, match="lookahead"):
        AvoidanceConfig(lookahead=-0.1)


def test_the_pair_of_a_triad_separates_eq18() -> None:
    for seed in range(8):
        q = packed_team(seed)
        res = avoidance_from_pairs(q, near_pairs(q, CFG), CFG)
        for (i, j, k), lam in zip(res.triads, res.lam, strict=True):
            u = np.zeros_like(q)
            u[i], u[j], u[k] = lam * (q[j] - q[k]), lam * (q[k] - q[i]), lam * (q[i] - q[j])
            assert (u[i] - u[j]) @ (q[i] - q[j]) > 0
            assert not res.danger[k]  # the third is free


def _broadcast(rng: np.random.Generator, q: np.ndarray) -> Broadcast:
    from skyherd.abstraction.phi import abstract_state

    a = abstract_state(q)
    a_dot = np.concatenate([rng.normal(0, 0.05, 2), rng.normal(0, 0.1, 1), -rng.uniform(0, 0.5, 2) * a[3:]])
    return Broadcast(stamp=0.0, a=a, a_dot=a_dot)


@settings(max_examples=40)
@given(seed=seeds)
def test_no_step_brings_a_pair_in_danger_closer(seed: int) -> None:
    """Random packed teams under a random compressing command: with the abstract term limited for robots
    in danger and u_hat added, every pair closer than D separates or holds, in rate and over an Euler step."""
    q = packed_team(seed)
    rng = np.random.default_rng(seed)
    msg = _broadcast(rng, q)
    th = rng.uniform(-np.pi, np.pi, q.shape[0])
    heading = np.column_stack([np.cos(th), np.sin(th)])
    res = avoidance_from_pairs(q, near_pairs(q, CFG), CFG)
    cmd = robot_step(q, heading, msg, GroundConfig(avoidance=CFG), TeamView(res, CFG))
    u = cmd.u_tilde + cmd.u_hat
    pairs = danger_pairs(q, CFG)
    i, j = pairs[:, 0], pairs[:, 1]
    rate = np.einsum("ij,ij->i", u[i] - u[j], q[i] - q[j])
    assert np.all(rate >= -1e-12)
    q1 = q + 0.02 * u
    before = np.linalg.norm(q[i] - q[j], axis=1)
    after = np.linalg.norm(q1[i] - q1[j], axis=1)
    assert np.all(after >= before - 1e-12)


def test_without_the_limit_the_same_commands_bring_pairs_closer() -> None:
    """The property above is not automatic: the bare abstract term compresses pairs in danger."""
    closing = 0
    for seed in range(10):
        q = packed_team(seed)
        rng = np.random.default_rng(seed)
        msg = _broadcast(rng, q)
        heading = np.tile([1.0, 0.0], (q.shape[0], 1))
        u = robot_step(q, heading, msg).u_tilde
        pairs = danger_pairs(q, CFG)
        i, j = pairs[:, 0], pairs[:, 1]
        closing += int(np.count_nonzero(np.einsum("ij,ij->i", u[i] - u[j], q[i] - q[j]) < 0))
    assert closing > 0


@given(seed=seeds)
def test_the_noncompressive_part_is_psd_and_keeps_expansions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(2, 2))
    m = m + m.T
    plus = noncompressive_part(m)
    assert np.all(np.linalg.eigvalsh(plus) >= -1e-12)
    x = rng.normal(size=2)
    assert x @ plus @ x >= max(0.0, x @ m @ x) - 1e-12
    psd = m @ m.T
    np.testing.assert_allclose(noncompressive_part(psd), psd, atol=1e-12)


def test_repulsion_baseline_separates_but_leaves_the_null_space() -> None:
    q = packed_team(1)
    rep = AvoidanceConfig(method="repulsion")
    u = team_avoidance(q, rep)
    pairs = danger_pairs(q, CFG)
    assert pairs.shape[0] > 0
    assert rel_null_residual(q, u) > 1e-3


def test_in_danger_matches_eq12() -> None:
    assert in_danger([0, 0], [[0.44, 0.0], [3, 3]], CFG)
    assert not in_danger([0, 0], [[0.45, 0.0]], CFG)
    assert not in_danger([0, 0], np.empty((0, 2)), CFG)


def test_the_neighbour_sensor_is_exact_while_robots_move() -> None:
    rng = np.random.default_rng(7)
    q = packed(rng, 400, 0.46, 0.05)
    sensor = NeighbourSensor(CFG.danger, skin=0.1)
    for _ in range(30):
        got = {tuple(p) for p in sensor.pairs(q)}
        want = {tuple(sorted(p)) for p in cKDTree(q).query_pairs(CFG.danger * (1 - 1e-12))}
        d = np.linalg.norm(q[:, None] - q[None], axis=2)
        brute = {(a, b) for a, b in zip(*np.nonzero(d < CFG.danger), strict=True) if a < b}
        assert got == brute and want <= got
        q = q + rng.normal(0, 0.01, q.shape)
    assert 1 < sensor.rebuilds < 30


def test_the_packing_bound() -> None:
    rho = 0.225
    floor = admissible_min(100, rho)
    assert floor == pytest.approx(100 * rho**2 / (4 * PACKING_DENSITY))
    a = np.array([1.0, 2.0, 0.3, 0.5, 0.2])
    a_dot = np.array([0.1, 0.0, 0.01, -0.02, 0.01])
    a2, d2, raised = admissible_command(a, a_dot, 100, rho)
    assert raised
    assert np.sqrt(a2[3] * a2[4]) == pytest.approx(floor)
    assert a2[3] / a2[4] == pytest.approx(a[3] / a[4])
    np.testing.assert_array_equal(a2[:3], a[:3])
    h = 1e-6
    up, _, _ = admissible_command(a + h * a_dot, a_dot, 100, rho)
    dn, _, _ = admissible_command(a - h * a_dot, a_dot, 100, rho)
    np.testing.assert_allclose(d2[3:], (up[3:] - dn[3:]) / (2 * h), rtol=1e-6)
    big = np.array([0, 0, 0, 2 * floor, floor])
    same, _, raised = admissible_command(big, a_dot, 100, rho)
    assert not raised and same is big


def test_keyframes_ease_between_keys_with_their_derivative() -> None:
    kf = Keyframes(((0.0, 0, 0, 0, 1.0, 1.0), (10.0, 1, 2, np.pi, 2.0, 0.5)))
    _a0, d0 = kf(0.0)
    a1, d1 = kf(10.0)
    np.testing.assert_allclose(a1, [1, 2, np.pi, 2.0, 0.5])
    assert not np.any(d0) and not np.any(d1)
    for t in (1.0, 5.0, 8.5):
        h = 1e-5
        num = (kf(t + h)[0] - kf(t - h)[0]) / (2 * h)
        np.testing.assert_allclose(kf(t)[1], num, rtol=1e-6, atol=1e-9)
    assert kf(5.0)[0][2] == pytest.approx(np.pi / 2)


@settings(max_examples=40)
@given(seed=seeds, nf=st.integers(0, 60), nm=st.integers(0, 30))
def test_the_third_search_finds_exactly_the_free_robots_within_rho(seed: int, nf: int, nm: int) -> None:
    """The strip search equals brute force, also for points at exactly rho and on strip boundaries."""
    from skyherd.abstraction.nullspace import _free_within

    rng = np.random.default_rng(seed)
    rho = 0.9
    free = np.round(rng.uniform(-3, 3, (nf, 2)) / 0.45) * 0.45 if seed % 2 else rng.uniform(-3, 3, (nf, 2))
    mids = (
        np.round(rng.uniform(-3, 3, (nm, 2)) / 0.45) * 0.45 if seed % 3 == 0 else rng.uniform(-3, 3, (nm, 2))
    )
    a_of, k_of = _free_within(free[:, 0], free[:, 1], mids[:, 0], mids[:, 1], rho)
    got = set(zip(a_of.tolist(), k_of.tolist(), strict=True))
    want = {
        (a, k)
        for a in range(nm)
        for k in range(nf)
        if (free[k, 0] - mids[a, 0]) ** 2 + (free[k, 1] - mids[a, 1]) ** 2 < rho * rho
    }
    assert got == want and len(got) == a_of.size


def test_the_triads_open_a_near_pair_before_it_is_in_danger() -> None:
    """A pair between D and R is separated by a triad, and its robots keep the full abstract term."""
    q = np.array([[0.0, 0.0], [0.47, 0.0], [1.1, 0.3], [-2.0, 2.0]])  # 0-1 near (D < 0.47 < R), 2 the third
    res = avoidance_from_pairs(q, near_pairs(q, CFG), CFG)
    assert CFG.danger < 0.47 < CFG.reach
    assert not res.danger.any()
    assert res.triads.shape[0] == 1 and set(res.triads[0]) == {0, 1, 2}
    u = res.u_hat
    assert (u[0] - u[1]) @ (q[0] - q[1]) > 0
    assert rel_null_residual(q, u) <= 1e-9
    paper = AvoidanceConfig(lookahead=0.0)  # the paper's rule acts only from D on
    assert not np.any(avoidance_from_pairs(q, near_pairs(q, paper), paper).u_hat)


@settings(max_examples=60, deadline=None)
@given(seed=seeds, n=st.integers(2, 70), spacing=st.sampled_from([0.3, 0.45, 0.6, 1.0]))
def test_near_pairs_are_the_k_d_tree_s_pairs_below_and_above_the_small_team_size(
    seed: int, n: int, spacing: float
) -> None:
    """Up to SMALL_TEAM robots every pair is tested, above it a k-d tree finds the candidates: either way
    the same set of pairs closer than R (each once, i < j)."""
    q = packed(np.random.default_rng(seed), n, spacing, 0.1)
    got = near_pairs(q, CFG)
    assert np.all(got[:, 0] < got[:, 1])
    d2 = ((q[:, None, :] - q[None, :, :]) ** 2).sum(axis=2)
    i, j = np.nonzero(np.triu(d2 < CFG.reach**2, 1))
    want = {(int(a), int(b)) for a, b in zip(i, j, strict=True)}
    assert {(int(a), int(b)) for a, b in got} == want
    assert len(got) == len(want)


def test_a_robot_s_own_view_gives_its_avoidance_and_its_danger() -> None:
    """SensedNeighbours (what robot_step reads) gives, by the one compiled call on the robot's own view,
    the team rule's u^ for the robot first in that view, to the bit (the rule through avoidance_from_pairs
    on the view's near pairs, compiled and in numpy), and in_danger's flag. Neighbours beyond the sensing
    radius are ignored."""
    from skyherd.ground.avoidance import SensedNeighbours

    acted = 0
    for seed in range(400):
        rng = np.random.default_rng(seed)
        k = int(rng.integers(0, 41))  # views of 1 to 41 robots: both sides of SMALL_TEAM
        q = rng.normal(size=2)
        nb = q + rng.uniform(-1.2, 1.2, size=(k, 2)) * rng.choice([0.5, 1.0, 3.0])
        u_hat, danger = SensedNeighbours(q, nb).avoidance(CFG)
        seen = nb[((nb - q) ** 2).sum(axis=1) <= CFG.radius**2]
        view = np.vstack([q, seen])
        for jit in (True, False):
            want = avoidance_from_pairs(view, near_pairs(view, CFG), CFG, exact=True, jit=jit).u_hat[0]
            np.testing.assert_array_equal(u_hat, want)
        np.testing.assert_array_equal(robot_avoidance(q, nb, CFG), u_hat)
        assert bool(danger) == in_danger(q, nb, CFG)
        acted += bool(np.any(u_hat != 0))
    assert acted >= 20  # the triads act on enough of the views for the comparison to mean something
