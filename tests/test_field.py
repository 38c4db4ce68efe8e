"""The minimum-norm law (Eqs. 10-11) and its covariance (Lyapunov) form."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_team
from hypothesis import given
from hypothesis import strategies as st

from skyherd.abstraction import (
    abstract_state,
    field,
    jacobian,
    to_covariance,
    velocity_field,
    velocity_field_lyapunov,
)
from skyherd.abstraction.field import (
    apply_field,
    field_matrix,
    h_matrices,
    lyapunov_field_matrix,
    noncompressive_part,
    sigma_dot,
    solve_symmetric_lyapunov,
)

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


def _bits(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).view(np.uint64)


def _symmetric_cases(rng: np.random.Generator) -> list[np.ndarray]:
    """Symmetric 2 x 2 matrices of every kind the law meets: covariances (also nearly circular, and as
    the 2 x 2 product leaves them, not exactly symmetric), indefinite field matrices, diagonal ones and
    off-diagonals at LAPACK's negligibility threshold, over many magnitudes."""
    out = []
    for _ in range(3000):
        theta, s = rng.uniform(-7, 7), 10 ** rng.uniform(-4, 3, 2)
        if rng.random() < 0.2:
            s[1] = s[0] * (1 + 1e-12 * rng.normal())
        _, sig = to_covariance(np.array([0.0, 0.0, theta, *s]))
        out.append(sig)
        m = rng.normal(size=(2, 2)) * 10 ** rng.uniform(-6, 4)
        out.append(0.5 * (m + m.T))
        out.append(np.diag(rng.normal(size=2)))
        off = 10 ** rng.uniform(-20, -14) * rng.choice([-1.0, 1.0])
        out.append(np.array([[1.0, off], [off, 1.0 + rng.choice([0.0, 1e-15, 1.0])]]))
        out.append(-sig)
    out.append(np.array([[1.0, 0.3], [0.3, 1.0]]))
    return out


def test_the_2x2_eigensolver_is_lapacks_bit_for_bit(rng: np.random.Generator) -> None:
    """The closed form the law uses for a symmetric 2 x 2 matrix gives np.linalg.eigh's eigenvalues and
    eigenvectors (signs included) to the last bit, and defers to it where LAPACK would rescale."""
    for m in _symmetric_cases(rng):
        out = field._eigh_2x2(m)
        assert out is not None
        lam, vec = np.linalg.eigh(m)
        np.testing.assert_array_equal(_bits(out[0]), _bits(lam))
        np.testing.assert_array_equal(_bits(out[1]), _bits(vec))
    for m in (np.zeros((2, 2)), np.full((2, 2), np.nan), np.diag([np.inf, 1.0]), np.eye(2) * 1e-200):
        assert field._eigh_2x2(m) is None


def _close(got: np.ndarray, want: np.ndarray, ulps: float = 8.0) -> None:
    """Equal to within a few units in the last place of the largest entry (float algebra against numpy's
    matrix products, which round differently: fused multiply-adds)."""
    scale = float(np.abs(want).max())
    np.testing.assert_allclose(got, want, rtol=0, atol=ulps * np.spacing(scale))


def test_lyapunov_solution_and_noncompressive_part_match_their_numpy_definitions(
    rng: np.random.Generator,
) -> None:
    """A Sigma + Sigma A = rate and A_+ give the formulas written with np.linalg.eigh, to a few ulps; A
    solves the equation and A_+ is positive semi-definite and equal to A where A already is."""
    for _ in range(2000):
        a = np.array([*rng.normal(size=2), rng.uniform(-7, 7), *(10 ** rng.uniform(-3, 2, 2))])
        a_dot = _a_dot(rng)
        _, sig = to_covariance(a)
        rate = sigma_dot(a, a_dot)
        lam, vec = np.linalg.eigh(sig)
        want = vec @ ((vec.T @ rate @ vec) / (lam[:, None] + lam[None, :])) @ vec.T
        got = solve_symmetric_lyapunov(sig, rate)
        _close(got, want, ulps=64 * max(1.0, float(lam[1] / lam[0])))
        size = float(np.abs(got).max() * np.abs(sig).max() + np.abs(rate).max())
        np.testing.assert_allclose(got @ sig + sig @ got, rate, rtol=0, atol=64 * np.spacing(size))
        np.testing.assert_array_equal(lyapunov_field_matrix(a, a_dot)[1], got)
        mat = rng.normal(size=(2, 2))
        sym = 0.5 * (mat + mat.T)
        lam, vec = np.linalg.eigh(sym)
        plus = noncompressive_part(mat)
        _close(plus, (vec * np.maximum(lam, 0)) @ vec.T)
        assert np.linalg.eigvalsh(plus).min() >= -1e-15
        if lam.min() >= 0:
            _close(plus, sym)
    # a non-square or non-finite case goes through numpy
    with np.errstate(invalid="ignore"):
        assert np.isnan(solve_symmetric_lyapunov(np.full((2, 2), np.nan), np.eye(2))).all()


def test_field_matrix_is_the_sum_of_eq11_bit_for_bit(rng: np.random.Generator) -> None:
    """A = theta_dot (s1 - s2) / (s1 + s2) H3 + s1_dot / (4 s1) H1 + s2_dot / (4 s2) H2, entry by entry
    as the matrices' sum; a zero shape divides as numpy does."""
    for _ in range(2000):
        a = np.array([*rng.normal(size=2), rng.uniform(-7, 7), *(10 ** rng.uniform(-3, 2, 2))])
        a_dot = _a_dot(rng)
        h1, h2, h3 = h_matrices(a[2])
        s1, s2 = a[3], a[4]
        want = a_dot[2] * (s1 - s2) / (s1 + s2) * h3 + a_dot[3] / (4.0 * s1) * h1 + a_dot[4] / (4.0 * s2) * h2
        mu_dot, mat = field_matrix(a, a_dot)
        np.testing.assert_array_equal(_bits(mat), _bits(want))
        np.testing.assert_array_equal(mu_dot, a_dot[:2])
    with np.errstate(divide="ignore", invalid="ignore"):
        _, mat = field_matrix(np.array([0.0, 0.0, 0.3, 0.0, 1.0]), np.ones(5))
    assert not np.all(np.isfinite(mat))


def test_apply_field_on_one_point_many_and_stacked_teams(rng: np.random.Generator) -> None:
    """u~ = mu_dot + A (q - mu) for (2,), (N, 2) and (B, N, 2) points, the same numbers in every shape."""
    q = rng.normal(size=(3, 7, 2))
    mu, mu_dot, mat = rng.normal(size=2), rng.normal(size=2), rng.normal(size=(2, 2))
    want = mu_dot + (q - mu) @ mat.T
    stacked = apply_field(q, mu, mu_dot, mat)
    assert stacked.shape == (3, 7, 2)
    np.testing.assert_allclose(stacked, want, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(apply_field(q[1], mu, mu_dot, mat), stacked[1])
    one = apply_field(q[1, 4], mu, mu_dot, mat)
    assert one.shape == (2,)
    np.testing.assert_array_equal(one, stacked[1, 4])
