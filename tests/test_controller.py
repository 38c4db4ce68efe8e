"""The aerial robot's abstract controller (Eq. 20), its covariance form, and the speed bound."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_team
from hypothesis import given
from hypothesis import strategies as st

from skyherd.abstraction import abstract_state, to_covariance, velocity_field
from skyherd.abstraction.ellipse import abstract_error
from skyherd.abstraction.field import field_matrix, sigma_dot
from skyherd.aerial.controller import AbstractController, ControllerConfig, fastest_robot_speed
from skyherd.errors import ShapeCommandError
from skyherd.transport.broadcast import SIZE, Broadcast, MessageError

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def test_eq20_without_limit_is_feedforward_plus_proportional() -> None:
    ctl = AbstractController(
        ControllerConfig(k_mu=1.5, k_theta=0.7, k_s=2.0, form="abstract", speed_limit=None)
    )
    a = np.array([0.0, 0.0, 0.1, 2.0, 1.0])
    a_des = np.array([1.0, -1.0, 0.3, 1.5, 0.8])
    ff = np.array([0.1, 0.0, 0.05, 0.0, 0.01])
    _, a_dot = ctl.command(a, a_des, ff)
    np.testing.assert_allclose(a_dot, ff + np.array([1.5, 1.5, 0.7, 2.0, 2.0]) * (a_des - a))


def test_targets_with_s1_below_s2_are_commanded_as_the_same_ellipse() -> None:
    ctl = AbstractController(ControllerConfig(form="abstract", speed_limit=None))
    a = np.array([0.0, 0.0, 0.5, 1.0, 0.5])
    a_des = np.array([0.0, 0.0, -0.5 + np.pi / 2, 0.5, 1.0])  # == (-0.5 + pi/2 - pi/2, 1, 0.5) ... swapped
    _, a_dot = ctl.command(a, a_des, np.zeros(5))
    err = abstract_error(a, a_des)
    assert abs(err[2]) <= np.pi / 4
    np.testing.assert_allclose(a_dot, -ctl.config.gains * err)


@given(seed=seeds)
def test_covariance_form_reproduces_commanded_sigma_dot(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = abstract_state(random_team(rng, 10))
    a_des = np.array([*rng.normal(size=2), rng.uniform(-3, 3), *rng.uniform(0.2, 3, size=2)])
    ff = rng.normal(size=5) * 0.1
    cfg = ControllerConfig(form="covariance", k_mu=1.0, k_s=0.8, speed_limit=None)
    a_b, a_dot = AbstractController(cfg).command(a, a_des, ff)
    expected = sigma_dot(a_des, ff) + 0.8 * (to_covariance(a_des)[1] - to_covariance(a)[1])
    np.testing.assert_allclose(sigma_dot(a_b, a_dot), expected, atol=1e-9)
    np.testing.assert_allclose(a_dot[:2], ff[:2] + (a_des[:2] - a[:2]), atol=1e-12)


def test_covariance_form_on_an_exact_circle_is_finite() -> None:
    a = np.array([0.0, 0.0, 0.0, 1.0, 1.0])
    a_des = np.array([0.0, 0.0, np.pi / 4, 2.0, 0.5])
    a_b, a_dot = AbstractController(ControllerConfig(form="covariance", speed_limit=None)).command(
        a, a_des, np.zeros(5)
    )
    assert np.all(np.isfinite(a_dot))
    expected = 2.0 * (to_covariance(a_des)[1] - np.eye(2))
    np.testing.assert_allclose(sigma_dot(a_b, a_dot), expected, atol=1e-12)


@given(seed=seeds, n=st.integers(3, 300))
def test_speed_bound_holds_for_robots_inside_the_extent(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_team(rng, n)
    a = abstract_state(q)
    a_dot = rng.normal(size=5)
    c, s = np.cos(a[2]), np.sin(a[2])
    body = (q - a[:2]) @ np.array([[c, -s], [s, c]])
    k = 2.5
    inside = (body[:, 0] ** 2 / a[3] + body[:, 1] ** 2 / a[4]) <= k**2
    speeds = np.linalg.norm(velocity_field(q, a, a_dot), axis=1)
    assert speeds[inside].max(initial=0.0) <= fastest_robot_speed(a, a_dot, k) + 1e-12


def test_speed_limit_scales_the_whole_command() -> None:
    cfg = ControllerConfig(speed_limit=0.2)
    a = np.array([0.0, 0.0, 0.0, 1.0, 0.5])
    a_des = np.array([5.0, 5.0, 1.0, 3.0, 0.2])
    _, limited = AbstractController(cfg).command(a, a_des, np.zeros(5))
    _, free = AbstractController(ControllerConfig(speed_limit=None)).command(a, a_des, np.zeros(5))
    assert fastest_robot_speed(a, limited, cfg.extent_sigmas) == pytest.approx(0.2)
    ratio = limited / free
    np.testing.assert_allclose(ratio, ratio[0])


def test_speed_bound_and_covariance_command_are_their_formulas(rng: np.random.Generator) -> None:
    """The speed bound is |mu_dot| + ||A R diag(k sqrt s)||_2 (numpy's spectral norm), and the covariance
    form's a_dot is Sigma_dot written in the frame of a (R^T Sigma_dot R), both to a few ulps of the
    formulas written with numpy's matrix products (the controller's float algebra rounds differently)."""
    ctl = AbstractController(ControllerConfig(speed_limit=None))
    for _ in range(500):
        a = np.array([*rng.normal(size=2), rng.uniform(-7, 7), *(10 ** rng.uniform(-2, 1, 2))])
        a_dot = rng.normal(size=5)
        mu_dot, mat = field_matrix(a, a_dot)
        c, s = np.cos(a[2]), np.sin(a[2])
        rot = np.array([[c, -s], [s, c]])
        want = float(np.hypot(*mu_dot) + np.linalg.norm(mat @ rot * (2.5 * np.sqrt(a[3:])), 2))
        assert fastest_robot_speed(a, a_dot, 2.5) == pytest.approx(want, rel=1e-14)
        a_des = a + rng.normal(size=5) * [1, 1, 1, 0, 0]
        sig_dot = sigma_dot(a_des, a_dot) + 2.0 * (to_covariance(a_des)[1] - to_covariance(a)[1])
        body = rot.T @ sig_dot @ rot
        mu_want = a_dot[:2] + 2.0 * (a_des[:2] - a[:2])
        want_dot = np.array([*mu_want, body[0, 1] / (a[3] - a[4]), body[0, 0], body[1, 1]])
        a_b, got = ctl.command(a, a_des, a_dot)
        np.testing.assert_array_equal(a_b, a)
        np.testing.assert_array_equal(got[:2], want_dot[:2])
        scale = float(np.abs(sig_dot).max())
        np.testing.assert_allclose(got[3:], want_dot[3:], rtol=0, atol=16 * np.spacing(scale))
        np.testing.assert_allclose(
            got[2], want_dot[2], rtol=0, atol=16 * np.spacing(scale) / abs(a[3] - a[4])
        )


def test_spectral_norm_closed_form_is_the_largest_singular_value() -> None:
    """The 2 x 2 closed form against numpy's SVD on random, rank-one, diagonal and tiny / huge matrices."""
    from skyherd.aerial.controller import spectral_norm_2x2

    rng = np.random.default_rng(11)
    cases = [rng.normal(size=(2, 2)) * 10 ** rng.uniform(-8, 8) for _ in range(2000)]
    cases += [np.outer(rng.normal(size=2), rng.normal(size=2)) for _ in range(200)]
    cases += [np.diag(rng.normal(size=2)) for _ in range(200)] + [np.zeros((2, 2))]
    for m in cases:
        want = float(np.linalg.svd(m, compute_uv=False).max())
        assert spectral_norm_2x2(*m.ravel().tolist()) == pytest.approx(want, rel=4e-16 * 8, abs=0)


def test_speed_bound_of_a_non_finite_command_fails_as_numpy_does() -> None:
    """A NaN in the command goes through np.linalg.svd, which refuses it (as np.linalg.norm did)."""
    with pytest.raises(np.linalg.LinAlgError):
        fastest_robot_speed(np.array([0.0, 0.0, 0.0, 1.0, 0.5]), np.full(5, np.nan), 2.5)


@pytest.mark.parametrize("s1, s2", [(0.0, 1.0), (1.0, -0.5), (-1.0, -1.0)])
def test_impossible_shape_commands_are_rejected(s1: float, s2: float) -> None:
    with pytest.raises(ShapeCommandError, match="positive"):
        AbstractController().command(np.array([0, 0, 0, 1.0, 0.5]), np.array([0, 0, 0, s1, s2]), np.zeros(5))


def test_broadcast_round_trip_and_constant_size(rng: np.random.Generator) -> None:
    msg = Broadcast(stamp=12.5, a=rng.normal(size=5), a_dot=rng.normal(size=5), seq=77)
    data = msg.to_bytes()
    assert len(data) == SIZE == 104
    back = Broadcast.from_bytes(data)
    assert back.seq == 77 and back.stamp == 12.5
    np.testing.assert_array_equal(back.a, msg.a)
    np.testing.assert_array_equal(back.a_dot, msg.a_dot)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda b: b[:-1], "104 bytes"),
        (lambda b: b"XXXX" + b[4:], "magic"),
        (lambda b: b[:4] + (9).to_bytes(2, "little") + b[6:], "version"),
        (lambda b: b[:24] + np.array([np.nan]).tobytes() + b[32:], "non-finite"),
    ],
)
def test_malformed_broadcasts_are_rejected(mutate, match) -> None:
    data = Broadcast(stamp=0.0, a=np.ones(5), a_dot=np.zeros(5)).to_bytes()
    with pytest.raises(MessageError, match=match):
        Broadcast.from_bytes(mutate(data))


def test_flight_law_steps_exactly_for_each_dt() -> None:
    """Eq. 4 held over dt: q_A moves by (1 - exp(-K dt)) of the way to the target, whatever dt each step
    takes (the blend is kept per dt)."""
    from skyherd.aerial.flight import AerialRobot, FlightConfig

    cfg = FlightConfig(gains=(1.0, 2.0, 0.5), z_des=3.0)
    robot = AerialRobot(cfg)
    for dt in (0.02, 0.02, 0.05, 0.02, 1.0):
        before = robot.position.copy()
        target = np.array([1.0, -2.0, 3.0])
        after = robot.step(target[:2], dt)
        want = before + (1.0 - np.exp(-np.array(cfg.gains) * dt)) * (target - before)
        np.testing.assert_array_equal(after, want)
    z0 = robot.position[2]
    assert robot.step(np.zeros(2), 0.1, z_des=5.0)[2] == z0 + (1.0 - np.exp(-0.5 * 0.1)) * (5.0 - z0)
