"""What the camera sees: the ground robots' top markers, rendered into a synthetic image and detected again.

Every ground robot carries two discs on its top, in two colours the camera separates (two image planes):
a *centre* disc over the axle and a smaller *nose* disc ``nose_distance`` ahead of it along the heading. The
nose is what lets the aerial robot recover the heading and so the reference point P_i = axle + L h_i
(Fig. 1(a), Eq. 3), which no marker sits on.

Rendering (OpenCV): each disc is a 16-gon on the marker plane, projected through the pinhole and filled
with anti-aliasing at 1/16 pixel precision (``cv2.fillPoly``, one call per plane for the whole team), then
sensor noise is added: Gaussian grey-level noise, drawn once into a larger bank of which every frame takes a
randomly placed window (cheap, and a different noise pattern every frame).

Detection (OpenCV): threshold, connected components, and an intensity-weighted centroid of each component
(sub-pixel), all vectorised over the foreground pixels. Components that touch the image border are cut by it
and flagged, so that a half-seen marker never biases a centroid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.aerial.perception.camera import CameraConfig, CameraPose, project
from skyherd.errors import CameraError, SkyherdError

Array = NDArray[np.float64]

SHIFT = 4
"""Fractional bits of the polygon vertices handed to OpenCV (1/16 pixel)."""
VERTICES = 16
_PAD = 64


def opencv() -> Any:
    """The cv2 module, or a clear error naming the extra that installs it."""
    try:
        import cv2
    except ImportError:
        raise SkyherdError(
            "the camera estimator needs OpenCV: pip install 'skyherd[camera]' (opencv-python-headless)"
        ) from None
    return cv2


@dataclass(frozen=True)
class MarkerConfig:
    """The markers on every ground robot's top (m). ``height`` is the plane they lie in (the SCARAB is
    22.2 cm tall); back-projection intersects rays with that plane, not with the floor."""

    height: float = 0.222
    centre_radius: float = 0.04
    nose_radius: float = 0.025
    nose_distance: float = 0.09

    def __post_init__(self) -> None:
        for name in ("centre_radius", "nose_radius", "nose_distance"):
            if not getattr(self, name) > 0:
                raise CameraError(f"markers.{name} must be positive, got {getattr(self, name)!r}")
        if not self.height >= 0:
            raise CameraError(f"markers.height must be at least 0 (the floor), got {self.height!r}")


@dataclass(frozen=True)
class SensorConfig:
    """Grey levels of the image sensor: floor ``background``, markers ``background + contrast``, additive
    Gaussian noise of standard deviation ``noise``; detection threshold halfway unless given."""

    background: float = 20.0
    contrast: float = 200.0
    noise: float = 4.0
    threshold: float | None = None

    def __post_init__(self) -> None:
        if not (0 <= self.background and self.contrast > 0 and self.background + self.contrast <= 255):
            raise CameraError(
                "sensor levels must satisfy 0 <= background and background + contrast <= 255 with "
                f"contrast > 0 (got background {self.background!r}, contrast {self.contrast!r})"
            )
        if not self.noise >= 0:
            raise CameraError(f"sensor.noise must be at least 0, got {self.noise!r}")
        thr = self.level
        if not (self.background < thr < self.background + self.contrast):
            raise CameraError(f"sensor.threshold {thr!r} must lie between the floor and the marker levels")

    @property
    def level(self) -> float:
        return self.background + 0.5 * self.contrast if self.threshold is None else float(self.threshold)


def marker_centres(axle: ArrayLike, heading: ArrayLike, markers: MarkerConfig) -> tuple[Array, Array]:
    """Centre and nose disc centres (N, 2) of robots with axle centres ``axle`` and heading unit vectors."""
    axle = np.asarray(axle, dtype=float)
    return axle, axle + markers.nose_distance * np.asarray(heading, dtype=float)


GAP = 2
"""Blank rows between the two planes in the renderer's buffer, so that one labelling pass serves both."""


class MarkerRenderer:
    """Draws the markers of the whole team into a (2, height, width) uint8 frame: centre plane, nose plane.

    The two planes are views of one buffer, stacked with ``GAP`` blank rows between them (``stacked``), which
    ``detect_frame`` labels in one pass."""

    def __init__(
        self, camera: CameraConfig, markers: MarkerConfig, sensor: SensorConfig, rng: np.random.Generator
    ) -> None:
        self.camera, self.markers, self.sensor = camera, markers, sensor
        self.rng = rng
        self._cv2 = opencv()
        ang = np.linspace(0.0, 2 * np.pi, VERTICES, endpoint=False)
        self._circle = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(VERTICES)])
        shape = (2, camera.height + _PAD, camera.width + _PAD)
        bank = (
            rng.normal(sensor.background, sensor.noise, size=shape)
            if sensor.noise > 0
            else np.full(shape, sensor.background)
        )
        self._bank = np.clip(np.rint(bank), 0, 255).astype(np.uint8)
        h, w = camera.height, camera.width
        self.stacked = np.zeros((2 * h + GAP, w), dtype=np.uint8)
        self._frame = np.lib.stride_tricks.as_strided(
            self.stacked, shape=(2, h, w), strides=((h + GAP) * w, w, 1), writeable=True
        )

    def _polygons(self, pose: CameraPose, centres: Array, radius: float) -> list[NDArray[np.int32]]:
        n = centres.shape[0]
        pts = np.empty((n, VERTICES, 3))
        pts[:, :, :2] = centres[:, None, :]
        pts[:, :, 2] = self.markers.height
        pts += radius * self._circle
        uv, front = project(self.camera, pose, pts)
        keep = front.all(axis=1)
        # far outside the frame is clipped by OpenCV; bound it only so that it fits in int32 at 1/16 px
        fixed = np.rint(np.clip(uv[keep], -1e6, 1e6) * (1 << SHIFT)).astype(np.int32)
        return list(fixed)

    def render(self, pose: CameraPose, axle: ArrayLike, heading: ArrayLike) -> NDArray[np.uint8]:
        """The frame seen from ``pose`` ({W}) of robots at ``axle`` (N, 2) heading ``heading`` (N, 2).

        The returned array is a view of ``stacked``, reused by the next call."""
        cv2 = self._cv2
        centre, nose = marker_centres(axle, heading, self.markers)
        frame = self._frame
        self.stacked[...] = 0
        level = round(self.sensor.contrast)
        h, w = self.camera.height, self.camera.width
        oy, ox = self.rng.integers(0, _PAD + 1, size=(2, 2))
        for plane, (pos, radius) in enumerate(
            ((centre, self.markers.centre_radius), (nose, self.markers.nose_radius))
        ):
            view = frame[plane]
            polys = self._polygons(pose, pos, radius)
            if polys:
                cv2.fillPoly(view, polys, level, lineType=cv2.LINE_AA, shift=SHIFT)
            window = self._bank[plane, oy[plane] : oy[plane] + h, ox[plane] : ox[plane] + w]
            cv2.add(view, window, dst=view)
        return frame


@dataclass(frozen=True)
class Blobs:
    """Detected components of one image plane: sub-pixel centroids (M, 2), pixel areas, summed weights
    and whether each touches the image border."""

    uv: Array
    area: NDArray[np.int64]
    mass: Array
    cut: NDArray[np.bool_]

    @property
    def count(self) -> int:
        return int(self.uv.shape[0])


EMPTY = Blobs(np.empty((0, 2)), np.empty(0, dtype=np.int64), np.empty(0), np.empty(0, dtype=bool))


def _components(
    img: NDArray[np.uint8], threshold: float, min_area: int, planes: tuple[tuple[int, int], ...]
) -> list[Blobs]:
    """Label ``img`` once and split its components among the row ranges ``planes``."""
    cv2 = opencv()
    thr = float(threshold)
    _, mask = cv2.threshold(img, thr, 255, cv2.THRESH_BINARY)
    found = cv2.findNonZero(mask)
    if found is None:
        return [EMPTY] * len(planes)
    pts = found.reshape(-1, 2)
    x, y = pts[:, 0], pts[:, 1]
    # label only the box that holds the foreground (the team rarely fills the frame)
    x0, y0 = int(x.min()), int(y[0])
    x1, y1 = int(x.max()) + 1, int(y[-1]) + 1
    n, labels = cv2.connectedComponents(mask[y0:y1, x0:x1], connectivity=8, ltype=cv2.CV_32S)
    lab = labels[y - y0, x - x0]
    wgt = img[y, x].astype(np.float64) - thr
    w = img.shape[1]
    border = (x == 0) | (x == w - 1)
    for r0, r1 in planes:
        border |= (y == r0) | (y == r1 - 1)
    area = np.bincount(lab, minlength=n)[1:]
    # weighted, bincount returns float64; numpy's stub says intp whatever the weights
    mass = cast(Array, np.bincount(lab, wgt, minlength=n)[1:])
    sx = np.bincount(lab, wgt * x, minlength=n)[1:]
    sy = np.bincount(lab, wgt * y, minlength=n)[1:]
    cut = np.bincount(lab, border, minlength=n)[1:] > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = np.column_stack([sx, sy]) / mass[:, None]
    keep = area >= min_area
    out = []
    for r0, r1 in planes:
        sel = keep & (uv[:, 1] >= r0 - 0.5) & (uv[:, 1] < r1 - 0.5)
        out.append(Blobs(uv=uv[sel] - [0.0, r0], area=area[sel], mass=mass[sel], cut=cut[sel]))
    return out


def detect(plane: NDArray[np.uint8], threshold: float, min_area: int = 2) -> Blobs:
    """Components of ``plane`` above ``threshold`` and their centroids weighted by intensity - threshold.

    Pixel centres are at integer coordinates (OpenCV's convention), matching ``camera.project``.
    """
    return _components(plane, threshold, min_area, ((0, plane.shape[0]),))[0]


def detect_frame(renderer: MarkerRenderer, threshold: float, min_area: int = 2) -> tuple[Blobs, Blobs]:
    """``detect`` on both planes of the renderer's last frame, in one labelling pass: (centres, noses)."""
    h = renderer.camera.height
    centres, noses = _components(renderer.stacked, threshold, min_area, ((0, h), (h + GAP, 2 * h + GAP)))
    return centres, noses
