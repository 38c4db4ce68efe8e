"""The aerial robot's eyes (Sections III-C.1, IV-B.2-3, IV-C, IV-D): the overhead tracker, the camera on the
aerial robot (pinhole model, marker rendering and detection, back-projection, the abstract state in the
aerial robot's frame moved to the world's), the ellipse filter, and the altitude policy."""

from __future__ import annotations

from skyherd.aerial.perception.altitude import AltitudeConfig, AltitudePolicy, fit_altitude
from skyherd.aerial.perception.camera import CameraConfig, back_project, camera_pose, project
from skyherd.aerial.perception.estimators import CameraEstimator, TrackerEstimator
from skyherd.aerial.perception.filter import EllipseFilter, FilterConfig
from skyherd.aerial.perception.markers import MarkerConfig, SensorConfig
from skyherd.aerial.perception.tracker import TrackerConfig
from skyherd.errors import CameraError

__all__ = [
    "AltitudeConfig",
    "AltitudePolicy",
    "CameraConfig",
    "CameraError",
    "CameraEstimator",
    "EllipseFilter",
    "FilterConfig",
    "MarkerConfig",
    "SensorConfig",
    "TrackerConfig",
    "TrackerEstimator",
    "back_project",
    "camera_pose",
    "fit_altitude",
    "project",
]
