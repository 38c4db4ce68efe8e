"""The abstraction map phi (Eqs. 5-8) and its Jacobian d phi (Eq. 9)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.ellipse import S1, S2, THETA, from_covariance
from skyherd.errors import TeamStateError

MIN_ROBOTS = 3
"""The ellipse has five degrees of freedom; two robots always lie on a line (s2 = 0)."""

DEGENERATE_RATIO = 1e-9
"""A team whose minor variance is below this fraction of its major one is treated as a line."""


def _as_points(q: ArrayLike) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2:
        raise TeamStateError(f"reference points must have shape (N, 2), got {q.shape}")
    if q.shape[0] < MIN_ROBOTS:
        raise TeamStateError(
            f"the abstraction needs at least {MIN_ROBOTS} robots, got {q.shape[0]}: "
            "with fewer the team always lies on a line and its ellipse has no width (s2 = 0)"
        )
    return q


def team_statistics(q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean (Eq. 5) and covariance Sigma = sum d_i d_i^T / (N - 1) of the reference points q (N, 2).

    Raises TeamStateError for NaN or infinite positions, fewer than 3 robots, all robots at one point, or
    all robots on one line; these are checked on the five sums, so the check costs nothing per robot.
    """
    q = _as_points(q)
    n = q.shape[0]
    with np.errstate(invalid="ignore", over="ignore"):
        mu = q.sum(axis=0) / n
        d = q - mu
        sigma = (d.T @ d) / (n - 1)
    _check_statistics(q, mu, sigma)
    return mu, sigma


def _check_statistics(q: NDArray[np.float64], mu: NDArray[np.float64], sigma: NDArray[np.float64]) -> None:
    mu_x, mu_y = mu.tolist()
    (sxx, sxy), (syx, syy) = sigma.tolist()
    if not all(map(math.isfinite, (mu_x, mu_y, sxx, sxy, syx, syy))):
        bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
        shown = ", ".join(str(i) for i in bad[:10]) + (" ..." if bad.size > 10 else "")
        raise TeamStateError(f"positions of {bad.size} robot(s) are NaN or infinite (robots {shown})")
    trace = sxx + syy
    det = sxx * syy - sxy**2
    scale = max(1.0, abs(mu_x), abs(mu_y))
    if trace <= (1e-12 * scale) ** 2:
        raise TeamStateError("all robots are at one point: the team's ellipse has no size (s1 = s2 = 0)")
    # det = s1 s2 and trace = s1 + s2, so s2/s1 ~ det/trace^2 when s2 << s1.
    if det <= DEGENERATE_RATIO * trace**2:
        raise TeamStateError(
            "all robots are on one line: the team's ellipse has no width (s2 = 0); "
            "the abstraction and its law need a two-dimensional spread"
        )


def covariance(q: ArrayLike) -> NDArray[np.float64]:
    """Sigma of the reference points (MATH.md section 1)."""
    return team_statistics(q)[1]


def abstract_state(q: ArrayLike, theta_ref: float | None = None) -> NDArray[np.float64]:
    """phi(q) = (mu_x, mu_y, theta, s1, s2) (Eqs. 5-8).

    theta is the principal axis of Sigma; of its four descriptions the one nearest ``theta_ref`` is
    returned (the previous estimate, to track theta continuously), or the major axis if none is given.
    The result does not depend on the order of the robots, and commutes with rotations and translations.
    """
    mu, sigma = team_statistics(q)
    return from_covariance(mu, sigma, theta_ref)


def jacobian(q: ArrayLike, a: ArrayLike | None = None) -> NDArray[np.float64]:
    """The analytic d phi (5, 2N) at q (Eq. 9), rows mu_x, mu_y, theta, s1, s2 (MATH.md section 2).

    Columns are ordered (x_1, y_1, x_2, y_2, ...). ``a`` fixes the description of theta (by default
    phi(q)); the theta row is singular where s1 = s2.
    """
    q = _as_points(q)
    n = q.shape[0]
    a = abstract_state(q) if a is None else np.asarray(a, dtype=float)
    d = q - q.mean(axis=0)
    c, s = np.cos(2 * a[THETA]), np.sin(2 * a[THETA])
    h1 = np.array([[1 + c, s], [s, 1 - c]])
    h2 = np.array([[1 - c, -s], [-s, 1 + c]])
    h3 = np.array([[-s, c], [c, s]])
    jac = np.zeros((5, 2 * n))
    jac[0, 0::2] = 1.0 / n
    jac[1, 1::2] = 1.0 / n
    jac[THETA] = (d @ h3).ravel() / ((n - 1) * (a[S1] - a[S2]))
    jac[S1] = (d @ h1).ravel() / (n - 1)
    jac[S2] = (d @ h2).ravel() / (n - 1)
    return jac
