"""The minimum-norm velocity field u~ = pinv(d phi) a_dot (Eqs. 10-11).

Every robot evaluates it from its own reference point q_i and the broadcast (a, a_dot) alone. It is
affine in q: u~_i = mu_dot + A (q_i - mu), with A a symmetric 2 x 2 matrix that the broadcast fixes. The
two functions here compute the same A in two ways and agree wherever both are defined:

* ``velocity_field``: the paper's Eq. 11 with H1, H2, H3 (MATH.md section 2);
* ``velocity_field_lyapunov``: the covariance form, A Sigma + Sigma A = Sigma_dot, which never divides
  by s1 - s2 (no singularity on a circular team).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.ellipse import MU, S1, S2, THETA, rotation, to_covariance


def h_matrices(theta: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """H1 = 2 e1 e1^T, H2 = 2 e2 e2^T, H3 = e1 e2^T + e2 e1^T of Eq. 11 (MATH.md section 2)."""
    c, s = np.cos(2 * theta), np.sin(2 * theta)
    return (
        np.array([[1 + c, s], [s, 1 - c]]),
        np.array([[1 - c, -s], [-s, 1 + c]]),
        np.array([[-s, c], [c, s]]),
    )


def field_matrix(a: ArrayLike, a_dot: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(mu_dot, A) of Eq. 11: u~_i = mu_dot + A (q_i - mu).

    A = theta_dot (s1 - s2)/(s1 + s2) H3 + s1_dot/(4 s1) H1 + s2_dot/(4 s2) H2. Bounded as s1 -> s2: the
    rotation term fades with s1 - s2.
    """
    a = np.asarray(a, dtype=float)
    a_dot = np.asarray(a_dot, dtype=float)
    s1, s2 = a[S1], a[S2]
    h1, h2, h3 = h_matrices(a[THETA])
    mat = (
        a_dot[THETA] * (s1 - s2) / (s1 + s2) * h3 + a_dot[S1] / (4.0 * s1) * h1 + a_dot[S2] / (4.0 * s2) * h2
    )
    return a_dot[MU].copy(), mat


def sigma_dot(a: ArrayLike, a_dot: ArrayLike) -> NDArray[np.float64]:
    """d/dt [R diag(s1, s2) R^T] along a_dot; theta_dot enters only as theta_dot (s1 - s2)."""
    a = np.asarray(a, dtype=np.float64)
    a_dot = np.asarray(a_dot, dtype=np.float64)
    shear = a_dot[THETA] * (a[S1] - a[S2])
    body: NDArray[np.float64] = np.array([[a_dot[S1], shear], [shear, a_dot[S2]]])
    r = rotation(a[THETA])
    return r @ body @ r.T


def solve_symmetric_lyapunov(sigma: ArrayLike, rate: ArrayLike) -> NDArray[np.float64]:
    """The symmetric A with A Sigma + Sigma A = rate, for symmetric positive-definite Sigma (2 x 2).

    Closed form in the eigenbasis of Sigma: A_jk = rate_jk / (lambda_j + lambda_k), which is bounded by
    |rate| / (2 lambda_min) and is smooth through lambda_1 = lambda_2.
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    rate = np.asarray(rate, dtype=np.float64)
    lam, vec = np.linalg.eigh(sigma)
    body = vec.T @ rate @ vec
    a_mat: NDArray[np.float64] = vec @ (body / (lam[:, None] + lam[None, :])) @ vec.T
    return a_mat


def lyapunov_field_matrix(a: ArrayLike, a_dot: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(mu_dot, A) by the covariance form (MATH.md section 2): A Sigma + Sigma A = Sigma_dot."""
    a_dot = np.asarray(a_dot, dtype=float)
    _, sig = to_covariance(a)
    return a_dot[MU].copy(), solve_symmetric_lyapunov(sig, sigma_dot(a, a_dot))


def apply_field(
    q: ArrayLike, mu: ArrayLike, mu_dot: NDArray[np.float64], mat: NDArray[np.float64]
) -> NDArray[np.float64]:
    """u~_i = mu_dot + A (q_i - mu), for one point (2,) or many (N, 2)."""
    q = np.asarray(q, dtype=np.float64)
    mu = np.asarray(mu)
    dx = q[..., 0] - mu[0]
    dy = q[..., 1] - mu[1]
    ux = mat[0, 0] * dx
    ux += mat[0, 1] * dy
    ux += mu_dot[0]
    uy = mat[1, 0] * dx
    uy += mat[1, 1] * dy
    uy += mu_dot[1]
    return np.moveaxis(np.stack((ux, uy)), 0, -1)


def velocity_field(q: ArrayLike, a: ArrayLike, a_dot: ArrayLike) -> NDArray[np.float64]:
    """u~ of Eq. 11 at the reference point(s) q ((2,) or (N, 2)) given the broadcast (a, a_dot)."""
    mu_dot, mat = field_matrix(a, a_dot)
    return apply_field(q, np.asarray(a)[MU], mu_dot, mat)


def velocity_field_lyapunov(q: ArrayLike, a: ArrayLike, a_dot: ArrayLike) -> NDArray[np.float64]:
    """u~ by the covariance (Lyapunov) form; equal to ``velocity_field`` wherever s1 != s2."""
    mu_dot, mat = lyapunov_field_matrix(a, a_dot)
    return apply_field(q, np.asarray(a)[MU], mu_dot, mat)


def noncompressive_part(mat: ArrayLike) -> NDArray[np.float64]:
    """A_+: the symmetric 2 x 2 field matrix with its negative eigenvalues set to zero.

    For every vector x, x^T A_+ x >= 0, and A_+ = A where A is already positive semi-definite.
    """
    mat = np.asarray(mat, dtype=np.float64)
    sym = 0.5 * (mat + mat.T)
    lam, vec = np.linalg.eigh(sym)
    a_plus: NDArray[np.float64] = (vec * np.maximum(lam, 0.0)) @ vec.T
    return a_plus
