"""From detected markers to the abstract state: in the aerial robot's frame first, then in the world's
(Section III-C.1, Fig. 1(b)).

Markers are back-projected onto their plane in {A}; each robot's heading is the direction from its centre
disc to its nose disc, and its reference point is P_i = centre + L h_i (Eq. 3's offset). The abstract state
of those points (Eqs. 5-8, the covariance form of MATH.md section 1) is computed in {A} and moved to {W}
with the aerial robot's estimated pose: mu_W = R(psi) mu_A + p_A, theta_W = theta_A + psi, s unchanged,
which is exact because phi commutes with rigid motions.

What a camera gets wrong is handled here and counted:

* a component touching the image border is cut by it: dropped (``n_cut``), never averaged in;
* a component k times the area of one marker is k robots whose discs touch: it counts k times at its
  centroid (``n_merged`` robots), which keeps the mean right when their headings are alike and shrinks the
  spread by at most their separation;
* a centre disc with no nose within reach (the nose cut off, or merged) cannot be corrected by L: its axle
  point is used (``n_unpaired``), a bias of at most L on that robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from skyherd.abstraction.ellipse import from_covariance
from skyherd.abstraction.phi import DEGENERATE_RATIO
from skyherd.aerial.perception.camera import CameraConfig, CameraPose, back_project
from skyherd.aerial.perception.markers import Blobs, MarkerConfig

Array = NDArray[np.float64]

AA_GROWTH = 0.5
"""Pixels by which a rendered disc's thresholded radius exceeds its true one."""


@dataclass(frozen=True)
class MarkerPoints:
    """Reference points recovered from one frame, in {A}, with their multiplicities, and the tallies."""

    points: Array
    weights: Array
    n_cut: int
    n_merged: int
    n_unpaired: int
    centres: Array
    """Back-projected centre discs (M, 2) in {A} (all kept components)."""

    @property
    def n_seen(self) -> int:
        total: float = self.weights.sum()
        return round(total)


def robots_per_blob(
    blobs: Blobs, camera: CameraConfig, pose: CameraPose, markers: MarkerConfig, radius: float
) -> NDArray[np.int64]:
    """How many discs of ``radius`` each component holds, from its area against one disc's area at the
    plane's depth below the camera. The anti-aliased edge adds about half a pixel to a disc's radius above
    the threshold (``AA_GROWTH``)."""
    depth = max(pose.c[2] - markers.height, 1e-6)
    one = np.pi * (radius * np.sqrt(camera.fx * camera.fy) / depth + AA_GROWTH) ** 2
    count: NDArray[np.int64] = np.maximum(1, np.floor(blobs.area / max(one, 1e-9) + 0.3).astype(np.int64))
    return count


def _nearest(a: Array, b: Array, reach: float) -> tuple[Array, NDArray[np.int64]]:
    """For each point of ``a``, the distance to and index of the nearest point of ``b`` (inf beyond reach)."""
    if len(a) * len(b) <= 1 << 16:
        d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
        idx = d2.argmin(axis=1)
        return np.sqrt(d2[np.arange(len(a)), idx]), idx
    dist, idx = cKDTree(b).query(a, k=1, distance_upper_bound=reach)
    return dist, np.minimum(idx, len(b) - 1)


def points_from_markers(
    centres: Blobs, noses: Blobs, camera: CameraConfig, pose: CameraPose, markers: MarkerConfig, offset: float
) -> MarkerPoints:
    """Reference points in the frame of ``pose`` (normally {A}) from the two planes' components."""
    keep = ~centres.cut
    n_cut = int(np.count_nonzero(centres.cut))
    c_uv, n_uv = centres.uv[keep], noses.uv[~noses.cut]
    xy, ok = back_project(camera, pose, np.vstack([c_uv, n_uv]), markers.height)
    m = len(c_uv)
    mult = robots_per_blob(centres, camera, pose, markers, markers.centre_radius)[keep][ok[:m]]
    c_xy, n_xy = xy[:m][ok[:m]], xy[m:][ok[m:]]
    pts = c_xy.copy()
    single = mult == 1
    paired = np.zeros(len(c_xy), dtype=bool)
    if len(n_xy) and len(c_xy):
        reach = 1.5 * markers.nose_distance
        dist, idx = _nearest(c_xy, n_xy, reach)
        paired = single & (dist <= reach) & (dist > 0.5 * markers.nose_distance)
        vec = n_xy[idx[paired]] - c_xy[paired]
        pts[paired] += offset * vec / np.linalg.norm(vec, axis=1, keepdims=True)
    return MarkerPoints(
        points=pts,
        weights=mult.astype(float),
        n_cut=n_cut,
        n_merged=int(mult[~single].sum()),
        n_unpaired=int(np.count_nonzero(single & ~paired)),
        centres=c_xy,
    )


def weighted_statistics(points: ArrayLike, weights: ArrayLike | None = None) -> tuple[Array, Array] | None:
    """(mu, Sigma) of points counted ``weights`` times, Sigma normalised by (sum of weights - 1) as in
    Eq. 7; None for fewer than 3 robots or a team on a line."""
    p = np.asarray(points, dtype=float)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=float)
    total = w.sum()
    if len(p) == 0 or total < 3 or len(p) < 2:
        return None
    mu = (w @ p) / total
    d = p - mu
    sigma = (d.T * w) @ d / (total - 1)
    trace = sigma[0, 0] + sigma[1, 1]
    det = sigma[0, 0] * sigma[1, 1] - sigma[0, 1] ** 2
    if not (np.isfinite(trace) and trace > 0 and det > DEGENERATE_RATIO * trace**2):
        return None
    return mu, sigma


def to_world(a_local: ArrayLike, position_xy: ArrayLike, yaw: float) -> Array:
    """An abstract state in {A} expressed in {W}: rotate mu by psi and add p_A; theta + psi; s unchanged."""
    a = np.array(a_local, dtype=float)
    position_xy = np.asarray(position_xy)
    c, s = np.cos(yaw), np.sin(yaw)
    mx, my = a[0], a[1]
    a[0] = c * mx - s * my + position_xy[0]
    a[1] = s * mx + c * my + position_xy[1]
    a[2] += yaw
    return a


def local_state(points: ArrayLike, weights: ArrayLike | None = None) -> Array | None:
    """phi of the points (major axis first, theta in (-pi/2, pi/2]), or None if they give no ellipse."""
    stats = weighted_statistics(points, weights)
    return None if stats is None else from_covariance(*stats)
