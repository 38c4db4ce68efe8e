"""The low-pass filter on the estimated abstract state (Section IV-D: "a low-pass filter on the estimation of
the abstract state that removed large fluctuations of theta").

Filtering theta itself fails where the paper says it does: when s1 and s2 cross, the estimate's labels swap
(theta jumps by pi/2 and s1, s2 trade places), and a low-pass on theta turns that jump into a slow, wrong
rotation. This filter never sees theta: it runs on m = (mu_x, mu_y, Sigma_xx, Sigma_xy, Sigma_yy), in which
the ellipse moves continuously through a circle, and reads theta back out as the description nearest the
previous output (MATH.md section 1). So there are no pi/2 flips, and near s1 = s2 the ill-conditioned
eigenvector is computed from an averaged Sigma rather than averaged after the fact.

Two forms, both with memory ``tau`` seconds (discount theta = exp(-dt / tau) per update):

* ``first-order``: m <- m + (1 - theta) (z - m); lags a team moving at speed v by v tau.
* ``alpha-beta`` (default): the critically damped fading-memory filter with alpha = 1 - theta^2, beta =
  (1 - theta)^2; it also estimates m_dot, so a team moving at constant speed is followed without lag
  ("reasonable under the bounded velocity assumption"), and between measurements it predicts.

A measurement made of a different number of robots than the last (a robot entering or leaving the view, or
first seen by the tracker) is a step, not motion: the filter restarts from it rather than read the step as
a velocity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.ellipse import from_covariance, to_covariance
from skyherd.errors import SkyherdError

Array = NDArray[np.float64]
FilterKind = Literal["alpha-beta", "first-order", "none"]


@dataclass(frozen=True)
class FilterConfig:
    kind: FilterKind = "alpha-beta"
    tau: float = 0.15

    def __post_init__(self) -> None:
        if self.kind not in ("alpha-beta", "first-order", "none"):
            raise SkyherdError(f"filter.kind must be alpha-beta, first-order or none, got {self.kind!r}")
        if not self.tau > 0:
            raise SkyherdError(f"filter.tau must be a positive time in seconds, got {self.tau!r}")


def _to_m(a: Array) -> Array:
    mu, sig = to_covariance(a)
    return np.array([mu[0], mu[1], sig[0, 0], sig[0, 1], sig[1, 1]])


def _sigma(m: Array) -> Array:
    return np.array([[m[2], m[3]], [m[3], m[4]]])


def _positive(m: Array) -> bool:
    return bool(m[2] > 0 and m[4] > 0 and m[2] * m[4] - m[3] ** 2 > 0)


class EllipseFilter:
    """``update(t, a or None)`` -> the filtered a (5,), NaN until a first measurement arrives."""

    def __init__(self, config: FilterConfig | None = None) -> None:
        self.config = config or FilterConfig()
        self.m: Array | None = None
        self.rate = np.zeros(5)
        self.t: float | None = None
        self.theta_ref: float | None = None
        self.count: int | None = None

    def reset(self) -> None:
        self.m, self.t, self.theta_ref = None, None, None
        self.rate = np.zeros(5)

    def _out(self) -> Array:
        if self.m is None:
            return np.full(5, np.nan)
        a = from_covariance(self.m[:2], _sigma(self.m), self.theta_ref)
        self.theta_ref = float(a[2])
        return a

    def update(self, t: float, a_meas: ArrayLike | None, count: int | None = None) -> Array:
        """Advance to time t with a new measurement ``a_meas`` (any description of the ellipse) or none;
        ``count`` is how many robots the measurement is made of."""
        cfg = self.config
        restart = False
        if a_meas is not None:
            z = _to_m(np.asarray(a_meas, dtype=float))
            restart = count is not None and self.count is not None and count != self.count
            if count is not None:
                self.count = count
        if self.m is None or cfg.kind == "none" or restart:
            if a_meas is not None:
                self.m, self.t = z, t
                self.rate = np.zeros(5)
                if self.theta_ref is None:
                    self.theta_ref = float(np.asarray(a_meas)[2])
            return self._out()
        dt = max(t - (self.t if self.t is not None else t), 0.0)
        self.t = t
        disc = float(np.exp(-dt / cfg.tau)) if dt > 0 else 1.0
        if cfg.kind == "alpha-beta":
            pred = self.m + dt * self.rate
            if not _positive(pred):
                pred, self.rate = self.m.copy(), np.zeros(5)
            if a_meas is None:
                self.m = pred
                return self._out()
            if dt == 0:
                return self._out()
            resid = z - pred
            self.m = pred + (1.0 - disc**2) * resid
            self.rate = self.rate + ((1.0 - disc) ** 2 / dt) * resid
        else:
            if a_meas is None:
                return self._out()
            self.m = self.m + (1.0 - disc) * (z - self.m)
        if not _positive(self.m):
            self.m, self.rate = z, np.zeros(5)
        return self._out()
