"""The aerial robot's eyes (Sections III-C.1, IV-B.2-3, IV-C, IV-D): the overhead tracker, the camera on the
aerial robot (pinhole model, marker rendering and detection, back-projection, the abstract state in the
aerial robot's frame moved to the world's), the ellipse filter, and the altitude policy."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from skyherd.aerial.perception.altitude import AltitudeConfig, AltitudePolicy, fit_altitude
from skyherd.aerial.perception.camera import CameraConfig, CameraError, back_project, camera_pose, project
from skyherd.aerial.perception.estimators import CameraEstimator, TrackerEstimator
from skyherd.aerial.perception.filter import EllipseFilter, FilterConfig
from skyherd.aerial.perception.markers import MarkerConfig, SensorConfig
from skyherd.aerial.perception.tracker import TrackerConfig

if TYPE_CHECKING:
    from skyherd.ground.robot import DiffDrive
    from skyherd.sim.scenario import Scenario

RNG_STREAM = 4
"""Perception's random stream is seeded with (scenario seed, RNG_STREAM), apart from the start's."""


def make_perception_estimator(name: str, scenario: Scenario, robot: DiffDrive) -> Any:
    """The ``tracker`` or ``camera`` estimator configured by ``scenario.perception``."""
    p = scenario.perception
    rng = np.random.default_rng([scenario.seed, RNG_STREAM])
    if name == "tracker":
        return TrackerEstimator(p.tracker.build(), robot.offset, rng, p.filter.build())
    if name == "camera":
        return CameraEstimator(
            p.camera.build(),
            p.markers.build(),
            p.sensor.build(),
            p.pose_error.build(),
            robot.offset,
            rng,
            p.filter.build(),
            p.camera.rate,
        )
    raise ValueError(f"unknown perception estimator {name!r}")


def make_altitude_policy(scenario: Scenario) -> AltitudePolicy | None:
    """The fitting altitude policy if the scenario asks for it (``auto`` does with the camera), else None."""
    alt = scenario.perception.altitude
    if alt.mode == "fixed" or (alt.mode == "auto" and scenario.estimator != "camera"):
        return None
    return AltitudePolicy(scenario.perception.camera.build(), alt.build(), scenario.perception.markers.height)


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
    "make_altitude_policy",
    "make_perception_estimator",
    "project",
]
