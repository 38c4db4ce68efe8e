"""Actuation disturbances (``skyherd.world.disturbed``): each one against its closed form, the identity when
all are off, block-by-block stepping and the validation of the configuration."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.typing import ArrayLike, NDArray
from pydantic import TypeAdapter, ValidationError

from skyherd.errors import ScenarioError
from skyherd.model.diffdrive import SCARAB
from skyherd.model.observation import Observation
from skyherd.world.base import World
from skyherd.world.disturbed import Actuation, DisturbedWorld
from skyherd.world.kinematic import KinematicWorld

Array = NDArray[np.float64]
B = SCARAB.wheel_base


def random_poses(rng: np.random.Generator, n: int) -> Array:
    return np.column_stack([rng.uniform(-3, 3, size=(n, 2)), rng.uniform(-np.pi, np.pi, size=n)])


def axle_travel(before: Array, after: Array) -> Array:
    """Straight-line distance each axle centre moved between two ``poses()``."""
    return np.hypot(*(after[:, :2] - before[:, :2]).T)


def turned(before: Array, after: Array) -> Array:
    """Heading change of each robot, in (-pi, pi]."""
    return np.angle(np.exp(1j * (after[:, 2] - before[:, 2])))


class Recording:
    """A World around a KinematicWorld that keeps the wheel speeds each step hands it."""

    def __init__(self, inner: KinematicWorld) -> None:
        self.inner = inner
        self.robot = inner.robot
        self.calls: list[tuple[Array, Array, float, slice]] = []

    @property
    def n(self) -> int:
        return self.inner.n

    @property
    def q(self) -> Array:
        return self.inner.q

    @property
    def heading(self) -> Array:
        return self.inner.heading

    def poses(self) -> Array:
        return self.inner.poses()

    def step(self, left: Array, right: Array, dt: float, rows: slice = slice(None)) -> None:
        self.calls.append((np.array(left, dtype=float), np.array(right, dtype=float), dt, rows))
        self.inner.step(left, right, dt, rows)

    def set_aerial(self, position: ArrayLike) -> None:
        self.inner.set_aerial(position)

    def contact_stats(self) -> tuple[int, int] | None:
        return self.inner.contact_stats()

    def observe(self, t: float, aerial: ArrayLike, yaw: float = 0.0) -> Observation:
        return self.inner.observe(t, aerial, yaw)

    def speeds(self) -> tuple[Array, Array]:
        """The whole team's wheel speeds of every step (steps, N), the blocks of a step put together."""
        left: list[Array] = []
        right: list[Array] = []
        for l_, r_, _, rows in self.calls:
            start = rows.start or 0
            if start == 0:
                left.append(np.empty(self.n))
                right.append(np.empty(self.n))
            left[-1][rows], right[-1][rows] = l_, r_
        return np.array(left), np.array(right)


class FixedDraws:
    """Stands in for the generator: hands out the given arrays, in order, to ``uniform``."""

    def __init__(self, *draws: Array) -> None:
        self.draws = list(draws)

    def uniform(self, low: float, high: float, size: Any) -> Array:
        out = np.asarray(self.draws.pop(0), dtype=float)
        assert out.shape == np.empty(size).shape and np.all((low <= out) & (out <= high))
        return out


def disturbed(pose: Array, actuation: Actuation, seed: int = 0) -> DisturbedWorld:
    return DisturbedWorld(KinematicWorld(pose, SCARAB), actuation, np.random.default_rng(seed))


def run_blocked(world: World, left: Array, right: Array, dt: float, block: int) -> None:
    """Every step of ``left``/``right`` (steps, N) block by block, as the simulator does."""
    n = world.n
    for k in range(left.shape[0]):
        for start in range(0, n, block):
            rows = slice(start, min(start + block, n))
            world.step(left[k, rows], right[k, rows], dt, rows)


def test_world_protocol() -> None:
    world = disturbed(np.zeros((3, 3)), Actuation(slip=0.1))
    assert isinstance(world, World)
    assert world.n == 3 and world.robot is SCARAB
    assert world.contact_stats() is None
    obs = world.observe(0.5, [0.0, 0.0, 3.0], yaw=0.2)
    assert obs.t == 0.5 and obs.aerial_yaw == 0.2 and np.array_equal(obs.q, world.q)
    world.set_aerial([1.0, 2.0, 3.0])
    assert np.array_equal(world.poses(), world.inner.poses())


@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 40),
    steps=st.integers(1, 30),
    block=st.integers(1, 16),
    dt=st.floats(1e-3, 0.2),
)
def test_all_zero_is_bit_identical(seed: int, n: int, steps: int, block: int, dt: float) -> None:
    rng = np.random.default_rng(seed)
    pose = random_poses(rng, n)
    left, right = rng.uniform(-0.5, 0.5, size=(2, steps, n))
    bare = KinematicWorld(pose, SCARAB)
    wrapped = DisturbedWorld(KinematicWorld(pose, SCARAB), Actuation(), np.random.default_rng(seed))
    assert not Actuation().active
    run_blocked(bare, left, right, dt, block)
    run_blocked(wrapped, left, right, dt, block)
    assert np.array_equal(bare.q, wrapped.q)
    assert np.array_equal(bare.heading, wrapped.heading)
    assert np.array_equal(bare.poses(), wrapped.poses())


@given(slip=st.floats(0.0, 0.99), speed=st.floats(-0.5, 0.5).filter(lambda v: abs(v) > 1e-3))
def test_slip_scales_a_straight_run(slip: float, speed: float) -> None:
    rng = np.random.default_rng(1)
    pose = random_poses(rng, 5)
    bare = KinematicWorld(pose, SCARAB)
    world = disturbed(pose, Actuation(slip=slip))
    cmd = np.full((100, 5), speed)
    for w in (bare, world):
        run_blocked(w, cmd, cmd, 0.02, 2)
    start = KinematicWorld(pose, SCARAB).poses()
    travel = axle_travel(start, world.poses())
    np.testing.assert_allclose(travel, (1.0 - slip) * axle_travel(start, bare.poses()), rtol=0, atol=1e-12)
    np.testing.assert_allclose(turned(start, world.poses()), 0.0, atol=1e-12)


def test_radius_factors_are_drawn_per_wheel_within_bounds() -> None:
    x = 0.1
    world = disturbed(np.zeros((50, 3)), Actuation(wheel_radius_error=x), seed=7)
    f = world.radius_factors
    assert f.shape == (50, 2)
    assert np.all(np.abs(f - 1.0) <= x) and np.all(f != 1.0)
    assert np.unique(f).size == f.size  # every wheel of every robot its own
    assert np.max(f) - np.min(f) > x  # they spread over the interval
    # the documented draw order: (N, 2) radius errors, then N base errors, from the same generator
    rng = np.random.default_rng(7)
    np.testing.assert_array_equal(f, 1.0 + rng.uniform(-x, x, size=(50, 2)))
    np.testing.assert_array_equal(world.base_factors, 1.0 + rng.uniform(-0.0, 0.0, size=50))
    # seeded: the same seed draws the same wheels, another seed others
    again = disturbed(np.zeros((50, 3)), Actuation(wheel_radius_error=x), seed=7)
    other = disturbed(np.zeros((50, 3)), Actuation(wheel_radius_error=x), seed=8)
    assert np.array_equal(again.radius_factors, f) and not np.array_equal(other.radius_factors, f)


@given(e=st.floats(-0.49, 0.49), speed=st.floats(0.01, 0.5))
def test_equal_radius_factors_scale_a_straight_run(e: float, speed: float) -> None:
    n = 4
    pose = random_poses(np.random.default_rng(2), n)
    bare = KinematicWorld(pose, SCARAB)
    world = DisturbedWorld(
        KinematicWorld(pose, SCARAB),
        Actuation(wheel_radius_error=0.499),
        FixedDraws(np.full((n, 2), e), np.zeros(n)),  # type: ignore[arg-type]
    )
    np.testing.assert_array_equal(world.radius_factors, 1.0 + e)
    cmd = np.full((80, n), speed)
    for w in (bare, world):
        run_blocked(w, cmd, cmd, 0.025, 3)
    start = KinematicWorld(pose, SCARAB).poses()
    travel = axle_travel(start, world.poses())
    np.testing.assert_allclose(travel, (1.0 + e) * axle_travel(start, bare.poses()), rtol=0, atol=1e-12)


def test_drawn_radius_factors_scale_each_wheel() -> None:
    """Equal commands v on both wheels with drawn factors f_l, f_r: the axle runs an arc at v (f_l + f_r)
    / 2 turning at v (f_r - f_l) / b, exactly (the kinematic world integrates arcs)."""
    n, v, dt, steps = 30, 0.3, 0.02, 150
    pose = random_poses(np.random.default_rng(3), n)
    world = disturbed(pose, Actuation(wheel_radius_error=0.2), seed=11)
    f = world.radius_factors
    start = world.poses()
    cmd = np.full((steps, n), v)
    run_blocked(world, cmd, cmd, dt, 8)
    t = steps * dt
    speed, omega = v * f.mean(axis=1), v * (f[:, 1] - f[:, 0]) / B
    np.testing.assert_allclose(turned(start, world.poses()), omega * t, rtol=0, atol=1e-12)
    chord = 2 * speed / omega * np.sin(0.5 * omega * t)
    np.testing.assert_allclose(axle_travel(start, world.poses()), chord, rtol=0, atol=1e-12)
    # and the inner world was handed exactly the commands times the factors
    rec = Recording(KinematicWorld(pose, SCARAB))
    inner = DisturbedWorld(rec, Actuation(wheel_radius_error=0.2), np.random.default_rng(11))
    run_blocked(inner, cmd[:2], cmd[:2], dt, 8)
    left, right = rec.speeds()
    np.testing.assert_array_equal(left, v * f[:, 0] + 0 * left)
    np.testing.assert_array_equal(right, v * f[:, 1] + 0 * right)


@given(
    tau=st.floats(0.01, 2.0),
    dt=st.floats(1e-3, 0.1),
    steps=st.integers(1, 200),
    speed=st.floats(-0.5, 0.5).filter(lambda v: abs(v) > 1e-3),
)
def test_motor_lag_follows_the_first_order_response(tau: float, dt: float, steps: int, speed: float) -> None:
    n = 3
    pose = random_poses(np.random.default_rng(4), n)
    rec = Recording(KinematicWorld(pose, SCARAB))
    world = DisturbedWorld(rec, Actuation(motor_lag=tau), np.random.default_rng(0))
    bare = KinematicWorld(pose, SCARAB)
    cmd = np.full((steps, n), speed)
    seen = 0.0  # distance the inner world was told to run, from the speeds it was handed
    for k in range(1, steps + 1):
        world.step(cmd[k - 1], cmd[k - 1], dt)
        bare.step(cmd[k - 1], cmd[k - 1], dt)
        t = k * dt
        # every wheel's speed reaches 1 - exp(-t / tau) of the command after t
        np.testing.assert_allclose(world.motor_speeds, speed * -math.expm1(-t / tau), rtol=0, atol=1e-12)
        # over each step the inner world holds the step's mean: the exact integral of the response
        left, right, held, _ = rec.calls[-1]
        assert held == dt and np.array_equal(left, right)
        seen += float(left[0]) * dt
        exact = speed * (t + tau * math.expm1(-t / tau))
        assert seen == pytest.approx(exact, rel=0, abs=1e-12)
    # the straight run falls short of the lag-free one by exactly w tau (1 - exp(-T / tau))
    t_end = steps * dt
    start = KinematicWorld(pose, SCARAB).poses()
    deficit = axle_travel(start, bare.poses()) - axle_travel(start, world.poses())
    np.testing.assert_allclose(deficit, abs(speed) * tau * -math.expm1(-t_end / tau), rtol=0, atol=1e-12)


def test_motor_lag_is_held_per_wheel_across_command_changes() -> None:
    """Piecewise-constant commands, a different one per wheel: the state is the exact first-order response
    of each wheel to its own command history."""
    tau, dt, n, steps = 0.3, 0.05, 6, 60
    rng = np.random.default_rng(5)
    world = disturbed(random_poses(rng, n), Actuation(motor_lag=tau))
    left, right = rng.uniform(-0.5, 0.5, size=(2, steps, n))
    expected = np.zeros((n, 2))
    a = math.exp(-dt / tau)
    for k in range(steps):
        world.step(left[k], right[k], dt)
        expected = (
            np.column_stack([left[k], right[k]]) + (expected - np.column_stack([left[k], right[k]])) * a
        )
        np.testing.assert_allclose(world.motor_speeds, expected, rtol=0, atol=1e-12)


@given(x=st.floats(0.01, 0.49), seed=st.integers(0, 2**32 - 1), w=st.floats(0.01, 0.5))
def test_wheel_base_error_scales_the_turn_rate(x: float, seed: int, w: float) -> None:
    n, dt, steps = 12, 0.01, 30  # at most 2.8 rad: the turn is read in (-pi, pi]
    pose = random_poses(np.random.default_rng(seed), n)
    world = disturbed(pose, Actuation(wheel_base_error=x), seed=seed)
    base = world.base_factors
    assert np.all(np.abs(base - 1.0) <= x) and np.unique(base).size == n
    np.testing.assert_array_equal(world.radius_factors, 1.0)
    start = world.poses()
    left = np.full((steps, n), -w)
    run_blocked(world, left, -left, dt, 5)
    model_rate = 2 * w / B
    rate = turned(start, world.poses()) / (steps * dt)
    np.testing.assert_allclose(rate, model_rate / base, rtol=1e-12, atol=0)  # b / b_true times the model's
    np.testing.assert_allclose(world.poses()[:, :2], start[:, :2], rtol=0, atol=1e-12)  # turns on the spot
    # a straight run keeps its speed: the mean of the wheels is untouched
    straight = disturbed(pose, Actuation(wheel_base_error=x), seed=seed)
    bare = KinematicWorld(pose, SCARAB)
    for wd in (straight, bare):
        run_blocked(wd, -left, -left, dt, 5)
    np.testing.assert_array_equal(straight.poses(), bare.poses())


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 50), block=st.integers(1, 17))
def test_blocks_match_one_call_for_the_team(seed: int, n: int, block: int) -> None:
    actuation = Actuation(motor_lag=0.2, wheel_radius_error=0.1, wheel_base_error=0.15, slip=0.05)
    rng = np.random.default_rng(seed)
    pose = random_poses(rng, n)
    left, right = rng.uniform(-0.5, 0.5, size=(2, 25, n))
    whole_rec, blocked_rec = Recording(KinematicWorld(pose, SCARAB)), Recording(KinematicWorld(pose, SCARAB))
    whole = DisturbedWorld(whole_rec, actuation, np.random.default_rng(seed))
    blocked = DisturbedWorld(blocked_rec, actuation, np.random.default_rng(seed))
    run_blocked(whole, left, right, 0.04, n)
    run_blocked(blocked, left, right, 0.04, block)
    # the same wheel speeds, bit for bit, handed to the inner world
    for a, b in zip(whole_rec.speeds(), blocked_rec.speeds(), strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(whole.motor_speeds, blocked.motor_speeds)
    # and the same states (the kinematic world's turn series depends on its block's largest turn: 1e-16)
    np.testing.assert_allclose(blocked.q, whole.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(blocked.heading, whole.heading, rtol=0, atol=1e-12)


def test_all_disturbances_compose() -> None:
    """All four at once: the inner world is handed lag mean, times radius, times (1 - slip), then the base
    mix, exactly as the module docstring writes them."""
    a = Actuation(motor_lag=0.25, wheel_radius_error=0.2, wheel_base_error=0.3, slip=0.1)
    n, dt = 7, 0.03
    rng = np.random.default_rng(9)
    pose = random_poses(rng, n)
    rec = Recording(KinematicWorld(pose, SCARAB))
    world = DisturbedWorld(rec, a, np.random.default_rng(9))
    f, base = world.radius_factors, world.base_factors
    m = np.zeros((n, 2))
    for _ in range(10):
        cmd = rng.uniform(-0.5, 0.5, size=(n, 2))
        world.step(cmd[:, 0], cmd[:, 1], dt)
        x = dt / a.motor_lag
        mean = cmd + (m - cmd) * (-math.expm1(-x) / x)
        m = cmd + (m - cmd) * math.exp(-x)
        ground = mean * f * (1 - a.slip)
        v, diff = ground.mean(axis=1), (ground[:, 1] - ground[:, 0]) / base
        left, right, _, _ = rec.calls[-1]
        np.testing.assert_allclose(left, v - 0.5 * diff, rtol=0, atol=1e-15)
        np.testing.assert_allclose(right, v + 0.5 * diff, rtol=0, atol=1e-15)
        np.testing.assert_allclose(world.motor_speeds, m, rtol=0, atol=1e-15)


def test_active() -> None:
    assert not Actuation().active
    assert not Actuation(0.0, 0.0, 0.0, 0.0).active
    for name in ("motor_lag", "wheel_radius_error", "wheel_base_error", "slip"):
        assert Actuation(**{name: 0.1}).active


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("slip", 1.0),
        ("slip", 1.2),
        ("slip", float("nan")),
        ("slip", -0.1),
        ("motor_lag", -1.0),
        ("motor_lag", float("inf")),
        ("wheel_radius_error", 0.7),
        ("wheel_radius_error", 0.5),
        ("wheel_base_error", -0.01),
        ("wheel_base_error", float("nan")),
    ],
)
def test_bad_values_name_their_field(field: str, value: float) -> None:
    with pytest.raises(ScenarioError, match=rf"^disturbances\.{field} must be") as err:
        Actuation(**{field: value})
    assert repr(value) in str(err.value)
    with pytest.raises(ValidationError, match=field):
        TypeAdapter(Actuation).validate_python({field: value})


def test_slip_message() -> None:
    with pytest.raises(ScenarioError, match=r"disturbances\.slip must be in \[0, 1\), got 1\.2"):
        Actuation(slip=1.2)


def test_pydantic_validates_and_forbids_unknown_fields() -> None:
    adapter = TypeAdapter(Actuation)
    assert adapter.validate_python({"slip": 0.2, "motor_lag": 0.1}) == Actuation(motor_lag=0.1, slip=0.2)
    with pytest.raises(ValidationError, match="wheel_radius"):
        adapter.validate_python({"wheel_radius": 0.1})
