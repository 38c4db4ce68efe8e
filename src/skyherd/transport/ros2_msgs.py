"""skyherd's values as ROS 2 stock messages and back (rclpy's generated message classes), following the field
mapping of ``skyherd.transport.ros2_topics``. Every encoder refuses non-finite values (``MessageError``):
NaN or inf never reach a robot base. Needs ``skyherd[ros2]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyherd.errors import ConfigurationError, MessageError
from skyherd.transport.broadcast import Broadcast
from skyherd.transport.ros2_topics import (
    BROADCAST_NAMES,
    WORLD_FRAME,
    base_frame,
    ellipse_covariance,
    quaternion_yaw,
    stamp_parts,
    yaw_quaternion,
)

try:
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import (
        Point,
        Pose,
        PoseArray,
        PoseStamped,
        PoseWithCovarianceStamped,
        Quaternion,
        TwistStamped,
    )
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
except ImportError:  # pragma: no cover - depends on the install
    raise ConfigurationError(
        "the ROS 2 transport needs rclpy and the stock messages: pip install 'skyherd[ros2]'"
    ) from None

Array = NDArray[np.float64]


def _finite(what: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise MessageError(f"{what}: non-finite value (NaN or inf) refused, got {values}")


def time_msg(t: float) -> Any:
    sec, nanosec = stamp_parts(t)
    return Time(sec=sec, nanosec=nanosec)


def seconds(stamp: Any) -> float:
    """A builtin_interfaces/Time in seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def clock(t: float) -> Any:
    return Clock(clock=time_msg(t))


def _pose(x: float, y: float, yaw: float) -> Any:
    qx, qy, qz, qw = yaw_quaternion(yaw)
    return Pose(position=Point(x=x, y=y, z=0.0), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def odometry(
    t: float, robot_id: int, pose: Sequence[float] | Array, v: float = 0.0, omega: float = 0.0
) -> Any:
    """nav_msgs/Odometry of a robot's axle pose (x, y, heading) and body twist (v, omega)."""
    x, y, th = (float(p) for p in pose)
    _finite(f"odom of robot {robot_id}", x, y, th, v, omega)
    msg = Odometry()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = base_frame(robot_id)
    msg.pose.pose = _pose(x, y, th)
    msg.twist.twist.linear.x = float(v)
    msg.twist.twist.angular.z = float(omega)
    return msg


def pose_of(msg: Any) -> tuple[float, Array]:
    """(time, (x, y, heading)) of an Odometry."""
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    return seconds(msg.header.stamp), np.array([p.x, p.y, quaternion_yaw(o.x, o.y, o.z, o.w)])


def pose_array(t: float, xy: Array, heading: Array | None = None) -> Any:
    """geometry_msgs/PoseArray of positions (K, 2), with headings (K,) or identity orientations."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(xy)) or (heading is not None and not np.all(np.isfinite(heading))):
        raise MessageError("pose array: non-finite value (NaN or inf) refused")
    msg = PoseArray()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = WORLD_FRAME
    yaws = np.zeros(xy.shape[0]) if heading is None else np.asarray(heading, dtype=float)
    msg.poses = [_pose(float(x), float(y), float(h)) for (x, y), h in zip(xy, yaws, strict=True)]
    return msg


def poses_of(msg: Any) -> tuple[float, Array, Array]:
    """(time, positions (K, 2), headings (K,)) of a PoseArray."""
    k = len(msg.poses)
    xy, yaw = np.empty((k, 2)), np.empty(k)
    for i, p in enumerate(msg.poses):
        xy[i] = p.position.x, p.position.y
        o = p.orientation
        yaw[i] = quaternion_yaw(o.x, o.y, o.z, o.w)
    return seconds(msg.header.stamp), xy, yaw


def twist_stamped(t: float, robot_id: int, v: float, omega: float) -> Any:
    """geometry_msgs/TwistStamped: v (m/s) and omega (rad/s) in the robot's body frame."""
    _finite(f"cmd_vel of robot {robot_id}", v, omega)
    msg = TwistStamped()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = base_frame(robot_id)
    msg.twist.linear.x = float(v)
    msg.twist.angular.z = float(omega)
    return msg


def broadcast_msg(b: Broadcast) -> Any:
    """sensor_msgs/JointState carrying the broadcast: position = a, velocity = a_dot (constant size)."""
    _finite("broadcast", b.stamp, *b.a, *b.a_dot)
    msg = JointState()
    msg.header.stamp = time_msg(b.stamp)
    msg.header.frame_id = WORLD_FRAME
    msg.name = list(BROADCAST_NAMES)
    msg.position = [float(v) for v in b.a]
    msg.velocity = [float(v) for v in b.a_dot]
    return msg


def broadcast_of(msg: Any, seq: int = 0) -> Broadcast:
    """The Broadcast a JointState carries; anything else on the topic is a MessageError."""
    if list(msg.name) != list(BROADCAST_NAMES) or len(msg.position) != 5 or len(msg.velocity) != 5:
        raise MessageError(f"not a skyherd broadcast: names {list(msg.name)}")
    a, a_dot = np.array(msg.position, dtype=float), np.array(msg.velocity, dtype=float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(a_dot))):
        raise MessageError("broadcast carries non-finite values")
    return Broadcast(stamp=seconds(msg.header.stamp), a=a, a_dot=a_dot, seq=seq)


def ellipse(t: float, a: Sequence[float] | Array) -> Any:
    """geometry_msgs/PoseWithCovarianceStamped of an abstract state: mean, yaw theta, Sigma (x-y block)."""
    vals = [float(v) for v in a]
    _finite("team ellipse", *vals)
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = WORLD_FRAME
    msg.pose.pose = _pose(vals[0], vals[1], vals[2])
    msg.pose.covariance = ellipse_covariance(vals)
    return msg


def pose_stamped(t: float, position: Sequence[float] | Array) -> Any:
    """geometry_msgs/PoseStamped of the aerial robot's position (x, y, z)."""
    x, y, z = (float(v) for v in position)
    _finite("aerial pose", x, y, z)
    msg = PoseStamped()
    msg.header.stamp = time_msg(t)
    msg.header.frame_id = WORLD_FRAME
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    msg.pose.orientation.w = 1.0
    return msg
