"""The minimum-norm law (Eqs. 10-11) and its covariance (Lyapunov) form."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_team
from hypothesis import given
from hypothesis import strategies as st

from skyherd.abstraction import abstract_state, jacobian, velocity_field, velocity_field_lyapunov
from skyherd.abstraction.field import field_matrix, lyapunov_field_matrix, sigma_dot, solve_symmetric_lyapunov

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def _a_dot(rng: np.random.Generator) -> np.ndarray:
    return rng.normal(size=5) * np.array([0.3, 0.3, 0.5, 0.2, 0.2])


@pytest.mark.parametrize("n", [3, 4, 5, 10, 25, 100, 1000])
def test_dphi_u_equals_a_dot_and_u_is_the_pseudo_inverse(n: int, rng: np.random.Generator) -> None:
    q = random_team(rng, n)
    a = abstract_state(q)
    a_dot = _a_dot(rng)
    u = velocity_field(q, a, a_dot)
    jac = jacobian(q, a)
    np.testing.assert_allclose(jac @ u.ravel(), a_dot, atol=1e-9)
    np.testing.assert_allclose(u.ravel(), np.linalg.pinv(jac) @ a_dot, atol=1e-9 * (1 + np.abs(u).max()))


@pytest.mark.parametrize("n", [3, 25, 300])
def test_finite_difference_rate_equals_a_dot(n: int, rng: np.random.Generator) -> None:
    """Move the team along u for a tiny time: the abstract state moves by a_dot times that time."""
    q = random_team(rng, n)
    a = abstract_state(q)
    a_dot = _a_dot(rng)
    u = velocity_field(q, a, a_dot)
    h = 1e-6
    rate = (abstract_state(q + h * u, a[2]) - abstract_state(q - h * u, a[2])) / (2 * h)
    np.testing.assert_allclose(rate, a_dot, atol=1e-6)


@given(seed=seeds, n=st.integers(3, 60))
def test_lyapunov_form_equals_eq11(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_team(rng, n)
    a = abstract_state(q)
    a_dot = _a_dot(rng)
    np.testing.assert_allclose(velocity_field_lyapunov(q, a, a_dot), velocity_field(q, a, a_dot), atol=1e-9)


def test_field_is_bounded_through_a_circle() -> None:
    """As s2 -> s1 the rotation term fades and both forms stay finite and equal."""
    a_dot = np.array([0.1, -0.2, 0.7, 0.05, -0.03])
    d = np.array([[1.0, 0.5], [-0.3, 2.0]])
    norms = []
    for gap in [1e-1, 1e-4, 1e-8, 1e-12, 0.0]:
        a = np.array([0.0, 0.0, 0.3, 1.0 + gap, 1.0])
        _mu_dot, mat = field_matrix(a, a_dot)
        _mu_dot2, mat2 = lyapunov_field_matrix(a, a_dot)
        assert np.all(np.isfinite(mat)) and np.all(np.isfinite(mat2))
        np.testing.assert_allclose(mat, mat2, atol=1e-12)
        norms.append(np.abs(d @ mat.T).max())
    assert max(norms) < 1.0


def test_lyapunov_solution_solves_the_equation(rng: np.random.Generator) -> None:
    for _ in range(50):
        m = rng.normal(size=(2, 2))
        sig = m @ m.T + 0.1 * np.eye(2)
        rate = rng.normal(size=(2, 2))
        rate = rate + rate.T
        a_mat = solve_symmetric_lyapunov(sig, rate)
        np.testing.assert_allclose(a_mat, a_mat.T, atol=1e-12)
        np.testing.assert_allclose(a_mat @ sig + sig @ a_mat, rate, atol=1e-10)


def test_sigma_dot_matches_finite_difference(rng: np.random.Generator) -> None:
    from skyherd.abstraction import to_covariance

    a = np.array([0.2, 0.1, 0.4, 1.3, 0.6])
    a_dot = _a_dot(rng)
    h = 1e-6
    num = (to_covariance(a + h * a_dot)[1] - to_covariance(a - h * a_dot)[1]) / (2 * h)
    np.testing.assert_allclose(sigma_dot(a, a_dot), num, atol=1e-8)


def test_field_depends_only_on_own_point_and_broadcast(rng: np.random.Generator) -> None:
    """A robot's velocity is the same whether evaluated alone or with the team (no team state used)."""
    q = random_team(rng, 12)
    a = abstract_state(q)
    a_dot = _a_dot(rng)
    team = velocity_field(q, a, a_dot)
    alone = np.array([velocity_field(qi, a, a_dot) for qi in q])
    np.testing.assert_allclose(team, alone, atol=1e-14)
