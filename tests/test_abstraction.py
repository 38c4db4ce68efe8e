"""Properties of the abstraction phi (Eqs. 5-8) and its Jacobian."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_team
from hypothesis import given
from hypothesis import strategies as st

from skyherd.abstraction import abstract_state, jacobian, nearest_representative, to_covariance
from skyherd.abstraction.ellipse import abstract_error, from_covariance, wrap_half_pi
from skyherd.errors import TeamStateError

seeds = st.integers(min_value=0, max_value=2**32 - 1)
sizes = st.integers(min_value=3, max_value=200)


def same_ellipse(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    ma, sa = to_covariance(a)
    mb, sb = to_covariance(b)
    return np.allclose(ma, mb, atol=tol) and np.allclose(sa, sb, atol=tol)


@given(seed=seeds, n=sizes)
def test_permutation_invariance(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_team(rng, n)
    a = abstract_state(q)
    b = abstract_state(q[rng.permutation(n)])
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


@given(
    seed=seeds,
    n=sizes,
    angle=st.floats(-np.pi, np.pi),
    shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
)
def test_se2_equivariance(seed: int, n: int, angle: float, shift: tuple[float, float]) -> None:
    rng = np.random.default_rng(seed)
    q = random_team(rng, n)
    r = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    t = np.asarray(shift)
    a = abstract_state(q)
    moved = abstract_state(q @ r.T + t, theta_ref=a[2] + angle)
    expected = a.copy()
    expected[:2] = r @ a[:2] + t
    expected[2] = a[2] + angle
    assert np.all(np.abs(moved - expected) <= 1e-7 * (1 + np.abs(expected))), (moved, expected)
    # shape is invariant
    np.testing.assert_allclose(moved[3:], a[3:], rtol=1e-9)


def test_definition_matches_paper_body_frame(rng: np.random.Generator) -> None:
    """Eq. 6: sum x_i y_i = 0 in the body frame; Eq. 7: s_k are the body-frame variances with N - 1."""
    q = random_team(rng, 17)
    a = abstract_state(q)
    c, s = np.cos(a[2]), np.sin(a[2])
    p = (q - a[:2]) @ np.array([[c, -s], [s, c]])
    assert abs(np.sum(p[:, 0] * p[:, 1])) < 1e-9
    np.testing.assert_allclose([np.sum(p[:, 0] ** 2) / 16, np.sum(p[:, 1] ** 2) / 16], a[3:], rtol=1e-12)


@given(seed=seeds, theta_ref=st.floats(-20, 20))
def test_nearest_representative_is_same_ellipse_and_near(seed: int, theta_ref: float) -> None:
    rng = np.random.default_rng(seed)
    a = abstract_state(random_team(rng, 9))
    b = nearest_representative(a, theta_ref)
    assert abs(b[2] - theta_ref) <= np.pi / 4 + 1e-12
    assert same_ellipse(a, b)
    np.testing.assert_allclose(
        abstract_state(random_team(np.random.default_rng(seed), 9), theta_ref), b, atol=1e-9
    )


@given(seed=seeds)
def test_error_is_zero_between_descriptions_of_one_ellipse(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = abstract_state(random_team(rng, 7))
    for k in range(-3, 4):
        b = nearest_representative(a, a[2] + k * np.pi / 2)
        np.testing.assert_allclose(abstract_error(a, b), 0, atol=1e-12)


def test_wrap_half_pi_range() -> None:
    x = np.linspace(-10, 10, 1001)
    w = wrap_half_pi(x)
    assert np.all(w > -np.pi / 4 - 1e-12) and np.all(w <= np.pi / 4 + 1e-12)
    np.testing.assert_allclose(np.mod(x - w + 1e-9, np.pi / 2), 1e-9, atol=1e-7)


def test_from_covariance_round_trip(rng: np.random.Generator) -> None:
    for _ in range(20):
        a = np.array([*rng.normal(size=2), rng.uniform(-3, 3), *rng.uniform(0.1, 3, size=2)])
        mu, sig = to_covariance(a)
        assert same_ellipse(from_covariance(mu, sig, a[2]), a)
        np.testing.assert_allclose(from_covariance(mu, sig, a[2]), a, atol=1e-9)


def _numeric_jacobian(q: np.ndarray, theta_ref: float, h: float = 1e-6) -> np.ndarray:
    n = q.shape[0]
    jac = np.empty((5, 2 * n))
    for j in range(2 * n):
        dq = np.zeros(2 * n)
        dq[j] = h
        plus = abstract_state(q + dq.reshape(n, 2), theta_ref)
        minus = abstract_state(q - dq.reshape(n, 2), theta_ref)
        jac[:, j] = (plus - minus) / (2 * h)
    return jac


@pytest.mark.parametrize("n", [3, 4, 25, 120])
def test_analytic_jacobian_matches_finite_differences(n: int, rng: np.random.Generator) -> None:
    q = random_team(rng, n)
    a = abstract_state(q)
    num = _numeric_jacobian(q, a[2])
    np.testing.assert_allclose(jacobian(q, a), num, atol=1e-6 * np.abs(num).max())


def test_jacobian_rows_are_orthogonal(rng: np.random.Generator) -> None:
    q = random_team(rng, 30)
    jac = jacobian(q)
    gram = jac @ jac.T
    off = gram - np.diag(np.diag(gram))
    assert np.abs(off).max() < 1e-10 * np.abs(np.diag(gram)).max()


@pytest.mark.parametrize(
    "q, match",
    [
        (np.array([[0.0, 0.0], [1.0, 0.0]]), "at least 3 robots"),
        (np.array([[0.0, 0.0], [np.nan, 1.0], [2.0, 2.0]]), "NaN"),
        (np.array([[0.0, 0.0], [np.inf, 1.0], [2.0, 2.0]]), "NaN or infinite"),
        (np.ones((5, 2)) * 3.0, "one point"),
        (np.column_stack([np.arange(6.0), 2 * np.arange(6.0) + 1]), "one line"),
        (np.zeros((4, 3)), "shape"),
    ],
)
def test_bad_teams_are_explained(q: np.ndarray, match: str) -> None:
    with pytest.raises(TeamStateError, match=match):
        abstract_state(q)
