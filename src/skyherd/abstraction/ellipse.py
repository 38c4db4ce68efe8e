"""The spanning ellipse and its symmetry.

One ellipse has four descriptions: (theta + k pi/2, s1, s2) with s1 and s2 swapped for odd k. These helpers
move between the abstract state a = (mu_x, mu_y, theta, s1, s2) and the covariance (mu, Sigma), choose the
description nearest a reference orientation, and measure errors on the ellipse rather than on its labels.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

MU = slice(0, 2)
THETA, S1, S2 = 2, 3, 4


def wrap_half_pi(angle: ArrayLike) -> NDArray[np.float64]:
    """Wrap an angle into (-pi/4, pi/4]: the orientation error on the ellipse's pi/2 symmetry."""
    angle = np.asarray(angle, dtype=float)
    wrapped: NDArray[np.float64] = -(np.mod(-angle + np.pi / 4, np.pi / 2) - np.pi / 4)
    return wrapped


def nearest_representative(a: ArrayLike, theta_ref: float) -> NDArray[np.float64]:
    """The description of the ellipse ``a`` whose theta is nearest ``theta_ref`` (MATH.md section 1).

    Returns a copy of ``a`` with theta moved by a multiple of pi/2 (and s1, s2 swapped for odd multiples),
    so that |theta - theta_ref| <= pi/4.
    """
    out = np.array(a, dtype=float, copy=True)
    out[THETA], out[S1], out[S2] = _nearest(float(out[THETA]), float(out[S1]), float(out[S2]), theta_ref)
    return out


def _nearest(theta: float, s1: float, s2: float, theta_ref: float) -> tuple[float, float, float]:
    """(theta, s1, s2) of ``nearest_representative``, on floats."""
    turns = (float(theta_ref) - theta) / (math.pi / 2)
    # the nearest whole number of quarter turns, ties to even (as np.round); NaN stays NaN
    k = float(round(turns)) if math.isfinite(turns) else float(np.round(turns))
    theta += k * math.pi / 2
    return (theta, s2, s1) if int(k) % 2 else (theta, s1, s2)


def rotation(theta: float) -> NDArray[np.float64]:
    """R(theta), the body frame of the ellipse (Eq. 6)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def rotated(c: float, s: float, b00: float, b01: float, b11: float) -> tuple[float, float, float]:
    """(xx, xy, yy) of R B R^T for the symmetric B = [[b00, b01], [b01, b11]] and R = [[c, -s], [s, c]];
    R^T B R with -s. On floats: the broadcast's 2 x 2 algebra costs a fraction of numpy's call overhead
    this way, and the result is exactly symmetric."""
    cc, ss, cs = c * c, s * s, c * s
    cross = 2.0 * cs * b01
    return cc * b00 - cross + ss * b11, cs * (b00 - b11) + (cc - ss) * b01, ss * b00 + cross + cc * b11


def covariance_entries(theta: float, s1: float, s2: float) -> tuple[float, float, float]:
    """(Sigma_xx, Sigma_xy, Sigma_yy) of Sigma = R(theta) diag(s1, s2) R(theta)^T, on floats."""
    return rotated(math.cos(theta), math.sin(theta), s1, 0.0, s2)


def to_covariance(a: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(mu, Sigma) with Sigma = R(theta) diag(s1, s2) R(theta)^T (MATH.md section 1)."""
    mu_x, mu_y, theta, s1, s2 = np.asarray(a, dtype=float).tolist()
    xx, xy, yy = covariance_entries(theta, s1, s2)
    return np.array([mu_x, mu_y]), np.array([[xx, xy], [xy, yy]])


def from_covariance(mu: ArrayLike, sigma: ArrayLike, theta_ref: float | None = None) -> NDArray[np.float64]:
    """The abstract state of (mu, Sigma) (Eqs. 5-7), its theta the description nearest ``theta_ref``.

    Without a reference, theta is the major axis (s1 >= s2), in (-pi/2, pi/2].
    """
    (sxx, sxy), (_, syy) = np.asarray(sigma, dtype=float).tolist()
    theta0 = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    mean = 0.5 * (sxx + syy)
    radius = math.hypot(0.5 * (sxx - syy), sxy)
    mu = np.asarray(mu)
    theta, s1, s2 = theta0, mean + radius, mean - radius
    if theta_ref is not None:
        theta, s1, s2 = _nearest(theta, s1, s2, theta_ref)
    return np.array([mu[0], mu[1], theta, s1, s2], dtype=np.float64)


def abstract_error(a: ArrayLike, a_des: ArrayLike) -> NDArray[np.float64]:
    """a - a_des measured on the ellipse: a_des is first replaced by its description nearest a's theta.

    Returns (d_mu_x, d_mu_y, d_theta, d_s1, d_s2) with d_theta in (-pi/4, pi/4]. Works on (5,) or (T, 5).
    """
    a = np.asarray(a, dtype=np.float64)
    a_des = np.asarray(a_des, dtype=np.float64)
    a2: NDArray[np.float64] = np.atleast_2d(a)
    d2: NDArray[np.float64] = np.atleast_2d(a_des)
    d2 = np.broadcast_to(d2, a2.shape).copy()
    k = np.round((a2[:, THETA] - d2[:, THETA]) / (np.pi / 2))
    d2[:, THETA] += k * np.pi / 2
    odd = np.abs(np.fmod(k, 2.0)) == 1.0  # k is whole; NaN (an unknown state) is not odd
    d2[odd, S1], d2[odd, S2] = d2[odd, S2], d2[odd, S1].copy()
    err = a2 - d2
    err[:, THETA] = wrap_half_pi(err[:, THETA])
    return err.reshape(a.shape) if a.ndim == 1 and a_des.ndim == 1 else err
