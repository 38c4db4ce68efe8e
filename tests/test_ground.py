"""The ground robot: Eq. 3 and its inverse, the motor limits, and the kinematic world's integration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from skyherd.abstraction import velocity_field
from skyherd.errors import ConfigurationError, ScenarioError
from skyherd.ground import (
    DiffDrive,
    GroundConfig,
    GroundRobot,
    apply_motor_limits,
    reference_point,
    reference_to_unicycle,
    robot_step,
    unicycle_to_reference,
    unicycle_to_wheels,
    wheels_to_unicycle,
)
from skyherd.transport.broadcast import Broadcast
from skyherd.world.kinematic import _SERIES, SERIES_MAX, KinematicWorld, half_turn

seeds = st.integers(min_value=0, max_value=2**32 - 1)


@given(seed=seeds, offset=st.floats(0.01, 0.5))
def test_eq3_inverse_round_trip(seed: int, offset: float) -> None:
    rng = np.random.default_rng(seed)
    th = rng.uniform(-np.pi, np.pi, 50)
    heading = np.column_stack([np.cos(th), np.sin(th)])
    u = rng.normal(size=(50, 2))
    v, omega = reference_to_unicycle(u, heading, offset)
    np.testing.assert_allclose(unicycle_to_reference(v, omega, heading, offset), u, atol=1e-12)
    v2, w2 = wheels_to_unicycle(*unicycle_to_wheels(v, omega, 0.21), 0.21)
    np.testing.assert_allclose(v2, v, atol=1e-12)
    np.testing.assert_allclose(w2, omega, atol=1e-12)


def test_eq3_matches_the_offset_point_derivative() -> None:
    """Differentiate P = p + L (cos th, sin th) numerically along (v, omega)."""
    L, th, v, w, h = 0.07, 0.4, 0.3, -0.8, 1e-6

    def point(t: float) -> np.ndarray:
        ang = th + w * t
        return np.array([v * t * np.cos(th), v * t * np.sin(th)]) + L * np.array([np.cos(ang), np.sin(ang)])

    num = (point(h) - point(-h)) / (2 * h)
    np.testing.assert_allclose(
        unicycle_to_reference(v, w, np.array([np.cos(th), np.sin(th)]), L), num, atol=1e-8
    )


def test_saturation_keeps_curvature_and_limit(rng: np.random.Generator) -> None:
    robot = DiffDrive(wheel_speed_max=0.5)
    left, right = rng.normal(size=200), rng.normal(size=200)
    l2, r2 = apply_motor_limits(left, right, robot)
    assert np.all(np.maximum(np.abs(l2), np.abs(r2)) <= 0.5 + 1e-12)
    # same ratio of wheel speeds = same curvature
    np.testing.assert_allclose(l2 * right, r2 * left, atol=1e-12)
    inside = np.maximum(np.abs(left), np.abs(right)) <= 0.5
    np.testing.assert_array_equal(l2[inside], left[inside])


def test_stepper_minimum_speed() -> None:
    robot = DiffDrive(v_min=0.03)
    w = np.array([0.0, 0.01, -0.014, 0.015, -0.02, 0.029, 0.03, -0.2])
    held, _ = apply_motor_limits(w, w, robot)
    np.testing.assert_allclose(held, [0, 0, 0, 0.03, -0.03, 0.03, 0.03, -0.2])


def test_ideal_motors_change_nothing_within_limits(rng: np.random.Generator) -> None:
    w = rng.uniform(-0.4, 0.4, 100)
    held, _ = apply_motor_limits(w, w[::-1], DiffDrive(v_min=0.0))
    np.testing.assert_array_equal(held, w)


@pytest.mark.parametrize("field, value", [("offset", 0.0), ("radius", -1.0), ("v_min", 0.6), ("v_min", -0.1)])
def test_bad_robot_parameters(field: str, value: float) -> None:
    with pytest.raises(ScenarioError, match=f"robot.{field}"):
        DiffDrive(**{field: value})


def test_half_turn_series_matches_trig() -> None:
    """cos, sin and sinc of the half turn, by the series below SERIES_MAX and by trig from there, within
    2e-16 of numpy's, on both sides of SERIES_MAX."""
    xs = [0.0, 1e-300, 1e-9, -1e-9, SERIES_MAX, -SERIES_MAX, np.nextafter(SERIES_MAX, 0), 0.5, 2.0, -3.0]
    xs += list(np.linspace(-0.3, 0.3, 601)) + list(10.0 ** np.arange(-12, 0))
    for x in xs:
        cos, sin, sinc = half_turn(float(x), _SERIES)
        assert abs(cos - np.cos(x)) <= 2e-16 and abs(sin - np.sin(x)) <= 2e-16, x
        assert abs(sinc - np.sinc(x / np.pi)) <= 2e-16, x


def test_world_integrates_arcs_exactly() -> None:
    """Constant wheel speeds: the axle traces a circle of radius v / omega, whatever the step."""
    robot = DiffDrive()
    world = KinematicWorld(np.array([[0.0, 0.0, 0.0]]), robot)
    left, right = np.array([0.2]), np.array([0.3])
    v, w = wheels_to_unicycle(left, right, robot.wheel_base)
    radius = float(v[0] / w[0])
    for _ in range(500):
        world.step(left, right, 0.05)
    t = 500 * 0.05
    pose = world.poses()[0]
    expected = np.array([radius * np.sin(w[0] * t), radius * (1 - np.cos(w[0] * t))])
    np.testing.assert_allclose(pose[:2], expected, atol=1e-10)
    assert np.isclose(np.angle(np.exp(1j * (pose[2] - w[0] * t))), 0, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(world.heading, axis=1), 1.0, atol=1e-12)


def test_world_steps_each_robot_on_its_own(rng: np.random.Generator) -> None:
    """Stepping the team in blocks of rows, or one robot alone, gives every robot the state of stepping the
    whole team at once (no robot's update reads another's); wheel speeds of the wrong size are refused."""
    robot = DiffDrive()
    n = 37
    pose = np.column_stack([rng.normal(size=(n, 2)), rng.uniform(-np.pi, np.pi, n)])
    left, right = rng.normal(size=n) * 0.2, rng.normal(size=n) * 0.2
    left[:5] = [0.0, 0.3, -0.3, 0.4, 0.0]
    right[:5] = [0.0, 0.3, 0.3, -0.4, 1e-12]  # standing, straight, turning on the spot both ways, a hair
    whole, blocks = KinematicWorld(pose, robot), KinematicWorld(pose, robot)
    for _ in range(20):
        whole.step(left, right, 0.02)
        for rows in (slice(0, 10), slice(10, 11), slice(11, n)):
            blocks.step(left[rows], right[rows], 0.02, rows)
    np.testing.assert_array_equal(blocks.q, whole.q)
    np.testing.assert_array_equal(blocks.heading, whole.heading)
    alone = KinematicWorld(pose[3:4], robot)
    for _ in range(20):
        alone.step(left[3:4], right[3:4], 0.02)
    np.testing.assert_array_equal(alone.q[0], whole.q[3])
    with pytest.raises(ConfigurationError, match="wheel speeds"):
        whole.step(left[:3], right[:3], 0.02, slice(0, 4))


def test_robot_step_is_the_same_alone_or_stacked(rng: np.random.Generator) -> None:
    robot = DiffDrive(v_min=0.03)
    msg = Broadcast(stamp=0.0, a=np.array([0.1, 0.2, 0.3, 1.2, 0.7]), a_dot=rng.normal(size=5) * 0.2)
    th = rng.uniform(-np.pi, np.pi, 30)
    heading = np.column_stack([np.cos(th), np.sin(th)])
    q = rng.normal(size=(30, 2))
    team = robot_step(q, heading, msg, GroundConfig(robot))
    for i in range(30):
        one = robot_step(q[i], heading[i], msg, GroundConfig(robot))
        np.testing.assert_allclose([one.left, one.right], [team.left[i], team.right[i]], atol=1e-15)
    np.testing.assert_allclose(team.u_tilde, velocity_field(q, msg.a, msg.a_dot), atol=1e-12)


def test_ground_robot_api_poses_in_wheels_out() -> None:
    msg = Broadcast(stamp=0.0, a=np.array([0.0, 0.0, 0.0, 1.0, 1.0]), a_dot=np.array([0.1, 0, 0, 0, 0]))
    robot = GroundRobot()
    left, right = robot.step((0.0, 0.0, 0.0), msg)  # facing +x, asked to move +x at 0.1 m/s
    assert left == pytest.approx(0.1) and right == pytest.approx(0.1)
    left, right = robot.step((0.0, 0.0, np.pi / 2), msg)  # facing +y: must turn right (clockwise)
    assert left > right
    q = reference_point(np.zeros(2), np.array([1.0, 0.0]), robot.robot.offset)
    assert q[0] == pytest.approx(robot.robot.offset)
