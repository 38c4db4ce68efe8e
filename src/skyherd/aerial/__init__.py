"""The aerial robot (Fig. 1(b)): it estimates the abstract state, follows the operator's desired
trajectory with the abstract controller (Eq. 20), broadcasts one constant-size message, and flies above
the team's mean (Eq. 4, Section IV-C). It never addresses a single ground robot."""

from skyherd.aerial.controller import AbstractController, ControllerConfig, fastest_robot_speed
from skyherd.aerial.estimator import Estimate, Estimator, Observation, TruthEstimator
from skyherd.aerial.flight import AerialRobot, FlightConfig
from skyherd.aerial.trajectory import Sinusoid, Trajectory, Waypoints

__all__ = [
    "AbstractController",
    "AerialRobot",
    "ControllerConfig",
    "Estimate",
    "Estimator",
    "FlightConfig",
    "Observation",
    "Sinusoid",
    "Trajectory",
    "TruthEstimator",
    "Waypoints",
    "fastest_robot_speed",
]
