"""The minimum-norm velocity field u~ = pinv(d phi) a_dot (Eqs. 10-11).

Every robot evaluates it from its own reference point q_i and the broadcast (a, a_dot) alone. It is
affine in q: u~_i = mu_dot + A (q_i - mu), with A a symmetric 2 x 2 matrix that the broadcast fixes. The
two functions here compute the same A in two ways and agree wherever both are defined:

* ``velocity_field``: the paper's Eq. 11 with H1, H2, H3 (MATH.md section 2);
* ``velocity_field_lyapunov``: the covariance form, A Sigma + Sigma A = Sigma_dot, which never divides
  by s1 - s2 (no singularity on a circular team).
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.ellipse import MU, covariance_entries, rotated


def h_matrices(theta: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """H1 = 2 e1 e1^T, H2 = 2 e2 e2^T, H3 = e1 e2^T + e2 e1^T of Eq. 11 (MATH.md section 2)."""
    c, s = math.cos(2 * theta), math.sin(2 * theta)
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
    mu_x_dot, mu_y_dot, first, off, second = field_matrix_entries(a, a_dot)
    return np.array([mu_x_dot, mu_y_dot]), np.array([[first, off], [off, second]])


def field_matrix_entries(a: ArrayLike, a_dot: ArrayLike) -> tuple[float, float, float, float, float]:
    """(mu_x_dot, mu_y_dot, A_xx, A_xy, A_yy) of ``field_matrix``, on floats (a degenerate shape divides
    as numpy does: inf, NaN)."""
    _, _, theta, s1, s2 = np.asarray(a, dtype=float).tolist()
    mu_x_dot, mu_y_dot, theta_dot, s1_dot, s2_dot = np.asarray(a_dot, dtype=float).tolist()
    if s1 == 0.0 or s2 == 0.0 or s1 + s2 == 0.0:
        s1, s2 = np.float64(s1), np.float64(s2)
    c, s = math.cos(2 * theta), math.sin(2 * theta)
    k3 = theta_dot * (s1 - s2) / (s1 + s2)
    k1 = s1_dot / (4.0 * s1)
    k2 = s2_dot / (4.0 * s2)
    # the sum k3 H3 + k1 H1 + k2 H2 (h_matrices), entry by entry
    first = k3 * -s + k1 * (1 + c) + k2 * (1 - c)
    off = k3 * c + k1 * s + k2 * -s
    second = k3 * s + k1 * (1 - c) + k2 * (1 + c)
    return mu_x_dot, mu_y_dot, float(first), float(off), float(second)


def sigma_dot(a: ArrayLike, a_dot: ArrayLike) -> NDArray[np.float64]:
    """d/dt [R diag(s1, s2) R^T] along a_dot; theta_dot enters only as theta_dot (s1 - s2)."""
    xx, xy, yy = sigma_dot_entries(a, a_dot)
    return np.array([[xx, xy], [xy, yy]])


def sigma_dot_entries(a: ArrayLike, a_dot: ArrayLike) -> tuple[float, float, float]:
    """(xx, xy, yy) of ``sigma_dot``, on floats: R [[s1_dot, shear], [shear, s2_dot]] R^T."""
    _, _, theta, s1, s2 = np.asarray(a, dtype=np.float64).tolist()
    _, _, theta_dot, s1_dot, s2_dot = np.asarray(a_dot, dtype=np.float64).tolist()
    return rotated(math.cos(theta), math.sin(theta), s1_dot, theta_dot * (s1 - s2), s2_dot)


_EPS = 0.5 * sys.float_info.epsilon
_SAFMIN = sys.float_info.min
_PLAIN = (1e-100, 1e100)
"""Magnitudes for which LAPACK's symmetric eigensolver neither scales the matrix nor underflows (below)."""


def _lapack_sqrt_rotation(big: float, small: float) -> float:
    """big sqrt(1 + (small / big)^2), as LAPACK's dlaev2 forms the eigenvalue spread."""
    r = small / big
    return big * math.sqrt(1.0 + r * r)


def _eigh_2x2(sym: NDArray[np.float64]) -> tuple[tuple[float, float], NDArray[np.float64]] | None:
    """``np.linalg.eigh`` of a symmetric 2 x 2 matrix (its lower triangle), bit for bit, without numpy's call.

    A 2 x 2 matrix is already tridiagonal, and LAPACK's dsyevd solves it with dsteqr: the off-diagonal
    entry is dropped when negligible against the diagonal, else the closed form of dlaev2 gives the
    eigenvalues and the rotation; the eigenvalues are then sorted ascending, the vectors with them. These
    are the same floating-point operations in the same order. Returns None (use numpy) outside the
    magnitudes where LAPACK would rescale, and for NaN or infinite entries.
    """
    (d1, _), (e, d2) = sym.tolist()
    out = eigh_2x2_entries(d1, e, d2)
    if out is None:
        return None
    l1, l2, v00, v01, v10, v11 = out
    return (l1, l2), np.array([[v00, v01], [v10, v11]])


def eigh_2x2_entries(
    d1: float, e: float, d2: float
) -> tuple[float, float, float, float, float, float] | None:
    """``_eigh_2x2`` of [[d1, e], [e, d2]] on floats: (lambda_1, lambda_2, v00, v01, v10, v11), the
    eigenvectors as columns; None where LAPACK would rescale or the entries are not finite."""
    if not (math.isfinite(d1 + d2 + e) and _PLAIN[0] <= max(abs(d1), abs(d2), abs(e)) <= _PLAIN[1]):
        return None
    eps2 = _EPS * _EPS
    if abs(d2) < abs(d1):  # dsteqr's QR sweep
        small = e * e <= (eps2 * abs(d2)) * abs(d1) + _SAFMIN
    else:  # its QL sweep
        small = e * e <= (eps2 * abs(d1)) * abs(d2) + _SAFMIN
    if e == 0.0 or abs(e) <= (math.sqrt(abs(d1)) * math.sqrt(abs(d2))) * _EPS or small:
        if d2 < d1:  # already diagonal: the eigenvectors are the axes
            return d2, d1, 0.0, 1.0, 1.0, 0.0
        return d1, d2, 1.0, 0.0, 0.0, 1.0
    # dlaev2(d1, e, d2)
    total, diff, twice = d1 + d2, d1 - d2, e + e
    big, other = (d1, d2) if abs(d1) > abs(d2) else (d2, d1)
    if abs(diff) > abs(twice):
        spread = _lapack_sqrt_rotation(abs(diff), abs(twice))
    elif abs(diff) < abs(twice):
        spread = _lapack_sqrt_rotation(abs(twice), abs(diff))
    else:
        spread = abs(twice) * math.sqrt(2.0)
    if total < 0.0:
        lam1, sign1 = 0.5 * (total - spread), -1
        lam2 = (big / lam1) * other - (e / lam1) * e
    elif total > 0.0:
        lam1, sign1 = 0.5 * (total + spread), 1
        lam2 = (big / lam1) * other - (e / lam1) * e
    else:
        lam1, lam2, sign1 = 0.5 * spread, -0.5 * spread, 1
    cs, sign2 = (diff + spread, 1) if diff >= 0.0 else (diff - spread, -1)
    if abs(cs) > abs(twice):
        ct = -twice / cs
        s = 1.0 / math.sqrt(1.0 + ct * ct)
        c = ct * s
    elif twice == 0.0:
        c, s = 1.0, 0.0
    else:
        tn = -cs / twice
        c = 1.0 / math.sqrt(1.0 + tn * tn)
        s = tn * c
    if sign1 == sign2:
        c, s = -s, c
    if lam2 < lam1:
        return lam2, lam1, -s, c, c, s
    return lam1, lam2, c, -s, s, c


def solve_symmetric_lyapunov(sigma: ArrayLike, rate: ArrayLike) -> NDArray[np.float64]:
    """The symmetric A with A Sigma + Sigma A = rate, for symmetric positive-definite Sigma (2 x 2).

    Closed form in the eigenbasis of Sigma: A_jk = rate_jk / (lambda_j + lambda_k), which is bounded by
    |rate| / (2 lambda_min) and is smooth through lambda_1 = lambda_2.
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    rate = np.asarray(rate, dtype=np.float64)
    if sigma.shape == rate.shape == (2, 2):
        (sxx, _), (sxy, syy) = sigma.tolist()
        (r00, r01), (r10, r11) = rate.tolist()
        out = _lyapunov_entries(sxx, sxy, syy, r00, r01, r10, r11)
        if out is not None:
            return np.array([[out[0], out[1]], [out[2], out[3]]])
    lam, vec = np.linalg.eigh(sigma)
    a_mat: NDArray[np.float64] = vec @ ((vec.T @ rate @ vec) / (lam[:, None] + lam[None, :])) @ vec.T
    return a_mat


def _lyapunov_entries(
    sxx: float, sxy: float, syy: float, r00: float, r01: float, r10: float, r11: float
) -> tuple[float, float, float, float] | None:
    """``solve_symmetric_lyapunov`` on floats: A = V ((V^T rate V) / (lambda_j + lambda_k)) V^T with
    Sigma = V diag(lambda) V^T (``eigh_2x2_entries``); None where that returns None."""
    eig = eigh_2x2_entries(sxx, sxy, syy)
    if eig is None:
        return None
    l1, l2, u0, w0, u1, w1 = eig  # the eigenvectors u = (u0, u1) and w = (w0, w1), the columns of V
    # rate times u and w, then the body V^T rate V, divided entry by entry
    ru0, ru1 = r00 * u0 + r01 * u1, r10 * u0 + r11 * u1
    rw0, rw1 = r00 * w0 + r01 * w1, r10 * w0 + r11 * w1
    x_uu = (u0 * ru0 + u1 * ru1) / (l1 + l1)
    x_uw = (u0 * rw0 + u1 * rw1) / (l1 + l2)
    x_wu = (w0 * ru0 + w1 * ru1) / (l2 + l1)
    x_ww = (w0 * rw0 + w1 * rw1) / (l2 + l2)
    # V X V^T
    p0, p1 = x_uu * u0 + x_uw * w0, x_uu * u1 + x_uw * w1  # first row of X V^T
    q0, q1 = x_wu * u0 + x_ww * w0, x_wu * u1 + x_ww * w1  # its second row
    return u0 * p0 + w0 * q0, u0 * p1 + w0 * q1, u1 * p0 + w1 * q0, u1 * p1 + w1 * q1


def lyapunov_field_matrix(a: ArrayLike, a_dot: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(mu_dot, A) by the covariance form (MATH.md section 2): A Sigma + Sigma A = Sigma_dot."""
    _, _, theta, s1, s2 = np.asarray(a, dtype=np.float64).tolist()
    mu_x_dot, mu_y_dot, theta_dot, s1_dot, s2_dot = np.asarray(a_dot, dtype=np.float64).tolist()
    c, s = math.cos(theta), math.sin(theta)
    sxx, sxy, syy = covariance_entries(theta, s1, s2)
    rxx, rxy, ryy = rotated(c, s, s1_dot, theta_dot * (s1 - s2), s2_dot)  # Sigma_dot (sigma_dot)
    out = _lyapunov_entries(sxx, sxy, syy, rxx, rxy, rxy, ryy)
    if out is None:  # not finite, or magnitudes LAPACK would rescale: numpy's eigh
        sig, rate = np.array([[sxx, sxy], [sxy, syy]]), np.array([[rxx, rxy], [rxy, ryy]])
        return np.array([mu_x_dot, mu_y_dot]), solve_symmetric_lyapunov(sig, rate)
    return np.array([mu_x_dot, mu_y_dot]), np.array([[out[0], out[1]], [out[2], out[3]]])


def apply_field(
    q: ArrayLike, mu: ArrayLike, mu_dot: NDArray[np.float64], mat: NDArray[np.float64]
) -> NDArray[np.float64]:
    """u~_i = mu_dot + A (q_i - mu), for one point (2,) or many (N, 2)."""
    q = np.asarray(q, dtype=np.float64)
    mu_x, mu_y = np.asarray(mu, dtype=np.float64).tolist()[:2]
    (a00, a01), (a10, a11) = np.asarray(mat, dtype=np.float64).tolist()
    mu_x_dot, mu_y_dot = np.asarray(mu_dot, dtype=np.float64).tolist()[:2]
    dx = q[..., 0] - mu_x
    dy = q[..., 1] - mu_y
    # u~ component by component, each contiguous (the (..., 2) result is a view of them)
    out = np.empty((2, *np.shape(dx)))
    ux, uy = out[0, ...], out[1, ...]
    np.multiply(dx, a00, out=ux)
    ux += a01 * dy
    ux += mu_x_dot
    np.multiply(dx, a10, out=uy)
    uy += a11 * dy
    uy += mu_y_dot
    return np.moveaxis(out, 0, -1) if out.ndim > 2 else out.T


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
    if mat.shape == (2, 2):
        (m00, m01), (m10, m11) = mat.tolist()
        eig = eigh_2x2_entries(m00, 0.5 * (m10 + m01), m11)
        if eig is not None:
            l1, l2, u0, w0, u1, w1 = eig
            p1, p2 = max(l1, 0.0), max(l2, 0.0)
            off = p1 * u0 * u1 + p2 * w0 * w1
            return np.array([[p1 * u0 * u0 + p2 * w0 * w0, off], [off, p1 * u1 * u1 + p2 * w1 * w1]])
    sym = 0.5 * (mat + mat.T)
    lam, vec = np.linalg.eigh(sym)
    a_plus: NDArray[np.float64] = (vec * np.maximum(lam, 0.0)) @ vec.T
    return a_plus
