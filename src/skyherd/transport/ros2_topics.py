"""skyherd's ROS 2 interface: topic names, stock message types, QoS, and the mapping of skyherd's values
onto the messages' fields. No ROS 2 import here: the rclpy nodes (``skyherd.runtime.ros2``), the MCAP
export and the rmw_zenoh keys all read this one table.

Topics (``<ns>`` is the team's namespace, ``skyherd`` by default; frames follow REP 103 / REP 105: ``world``
is the fixed frame, ``robot_<i>/base_link`` a robot's body at its axle centre, x forward, z up):

====================================  =================================  ======  ==========================
topic                                 type (package/msg/Name)            from    QoS
====================================  =================================  ======  ==========================
``/<ns>/robot_<i>/odom``              ``nav_msgs Odometry``              world   reliable, keep last 10
``/<ns>/robot_<i>/neighbours``        ``geometry_msgs PoseArray``        world   reliable, keep last 10
``/<ns>/robot_<i>/cmd_vel``           ``geometry_msgs TwistStamped``     robot   reliable, keep last 10
``/<ns>/detections``                  ``geometry_msgs PoseArray``        world   reliable, keep last 10
``/<ns>/broadcast``                   ``sensor_msgs JointState``         aerial  reliable, keep last 1
``/<ns>/team/estimate``, ``desired``  ``geometry_msgs PoseWithCov...``   aerial  reliable, keep last 10
``/<ns>/aerial/pose``                 ``geometry_msgs PoseStamped``      aerial  reliable, keep last 10
``/clock``                            ``rosgraph_msgs Clock``            world   best effort, keep last 1
====================================  =================================  ======  ==========================

Field mapping:

* **broadcast** (``sensor_msgs/msg/JointState``, constant size for any team): ``header.stamp`` the broadcast's
  stamp, ``header.frame_id`` ``world``, ``name`` = ``BROADCAST_NAMES`` (mu_x, mu_y, theta, s1, s2),
  ``position`` = a, ``velocity`` = a_dot, ``effort`` empty. ``ros2 topic echo`` and Foxglove show the named
  numbers; Foxglove plots them.
* **odom**: the axle centre's pose (``pose.pose.position`` x, y; ``orientation`` the heading as a yaw
  quaternion) in ``world``, ``child_frame_id`` ``robot_<i>/base_link``, ``twist.twist`` (v, omega) in the
  body.
* **neighbours** / **detections**: ``poses`` of robots' axle centres with their headings, in ``world``. The
  detections carry no ids (sorted by x then y): the abstraction's anonymity. A robot's neighbour view is
  the reference points' positions it senses (orientation identity).
* **cmd_vel**: ``twist.linear.x`` = v (m/s), ``twist.angular.z`` = omega (rad/s), the base's units, in
  ``robot_<i>/base_link``.
* **team ellipses**: ``pose.pose.position`` = mu, ``orientation`` = theta as a yaw quaternion, and the 6 x 6
  covariance's x-y block = Sigma = R(theta) diag(s1, s2) R(theta)^T (RViz and Foxglove draw it).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from skyherd.errors import ConfigurationError

BROADCAST_NAMES = ("mu_x", "mu_y", "theta", "s1", "s2")
WORLD_FRAME = "world"

ODOMETRY = "nav_msgs/msg/Odometry"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST = "geometry_msgs/msg/Twist"
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CLOCK = "rosgraph_msgs/msg/Clock"

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def check_namespace(ns: str) -> str:
    """``ns`` as a ROS 2 namespace token (a team name): letters, digits and '_', not starting with a digit.

    Raises ``ConfigurationError`` naming what is wrong (ROS 2 would refuse the topic names it makes).
    """
    name = ns.strip("/")
    for token in name.split("/"):
        if not token:
            raise ConfigurationError(f"ROS 2 namespace {ns!r}: empty name or repeated '/'")
        if not _TOKEN.match(token):
            what = (
                "starts with a digit"
                if token[0].isdigit()
                else "has a character other than letters, digits, '_'"
            )
            raise ConfigurationError(
                f"ROS 2 namespace {ns!r}: {token!r} {what} (ROS 2 names allow [A-Za-z0-9_])"
            )
    return name


def check_topic(topic: str) -> str:
    """A fully qualified ROS 2 topic name, checked token by token like the namespace."""
    if not topic.startswith("/") or (topic.endswith("/") and topic != "/"):
        raise ConfigurationError(f"ROS 2 topic {topic!r} must start with '/' and not end with one")
    check_namespace(topic)
    return topic


@dataclass(frozen=True)
class Topics:
    """The topic names of one team, validated up front."""

    namespace: str = "skyherd"

    def __post_init__(self) -> None:
        object.__setattr__(self, "namespace", check_namespace(self.namespace))

    def robot(self, robot_id: int, leaf: str) -> str:
        if robot_id < 0:
            raise ConfigurationError(f"robot ids are non-negative, got {robot_id}")
        return f"/{self.namespace}/robot_{robot_id}/{leaf}"

    def odom(self, robot_id: int) -> str:
        return self.robot(robot_id, "odom")

    def neighbours(self, robot_id: int) -> str:
        return self.robot(robot_id, "neighbours")

    def cmd_vel(self, robot_id: int) -> str:
        return self.robot(robot_id, "cmd_vel")

    @property
    def detections(self) -> str:
        return f"/{self.namespace}/detections"

    @property
    def broadcast(self) -> str:
        return f"/{self.namespace}/broadcast"

    @property
    def estimate(self) -> str:
        return f"/{self.namespace}/team/estimate"

    @property
    def desired(self) -> str:
        return f"/{self.namespace}/team/desired"

    @property
    def aerial_pose(self) -> str:
        return f"/{self.namespace}/aerial/pose"

    clock = "/clock"


def base_frame(robot_id: int) -> str:
    """A robot's body frame (REP 105)."""
    return f"robot_{robot_id}/base_link"


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """The yaw of a quaternion (rotation about z; x and y are ignored, as for a planar robot)."""
    del x, y
    return 2.0 * math.atan2(z, w)


def ellipse_covariance(a: tuple[float, ...] | list[float]) -> list[float]:
    """The 6 x 6 row-major pose covariance: Sigma of the abstract state a in the x-y block, zero elsewhere."""
    theta, s1, s2 = float(a[2]), float(a[3]), float(a[4])
    c, s = math.cos(theta), math.sin(theta)
    sxx = c * c * s1 + s * s * s2
    syy = s * s * s1 + c * c * s2
    sxy = c * s * (s1 - s2)
    cov = [0.0] * 36
    cov[0], cov[1], cov[6], cov[7] = sxx, sxy, sxy, syy
    return cov


def stamp_parts(t: float) -> tuple[int, int]:
    """(sec, nanosec) of a time in seconds (builtin_interfaces/msg/Time); t must be finite and >= 0."""
    if not math.isfinite(t) or t < 0:
        raise ConfigurationError(f"a ROS 2 time must be finite and non-negative, got {t!r}")
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000
