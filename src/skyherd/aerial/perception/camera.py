"""The aerial robot's camera: a pinhole model on the aerial robot's pose (Sections III-C.1, IV-B.2).

Frames. {W} is the world; {A} is the aerial robot's frame: origin on the ground below it, z up, x along its
heading (yaw psi). The camera is mounted at ``mount_offset`` in {A}, looking straight down when its mount
angles are zero, with image x along the aerial robot's x and image y along its -y (so image rows grow
towards the aerial robot's right). A camera pose is (c, R): centre c and rotation R whose columns are the
camera's axes (image x, image y, optical axis), both expressed in the frame the pose is given in.

Pinhole: pixel (u, v) = (fx X/Z + cx, fy Y/Z + cy) for a point (X, Y, Z) in the camera frame, pixel centres at
integer coordinates (OpenCV's convention), so the image spans [-0.5, width - 0.5] x [-0.5, height - 0.5].
Back-projection intersects the pixel's ray with a horizontal plane z = h (the plane of the markers).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.errors import CameraError

Array = NDArray[np.float64]


BASE: Array = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
"""Columns: image x, image y and the optical axis of a camera looking straight down, in {A}."""


def rot_z(psi: float) -> Array:
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_rpy(roll: float, pitch: float, yaw: float = 0.0) -> Array:
    """R = Rz(yaw) Ry(pitch) Rx(roll)."""
    if roll == 0.0 and pitch == 0.0:
        return rot_z(yaw)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    r: Array = rot_z(yaw) @ ry @ rx
    return r


@dataclass(frozen=True)
class CameraConfig:
    """Intrinsics (pixels), resolution and mounting of the downward camera.

    ``cx``, ``cy`` default to the image centre. ``mount_rpy`` (rad) tilts the camera from straight down,
    in {A}; ``mount_offset`` (m) is the camera centre in {A} relative to the aerial robot's position.
    """

    width: int = 640
    height: int = 480
    fx: float = 200.0
    fy: float = 200.0
    cx: float | None = None
    cy: float | None = None
    mount_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (isinstance(self.width, (int, np.integer)) and isinstance(self.height, (int, np.integer))):
            raise CameraError(
                f"camera width and height must be whole pixels, got {self.width!r} x {self.height!r}"
            )
        if self.width < 16 or self.height < 16:
            raise CameraError(
                f"camera resolution {self.width} x {self.height} is too small (at least 16 x 16)"
            )
        for name in ("fx", "fy"):
            f = getattr(self, name)
            if not (np.isfinite(f) and f > 0):
                raise CameraError(f"camera {name} must be a positive focal length in pixels, got {f!r}")
        for name, value, size in (("cx", self.cx, self.width), ("cy", self.cy, self.height)):
            if value is not None and not (np.isfinite(value) and -0.5 <= value <= size - 0.5):
                raise CameraError(
                    f"camera {name} = {value!r} puts the principal point outside the image "
                    f"(0 .. {size - 1} px)"
                )
        roll, pitch, _ = self.mount_rpy
        if not all(np.isfinite(self.mount_rpy)) or not all(np.isfinite(self.mount_offset)):
            raise CameraError("camera mount_offset and mount_rpy must be finite numbers")
        tilt = np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0))
        if tilt >= np.radians(60):
            raise CameraError(
                f"camera mount tilts {np.degrees(tilt):.0f} degrees from straight down; a downward camera "
                "must stay within 60 degrees to see the ground under the aerial robot"
            )

    @property
    def principal(self) -> tuple[float, float]:
        cx = (self.width - 1) / 2 if self.cx is None else float(self.cx)
        cy = (self.height - 1) / 2 if self.cy is None else float(self.cy)
        return cx, cy

    @property
    def mount(self) -> Array:
        """Rotation of the camera in {A} (columns: image x, image y, optical axis)."""
        return rot_rpy(*self.mount_rpy) @ BASE

    def half_view(self) -> tuple[float, float]:
        """tan of the half field of view along image x and image y.

        Each is taken on the smaller side of the principal point.
        """
        cx, cy = self.principal
        return (
            min(cx + 0.5, self.width - 0.5 - cx) / self.fx,
            min(cy + 0.5, self.height - 0.5 - cy) / self.fy,
        )


@dataclass(frozen=True)
class CameraPose:
    """Camera centre ``c`` (3,) and rotation ``R`` (3, 3) in some frame ({W} or {A})."""

    c: Array
    R: Array


def camera_pose(
    config: CameraConfig, position: ArrayLike, yaw: float, tilt: tuple[float, float] = (0.0, 0.0)
) -> CameraPose:
    """The camera's pose in {W} for the aerial robot at ``position`` with heading ``yaw`` and attitude error
    ``tilt`` (roll, pitch) of its body."""
    body = rot_z(yaw) @ rot_rpy(tilt[0], tilt[1])
    c = np.asarray(position, dtype=float) + body @ np.asarray(config.mount_offset, dtype=float)
    return CameraPose(c=c, R=body @ config.mount)


def project(config: CameraConfig, pose: CameraPose, points: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
    """Pixels (M, 2) of 3-D points (M, 3) in the pose's frame, and which points are in front of the camera."""
    pts = np.asarray(points, dtype=float)
    cam = (pts - pose.c) @ pose.R
    depth = cam[..., 2]
    front = depth > 1e-9
    z = np.where(front, depth, 1.0)
    cx, cy = config.principal
    uv = np.stack([config.fx * cam[..., 0] / z + cx, config.fy * cam[..., 1] / z + cy], axis=-1)
    return uv, front


def back_project(
    config: CameraConfig, pose: CameraPose, pixels: ArrayLike, plane_z: float = 0.0
) -> tuple[Array, NDArray[np.bool_]]:
    """Points (M, 2) where the rays of ``pixels`` (M, 2) meet the plane z = ``plane_z``, and which rays do
    (rays parallel to the plane or meeting it behind the camera do not; their points are NaN)."""
    uv = np.asarray(pixels, dtype=float).reshape(-1, 2)
    cx, cy = config.principal
    rays = np.column_stack([(uv[:, 0] - cx) / config.fx, (uv[:, 1] - cy) / config.fy, np.ones(len(uv))])
    d = rays @ pose.R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (plane_z - pose.c[2]) / d[:, 2]
    ok = np.isfinite(lam) & (lam > 0)
    xy = pose.c[:2] + lam[:, None] * d[:, :2]
    xy[~ok] = np.nan
    return xy, ok


def in_image(config: CameraConfig, uv: ArrayLike, margin: float = 0.0) -> NDArray[np.bool_]:
    """Pixels inside the image, at least ``margin`` pixels from its border."""
    uv = np.asarray(uv, dtype=float)
    return (
        (uv[..., 0] >= margin - 0.5)
        & (uv[..., 0] <= config.width - 0.5 - margin)
        & (uv[..., 1] >= margin - 0.5)
        & (uv[..., 1] <= config.height - 0.5 - margin)
    )
