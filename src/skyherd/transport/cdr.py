"""A robot's wheel command as a ROS 2 ``geometry_msgs/msg/Twist``, CDR-encoded, on rmw_zenoh's key form.

ROS 2 over Zenoh (rmw_zenoh) publishes a topic on the key expression
``<domain id>/<topic without its leading slash>/<DDS type name>/<type hash>`` and serialises the
message as CDR: a 4-byte encapsulation header (representation identifier 0x0001 = CDR little-endian,
big-endian on the wire as 00 01, then two option bytes 00 00), then the fields in order, each aligned to
its own size relative to the end of the header. A Twist is two Vector3 (linear, angular) of three
float64 each, so the payload is 4 + 48 = 52 bytes:

========  =======  ================================
offset    type     field
========  =======  ================================
0         2 u8     representation id 00 01 (CDR_LE)
2         2 u8     options 00 00
4         f64      linear.x  = v, m/s
12        f64      linear.y  = 0
20        f64      linear.z  = 0
28        f64      angular.x = 0
36        f64      angular.y = 0
44        f64      angular.z = omega, rad/s
========  =======  ================================

For a differential drive, v and omega follow from the wheel speeds (``wheels_to_unicycle``).
"""

from __future__ import annotations

import struct

from skyherd.errors import ConfigurationError, MessageError

CDR_LE = b"\x00\x01\x00\x00"
TWIST_TYPE = "geometry_msgs::msg::dds_::Twist_"
TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
"""The ROS 2 type hash of geometry_msgs/msg/Twist (REP 2011), as rmw_zenoh puts it in the key."""

_TWIST = struct.Struct("<6d")
TWIST_SIZE = len(CDR_LE) + _TWIST.size


def encode_twist(linear: tuple[float, float, float], angular: tuple[float, float, float]) -> bytes:
    """CDR little-endian ``Twist``: header, then linear (x, y, z) and angular (x, y, z)."""
    return CDR_LE + _TWIST.pack(*linear, *angular)


def decode_twist(data: bytes) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(linear, angular) from a CDR ``Twist``; little- and big-endian encapsulations are both read."""
    if len(data) != TWIST_SIZE:
        raise MessageError(f"a CDR Twist is {TWIST_SIZE} bytes, got {len(data)}")
    rep = bytes(data[:2])
    if rep == b"\x00\x01":
        vals = _TWIST.unpack_from(data, 4)
    elif rep == b"\x00\x00":
        vals = struct.unpack_from(">6d", data, 4)
    else:
        raise MessageError(f"not a plain CDR encapsulation (representation id {rep.hex()})")
    return (vals[0], vals[1], vals[2]), (vals[3], vals[4], vals[5])


def ros_topic_key(
    topic: str, domain_id: int = 0, type_name: str = TWIST_TYPE, type_hash: str = TWIST_HASH
) -> str:
    """rmw_zenoh's key expression of a topic: ``0/ns/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_...``."""
    if not topic.startswith("/"):
        raise ConfigurationError(f"a ROS 2 topic name is fully qualified (starts with '/'), got {topic!r}")
    return f"{domain_id}/{topic.strip('/')}/{type_name}/{type_hash}"


def cmd_vel_topic(team: str, robot: int) -> str:
    """The ROS 2 topic a robot's command goes to: ``/<team>/robot_<id>/cmd_vel``."""
    return f"/{team}/robot_{robot}/cmd_vel"
