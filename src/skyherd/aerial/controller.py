"""The aerial robot's abstract controller (Eq. 20) and the speed bound it respects.

Two forms, the same broadcast (a, a_dot):

* ``abstract`` (the paper's Eq. 20): a_dot = a_dot_des + K (a_des - a), where a_des is first replaced by its
  description nearest the estimate's theta, so the theta error lies in (-pi/4, pi/4] and targets with
  s1 < s2 are as reachable as any other (MATH.md section 1).
* ``covariance`` (MATH.md section 2): mu_dot = mu_dot_des + k_mu (mu_des - mu) and
  Sigma_dot = Sigma_dot_des + k_s (Sigma_des - Sigma). No angle and no choice of description enters: the
  ellipse moves along a straight line in covariance space, through s1 = s2 as through any other shape.
  The command is then written as a_dot in the broadcast's frame, which reproduces Sigma_dot exactly.

Either command is then scaled down as a whole, if needed, so that no robot is asked for more than
``speed_limit``: the aerial robot bounds the fastest robot's speed from the abstract state alone, since
every robot's velocity is mu_dot + A (q_i - mu) and the team lies within ``extent_sigmas`` standard
deviations of its mean along each axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Annotated, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ConfigDict, Field

from skyherd.abstraction.ellipse import S1, S2, THETA, abstract_error, covariance_entries, rotated
from skyherd.abstraction.field import field_matrix_entries, sigma_dot_entries
from skyherd.errors import ScenarioError, ShapeCommandError
from skyherd.model.diffdrive import SCARAB, DiffDrive

ControllerForm = Literal["abstract", "covariance"]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


@dataclass(frozen=True)
class ControllerConfig:
    """Gains K = diag(k_mu, k_mu, k_theta, k_s, k_s), the form, the speed bound, and the form in which every
    ground robot evaluates the field (``law``; the scenario's ``[controller]`` section).

    ``speed_limit``: the largest speed asked of any robot (m/s); ``"auto"`` is the robot's
    ``reference_speed_max`` (resolved by ``resolved(robot_speed)``), None no bound.
    """

    __pydantic_config__: ClassVar[ConfigDict] = ConfigDict(extra="forbid", allow_inf_nan=False)

    k_mu: Positive = 2.0
    k_theta: Positive = 2.0
    k_s: Positive = 2.0
    form: ControllerForm = "covariance"
    law: Literal["lyapunov", "eq11"] = "lyapunov"
    speed_limit: Positive | Literal["auto"] | None = "auto"
    extent_sigmas: Positive = 2.5

    def __post_init__(self) -> None:
        for name in ("k_mu", "k_theta", "k_s", "extent_sigmas"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ScenarioError(
                    f"controller.{name} must be a positive number (K positive definite), got {value!r}"
                )
        if self.form not in ("abstract", "covariance"):
            raise ScenarioError(f"controller.form must be 'abstract' or 'covariance', got {self.form!r}")

    def resolved(self, robot_speed: float) -> ControllerConfig:
        """This config with ``speed_limit = "auto"`` replaced by ``robot_speed``."""
        return replace(self, speed_limit=robot_speed) if self.speed_limit == "auto" else self

    @property
    def gains(self) -> NDArray[np.float64]:
        return np.array([self.k_mu, self.k_mu, self.k_theta, self.k_s, self.k_s])


def fastest_robot_speed(a: ArrayLike, a_dot: ArrayLike, extent_sigmas: float) -> float:
    """An upper bound of max_i |u~_i| for robots within ``extent_sigmas`` standard deviations.

    |mu_dot + A d| <= |mu_dot| + ||A R diag(k sqrt(s1), k sqrt(s2))||_2 over the ellipse
    {d = R diag(k sqrt s1, k sqrt s2) z, |z| <= 1}.
    """
    a = np.asarray(a, dtype=float)
    mu_x_dot, mu_y_dot, m00, m01, m11 = field_matrix_entries(a, a_dot)
    _, _, theta, s1, s2 = a.tolist()
    c, s = math.cos(theta), math.sin(theta)
    k1, k2 = extent_sigmas * math.sqrt(max(s1, 0.0)), extent_sigmas * math.sqrt(max(s2, 0.0))
    # B = A R diag(k1, k2), entry by entry
    b = (
        (m00 * c + m01 * s) * k1,
        (m01 * c - m00 * s) * k2,
        (m01 * c + m11 * s) * k1,
        (m11 * c - m01 * s) * k2,
    )
    return math.hypot(mu_x_dot, mu_y_dot) + spectral_norm_2x2(*b)


def spectral_norm_2x2(b00: float, b01: float, b10: float, b11: float) -> float:
    """||B||_2, the largest singular value of [[b00, b01], [b10, b11]], in closed form: the mean of
    |(b00 + b11, b10 - b01)| and |(b00 - b11, b10 + b01)| (a sum of two non-negative terms, so no
    cancellation). A matrix that is not finite goes to ``np.linalg.svd``, which refuses it."""
    if not all(map(math.isfinite, (b00, b01, b10, b11))):
        return float(np.linalg.svd(np.array([[b00, b01], [b10, b11]]), compute_uv=False).max())
    return 0.5 * (math.hypot(b00 + b11, b10 - b01) + math.hypot(b00 - b11, b10 + b01))


def covariance_to_a_dot(
    a: NDArray[np.float64], mu_dot: ArrayLike, sig_dot: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Write (mu_dot, Sigma_dot) as a_dot in the frame of ``a``; returns (a, a_dot).

    s1_dot and s2_dot are the diagonal of Sigma_dot in the ellipse's frame and theta_dot its off-diagonal
    over (s1 - s2). On an exactly circular team every direction is a principal axis, so ``a`` is re-described
    along the eigenvectors of Sigma_dot, where the off-diagonal vanishes and theta_dot = 0.
    """
    (xx, xy), (_, yy) = np.asarray(sig_dot, dtype=float).tolist()
    return _in_frame(np.asarray(a, dtype=float), mu_dot, xx, xy, yy)


def _in_frame(
    a: NDArray[np.float64], mu_dot: ArrayLike, xx: float, xy: float, yy: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``covariance_to_a_dot`` for Sigma_dot = [[xx, xy], [xy, yy]], on floats."""
    a = a.copy()
    _, _, theta, s1, s2 = a.tolist()
    if s1 == s2:
        _, vec = np.linalg.eigh(np.array([[xx, xy], [xy, yy]]))
        a[THETA] = theta = float(np.arctan2(vec[1, 1], vec[0, 1]))
    b00, b01, b11 = rotated(math.cos(theta), -math.sin(theta), xx, xy, yy)  # R^T Sigma_dot R
    mu_x_dot, mu_y_dot = np.asarray(mu_dot, dtype=float).tolist()
    theta_dot = b01 / (s1 - s2) if s1 != s2 else 0.0
    return a, np.array([mu_x_dot, mu_y_dot, theta_dot, b00, b11])


class AbstractController:
    """Eq. 20 (or its covariance form): (a_est, a_des, a_dot_des) -> (a, a_dot) to broadcast."""

    def __init__(self, config: ControllerConfig | None = None, robot: DiffDrive = SCARAB) -> None:
        self.config = (config or ControllerConfig()).resolved(robot.reference_speed_max)

    def command(
        self, a_est: ArrayLike, a_des: ArrayLike, a_dot_des: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The broadcast pair (a, a_dot). ``a`` is a_est, re-described only on an exactly circular team."""
        cfg = self.config
        a_est = np.asarray(a_est, dtype=float)
        a_des = np.asarray(a_des, dtype=float)
        a_dot_des = np.asarray(a_dot_des, dtype=float)
        if a_des[S1] <= 0 or a_des[S2] <= 0:
            raise ShapeCommandError(
                f"commanded shape must be positive, got s1 = {a_des[S1]:g}, s2 = {a_des[S2]:g}"
            )
        if cfg.form == "abstract":
            a_out = a_est
            a_dot = a_dot_des - cfg.gains * abstract_error(a_est, a_des)
            # a_dot_des belongs to a_des's own description; if the error swapped s1 and s2, swap it too.
            k = np.round((a_est[THETA] - a_des[THETA]) / (np.pi / 2))
            if int(k) % 2:
                a_dot[S1] += a_dot_des[S2] - a_dot_des[S1]
                a_dot[S2] += a_dot_des[S1] - a_dot_des[S2]
        else:
            mu, mu_des, mu_dot_des = a_est[:2].tolist(), a_des[:2].tolist(), a_dot_des[:2].tolist()
            mu_dot = [d + cfg.k_mu * (g - m) for m, g, d in zip(mu, mu_des, mu_dot_des, strict=True)]
            # Sigma_dot_des + k_s (Sigma_des - Sigma), entry by entry
            des = covariance_entries(*a_des[2:].tolist())
            est = covariance_entries(*a_est[2:].tolist())
            rate = sigma_dot_entries(a_des, a_dot_des)
            xx, xy, yy = (r + cfg.k_s * (d - e) for r, d, e in zip(rate, des, est, strict=True))
            a_out, a_dot = _in_frame(a_est, mu_dot, xx, xy, yy)
        if isinstance(cfg.speed_limit, float | int):
            fastest = fastest_robot_speed(a_out, a_dot, cfg.extent_sigmas)
            if fastest > cfg.speed_limit:
                a_dot = a_dot * (cfg.speed_limit / fastest)
        return a_out, a_dot
