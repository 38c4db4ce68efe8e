"""The altitude policy of Section IV-C: z_des "a function of the abstract state and the intrinsic parameters
of the camera", chosen so that the whole ellipse, with a margin, stays in view.

For a camera looking down from height z onto markers at height h, a point at horizontal offset x from the
camera's axis images inside the frame when |x| <= (z - h) tan_x, with tan_x = (half width - border) / fx (the
same along y). The team lies within k standard deviations of its mean (k = ``extent_sigmas``); along a
unit image axis e that reaches k sqrt(e^T Sigma e) from mu. With d the mean's offset from the camera's axis
(the aerial robot lags the team), the lowest altitude that keeps the ellipse and a margin m in view is

    z_fit(a) = h + max over the two image axes of (|d . e| + k sqrt(e^T Sigma e) + m) / tan_e,

clamped to [z_min, z_max]. Two cases the formula cannot see are handled by climbing: when markers are cut by
the image border or fewer than three robots are seen (part of the team is outside the view, so the
estimated ellipse is too small), z_des is at least ``climb`` times the current altitude; before the first
estimate the aerial robot climbs to z_max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.ellipse import to_covariance
from skyherd.aerial.perception.camera import CameraConfig
from skyherd.errors import SkyherdError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class AltitudeConfig:
    extent_sigmas: float = 2.5
    margin: float = 0.3
    """Metres kept clear around the ellipse (robot bodies, the aerial robot's lag)."""
    border: int = 8
    """Pixels kept clear at the image border."""
    z_min: float = 1.0
    z_max: float = 30.0
    climb: float = 1.3

    def __post_init__(self) -> None:
        if not (self.extent_sigmas > 0 and self.margin >= 0 and self.border >= 0):
            raise SkyherdError("altitude: extent_sigmas must be positive, margin and border at least 0")
        if not 0 < self.z_min < self.z_max:
            raise SkyherdError(f"altitude: need 0 < z_min < z_max, got {self.z_min!r}, {self.z_max!r}")
        if not self.climb > 1:
            raise SkyherdError(f"altitude.climb must be above 1, got {self.climb!r}")


def fit_altitude(
    a: ArrayLike,
    camera: CameraConfig,
    config: AltitudeConfig,
    marker_height: float,
    camera_xy: ArrayLike,
    yaw: float,
) -> float:
    """z_fit(a) above: the lowest altitude that keeps the k-sigma ellipse of ``a`` and the margin in view."""
    mu, sigma = to_covariance(a)
    c, s = np.cos(yaw), np.sin(yaw)
    axes = np.array(
        [[c, s], [s, -c]]
    )  # image x and image y on the ground, in {W} (camera.BASE turned by yaw)
    d = axes @ (mu - np.asarray(camera_xy, dtype=float))
    reach = config.extent_sigmas * np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", axes, sigma, axes), 0.0))
    cx, cy = camera.principal
    half = np.array([min(cx + 0.5, camera.width - 0.5 - cx), min(cy + 0.5, camera.height - 0.5 - cy)])
    tan = np.maximum(half - config.border, 1.0) / np.array([camera.fx, camera.fy])
    z = marker_height + float(np.max((np.abs(d) + reach + config.margin) / tan))
    return float(np.clip(z, config.z_min, config.z_max))


class AltitudePolicy:
    """z_des from the current estimate, what the camera reported, and the aerial robot's state."""

    def __init__(self, camera: CameraConfig, config: AltitudeConfig, marker_height: float) -> None:
        self.camera, self.config, self.marker_height = camera, config, marker_height

    def z_des(self, a: ArrayLike, n_seen: int, n_cut: int, position: ArrayLike, yaw: float) -> float:
        cfg = self.config
        a = np.asarray(a, dtype=float)
        pos = np.asarray(position, dtype=float)
        if not np.all(np.isfinite(a)):
            return cfg.z_max
        z = fit_altitude(a, self.camera, cfg, self.marker_height, pos[:2], yaw)
        if n_cut > 0 or n_seen < 3:
            z = max(z, min(cfg.z_max, max(float(pos[2]), cfg.z_min) * cfg.climb))
        return z
