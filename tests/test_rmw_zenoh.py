"""skyherd's ROS 2 publication as rmw_zenoh (Zenoh 1.x: Jazzy, Kilted, Rolling) expects it, each piece
compared with something skyherd did not write:

* the 33-byte attachment with Zenoh's own serializer (``zenoh.ext.z_serialize``) and a hand ``struct.pack``;
* the data key and the liveliness tokens with the literal examples of rmw_zenoh's ``docs/design.md``;
* the CDR of TwistStamped / Twist with ``rclpy.serialization`` and the type hashes with the installed
  geometry_msgs (its type-description JSON, its C type support, and REP 2011's sha256 recomputed);
* team names with rclpy's own name validators, the command line's answer to a bad one;
* on loopback only, a real Zenoh subscriber receiving the sample with its attachment and the tokens.

What no test here can show: that a running rmw_zenoh node accepts the samples (rmw_zenoh_cpp cannot be
installed here); docs/runtime.md says so.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from skyherd.errors import ConfigurationError, MessageError, SkyherdError, TransportError
from skyherd.transport import cdr
from skyherd.transport import rmw_zenoh as rz
from skyherd.transport.ros2_topics import Topics, base_frame
from skyherd.transport.zenoh_bus import Keys

GID = bytes.fromhex("00112233445566778899aabbccddeeff")
INT64_MAX, INT64_MIN = 2**63 - 1, -(2**63)
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
NAN, INF = float("nan"), float("inf")


# -- (a) the attachment ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("seq", "stamp", "gid"),
    [
        (0, 1_700_000_000_123_456_789, GID),
        (1, 0, bytes(16)),
        (INT64_MAX, INT64_MIN, bytes(range(255, 239, -1))),
        (-1, 42, b"\x80" * 16),
    ],
)
def test_attachment_is_zenoh_serialisation_of_rmw_zenohs_fields(seq, stamp, gid):
    """rmw_zenoh serialises int64 seq, int64 source timestamp, std::array<uint8_t, 16> GID with zenoh-cpp's
    Serializer (design.md, "Publishers"); Zenoh's Python serializer of the same types must give the same
    33 bytes as skyherd, and so must the layout written out by hand."""
    zenoh = pytest.importorskip("zenoh")
    from zenoh.ext import Int64, UInt8, z_deserialize, z_serialize

    ours = rz.attachment(seq, stamp, gid)
    # a C++ std::array<uint8_t, 16> is a Zenoh sequence: its length (LEB128) then 16 uint8
    theirs = z_serialize((Int64(seq), Int64(stamp), [UInt8(b) for b in gid])).to_bytes()
    by_hand = struct.pack("<q", seq) + struct.pack("<q", stamp) + bytes([16]) + gid
    assert len(ours) == rz.ATTACHMENT_SIZE == 33
    assert ours == theirs == by_hand
    assert z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(ours)) == (seq, stamp, list(gid))
    assert rz.parse_attachment(ours) == (seq, stamp, gid)


def test_attachment_refuses_what_rmw_zenoh_could_not_read():
    with pytest.raises(MessageError, match="16 bytes, got 15"):
        rz.attachment(0, 0, GID[:15])
    with pytest.raises(MessageError, match="16 bytes, got 17"):
        rz.attachment(0, 0, GID + b"\x00")
    for bad in (NAN, INF, -INF, 1.5):
        with pytest.raises(MessageError, match="source timestamp"):
            rz.attachment(0, bad, GID)  # type: ignore[arg-type]
        with pytest.raises(MessageError, match="sequence number"):
            rz.attachment(bad, 0, GID)  # type: ignore[arg-type]
    with pytest.raises(MessageError, match="int64"):
        rz.attachment(INT64_MAX + 1, 0, GID)
    good = rz.attachment(3, 4, GID)
    with pytest.raises(MessageError, match="33 bytes"):
        rz.parse_attachment(good[:-1])
    with pytest.raises(MessageError, match="length byte is 15"):
        rz.parse_attachment(good[:16] + b"\x0f" + good[17:])


def test_gid_is_deterministic_and_distinct_per_entity_and_session():
    a = rz.entity_gid("61842c932b06f23be8f2f4cee79f3f9c", 1)
    assert a == rz.entity_gid("61842c932b06f23be8f2f4cee79f3f9c", 1) and len(a) == 16
    assert a != rz.entity_gid("61842c932b06f23be8f2f4cee79f3f9c", 2)
    assert a != rz.entity_gid("61842c932b06f23be8f2f4cee79f3f9d", 1)
    assert (
        a
        == hashlib.blake2b(
            b"61842c932b06f23be8f2f4cee79f3f9c/1", digest_size=16, person=b"skyherd-rmw-gid"
        ).digest()
    )


# -- (b) keys and tokens against design.md's examples -------------------------------------------------------
def test_data_keys_equal_the_design_documents_examples():
    # design.md, "Topic and Service name mapping to Zenoh key expressions", "Examples using the
    # demo_nodes_cpp package": the `chatter` topic, the same with namespace /robot1, add_two_ints in domain 2
    string = "std_msgs::msg::dds_::String_"
    assert rz.data_key("/chatter", 0, string, STRING_HASH) == f"0/chatter/{string}/{STRING_HASH}"
    assert (
        rz.data_key("/robot1/chatter", 0, string, STRING_HASH)
        == "0/robot1/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert (
        rz.data_key("/add_two_ints", 2, "example_interfaces::srv::dds_::AddTwoInts_", ADD_TWO_INTS_HASH)
        == "2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/"
        "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
    )
    for bad in ("chatter", "/chatter/", "/my-team/x", "/a//b"):
        with pytest.raises(ConfigurationError):
            rz.data_key(bad, 0, string, STRING_HASH)
    with pytest.raises(ConfigurationError, match="type hash"):
        rz.data_key("/chatter", 0, string, "RIHS01_abc")
    with pytest.raises(ConfigurationError, match="DDS type name"):
        rz.data_key("/chatter", 0, "std_msgs/msg/String", STRING_HASH)


def test_token_keys_equal_the_design_documents_examples():
    # design.md, "Graph Cache", "Examples using the demo_nodes_cpp package". The text says "with
    # ROS_DOMAIN_ID=0 by default" but every example key carries domain 2: we rebuild the keys as printed.
    # The `listener` node:
    assert (
        rz.node_token_key(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
        == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    )
    # The `talker` node's publisher on `chatter` (keep last 7: demo_nodes_cpp's talker):
    assert rz.publisher_token_key(
        2,
        "8b20917502ee955ac4476e0266340d5c",
        0,
        10,
        "/",
        "talker",
        "/chatter",
        "std_msgs::msg::dds_::String_",
        STRING_HASH,
        rz.Qos(depth=7),
    ) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
    )
    # The `listener` node's subscription's QoS chunk (reliable, keep last 10) is "::,10:,:,:,,":
    assert rz.Qos(depth=10).key() == "::,10:,:,:,,"


def test_qos_chunk_follows_qos_to_keyexpr():
    # rmw_zenoh's defaults (reliable, volatile, keep last, depth 42) are left empty; others are the rmw enums
    assert rz.Qos(depth=42).key() == rz.Qos(depth=0).key() == "::,:,:,:,,"
    assert rz.Qos(reliable=False, depth=1).key() == "2::,1:,:,:,,"
    assert rz.Qos(transient_local=True, keep_all=True, depth=5).key() == ":1:2,5:,:,:,,"
    with pytest.raises(ConfigurationError):
        rz.Qos(depth=-1)


def test_skyherds_own_tokens_mangle_namespace_and_topic():
    zid = "61842c932b06f23be8f2f4cee79f3f9c"
    topic = Topics("skyherd").cmd_vel(3)
    assert (
        rz.node_token_key(0, zid, 0, "/skyherd", "robot_3") == f"@ros2_lv/0/{zid}/0/0/NN/%/%skyherd/robot_3"
    )
    assert rz.publisher_token_key(
        0, zid, 0, 1, "/skyherd", "robot_3", topic, cdr.TWIST_STAMPED_TYPE, cdr.TWIST_STAMPED_HASH
    ) == (
        f"@ros2_lv/0/{zid}/0/1/MP/%/%skyherd/robot_3/%skyherd%robot_3%cmd_vel/"
        "geometry_msgs::msg::dds_::TwistStamped_/"
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64/::,10:,:,:,,"
    )
    for ns, name in (("skyherd", "robot_3"), ("/my-team", "robot_3"), ("/skyherd", "a/b"), ("/x", "2d")):
        with pytest.raises(ConfigurationError):
            rz.node_token_key(0, zid, 0, ns, name)
    with pytest.raises(ConfigurationError, match="session id"):
        rz.node_token_key(0, "XYZ", 0, "/", "n")


# -- (c) CDR against rclpy's serializer --------------------------------------------------------------------
def _rclpy_twist_stamped(sec, nanosec, frame, lin, ang):
    pytest.importorskip("rclpy")
    geometry_msgs = pytest.importorskip("geometry_msgs.msg")
    msg = geometry_msgs.TwistStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = lin
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = ang
    return msg


CASES = [
    (3, 5, "abc", (0.25, 0.0, 0.0), (0.0, 0.0, -1.5)),  # 12 + 4 bytes: no padding before the twist
    (0, 0, "", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    (2**31 - 1, 999_999_999, "robot_1/base_link", (1e-300, -2.0, 3.5), (4.0, -5e300, 6.25)),
    (-7, 1, "world", (-0.0, 1.0, 2.0), (3.0, 4.0, 5.0)),
    (12, 480_000_000, base_frame(12), (0.3, 0.0, 0.0), (0.0, 0.0, 0.7)),
]


@pytest.mark.parametrize(("sec", "nanosec", "frame", "lin", "ang"), CASES)
def test_twist_stamped_cdr_equals_rclpys_serialisation(sec, nanosec, frame, lin, ang):
    """Byte for byte, except the alignment padding before the twist: rclpy (Fast CDR) leaves whatever was
    in its buffer there, skyherd writes zeros. The padding is where the layout puts it and nowhere else."""
    from rclpy.serialization import deserialize_message, serialize_message

    msg = _rclpy_twist_stamped(sec, nanosec, frame, lin, ang)
    theirs = serialize_message(msg)
    ours = cdr.encode_twist_stamped(sec, nanosec, frame, lin, ang)
    assert len(ours) == len(theirs)
    end_of_frame = 16 + len(frame.encode()) + 1
    pad = -(end_of_frame - 4) % 8
    assert ours[end_of_frame : end_of_frame + pad] == bytes(pad)
    assert ours[:end_of_frame] == theirs[:end_of_frame]
    assert ours[end_of_frame + pad :] == theirs[end_of_frame + pad :]
    if pad == 0:
        assert ours == theirs
    back = deserialize_message(ours, type(msg))
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (sec, nanosec, frame)
    got = [back.twist.linear.x, back.twist.linear.y, back.twist.linear.z]
    got += [back.twist.angular.x, back.twist.angular.y, back.twist.angular.z]
    assert [struct.pack("<d", v) for v in got] == [struct.pack("<d", v) for v in (*lin, *ang)]
    assert cdr.decode_twist_stamped(theirs) == (sec, nanosec, frame, lin, ang)  # and we read rclpy's


def test_plain_twist_cdr_equals_rclpys_serialisation():
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import Twist
    from rclpy.serialization import deserialize_message, serialize_message

    msg = Twist()
    msg.linear.x, msg.angular.z, msg.linear.z = 0.25, -1.5, 7.0
    assert cdr.encode_twist((0.25, 0.0, 7.0), (0.0, 0.0, -1.5)) == serialize_message(msg)
    back = deserialize_message(cdr.encode_twist((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), Twist)
    assert (back.linear.x, back.linear.y, back.linear.z, back.angular.z) == (1.0, 2.0, 3.0, 6.0)


def test_cmd_vel_is_the_stamped_command_in_the_body_frame():
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message

    raw = cdr.encode_cmd_vel(12.48, base_frame(4), 0.3, -0.7)
    back = deserialize_message(raw, TwistStamped)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (12, 480_000_000)
    assert back.header.frame_id == "robot_4/base_link"
    assert (back.twist.linear.x, back.twist.angular.z, back.twist.linear.y) == (0.3, -0.7, 0.0)


def _typesupport_hash(cls) -> str:
    """The RIHS of a message type from its C type support: ``get_type_hash_func`` of the
    ``rosidl_message_type_support_t`` in the Python module's ``_TYPE_SUPPORT`` capsule."""
    import ctypes

    type(cls).__import_type_support__()
    capsule = type(cls)._TYPE_SUPPORT
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype, api.PyCapsule_GetName.argtypes = ctypes.c_char_p, [ctypes.py_object]
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    ptr = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))

    class TypeSupport(ctypes.Structure):
        _fields_ = [(n, ctypes.c_void_p) for n in ("identifier", "data", "func", "hash", "desc", "sources")]

    class Hash(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint8), ("value", ctypes.c_uint8 * 32)]

    get_hash = ctypes.CFUNCTYPE(ctypes.POINTER(Hash), ctypes.c_void_p)(TypeSupport.from_address(ptr).hash)
    h = get_hash(ptr).contents
    return f"RIHS{h.version:02d}_{bytes(h.value).hex()}"


def _ament_prefixes() -> list[str]:
    return [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _rep2011_hash(description: dict) -> str:
    """REP 2011's RIHS01: sha256 of the type description without default values, as compact JSON."""

    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if k != "default_value"}
        return [strip(x) for x in o] if isinstance(o, list) else o

    text = json.dumps(strip(description), ensure_ascii=True, allow_nan=False, separators=(", ", ": "))
    return "RIHS01_" + hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize(
    ("name", "hash_"), [("TwistStamped", cdr.TWIST_STAMPED_HASH), ("Twist", cdr.TWIST_HASH)]
)
def test_type_hashes_are_the_installed_geometry_msgs(name, hash_):
    pytest.importorskip("rclpy")
    import geometry_msgs.msg

    # the wheels install share/ under the environment's prefix (AMENT_PREFIX_PATH is not set in a venv)
    found = [p / "share" / "geometry_msgs" / "msg" for p in (Path(sys.prefix), *map(Path, _ament_prefixes()))]
    found = [p for p in found if (p / f"{name}.json").is_file()]
    assert found, "geometry_msgs' type description JSON is not installed"
    data = json.loads((found[0] / f"{name}.json").read_text())
    assert data["type_hashes"][0] == {"type_name": f"geometry_msgs/msg/{name}", "hash_string": hash_}
    assert _typesupport_hash(getattr(geometry_msgs.msg, name)) == hash_
    assert _rep2011_hash(data["type_description_msg"]) == hash_


def test_ros_topic_key_defaults_to_twist_stamped():
    key = cdr.ros_topic_key(cdr.cmd_vel_topic("skyherd", 3))
    assert key == (
        "0/skyherd/robot_3/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
    )
    assert cdr.ros_topic_key("/cmd_vel", 7, cdr.TWIST_TYPE, cdr.TWIST_HASH) == (
        "7/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )


# -- (d) NaN and inf ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [NAN, INF, -INF])
@pytest.mark.parametrize("index", range(6))
def test_every_encoder_refuses_non_finite_values_naming_the_field(bad, index):
    values = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    values[index] = bad
    lin, ang = tuple(values[:3]), tuple(values[3:])
    field = ("linear", "angular")[index // 3] + "." + "xyz"[index % 3]
    with pytest.raises(MessageError, match=rf"Twist: {field} is "):
        cdr.encode_twist(lin, ang)
    with pytest.raises(MessageError, match=rf"TwistStamped: {field} is "):
        cdr.encode_twist_stamped(1, 2, "world", lin, ang)


@pytest.mark.parametrize("bad", [NAN, INF, -INF])
def test_the_robots_command_and_its_stamp_refuse_non_finite_values(bad):
    with pytest.raises(MessageError, match=r"twist\.linear\.x"):
        cdr.encode_cmd_vel(1.0, "robot_0/base_link", bad, 0.0)
    with pytest.raises(MessageError, match=r"twist\.angular\.z"):
        cdr.encode_cmd_vel(1.0, "robot_0/base_link", 0.0, bad)
    with pytest.raises(MessageError, match=r"header\.stamp"):
        cdr.encode_cmd_vel(bad, "robot_0/base_link", 0.0, 0.0)
    with pytest.raises(MessageError, match="source timestamp"):
        rz.attachment(0, bad, GID)  # type: ignore[arg-type]


def test_twist_stamped_refuses_a_bad_header():
    for sec, nanosec in ((2**31, 0), (0, 10**9), (0, -1), (1.0, 0)):
        with pytest.raises(MessageError, match=r"header\.stamp"):
            cdr.encode_twist_stamped(sec, nanosec, "world", (0, 0, 0), (0, 0, 0))  # type: ignore[arg-type]
    with pytest.raises(MessageError, match="NUL"):
        cdr.encode_twist_stamped(0, 0, "a\x00b", (0, 0, 0), (0, 0, 0))
    good = cdr.encode_twist_stamped(0, 0, "world", (0, 0, 0), (0, 0, 0))
    for bad in (good[:-1], good + b"\x00", b"\x00\x00" + good[2:]):
        with pytest.raises(MessageError):
            cdr.decode_twist_stamped(bad)


# -- (e) team names ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("team", "error", "why"),
    [
        ("my-team", ConfigurationError, "character other than letters, digits, '_'"),
        ("2fleet", ConfigurationError, "starts with a digit"),
        ("a//b", TransportError, "one key chunk"),
        ("a b", TransportError, "one key chunk"),
        ("", TransportError, "one key chunk"),
    ],
)
def test_bad_team_names_are_refused_by_keys(team, error, why):
    with pytest.raises(error, match=why):
        Keys(team)


@pytest.mark.parametrize(
    ("team", "why"),
    [("my-team", "'my-team' has a character other than"), ("2fleet", "'2fleet' starts with a digit")],
)
def test_the_command_line_refuses_a_bad_team_in_one_line(team, why):
    from skyherd.cli import cli, processes  # noqa: F401  (registers the commands)

    result = CliRunner().invoke(cli, ["robot", "waypoints", "--id", "0", "--team", team])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: team name: ROS 2 namespace") and why in lines[0]
    assert "Traceback" not in result.output


@pytest.mark.parametrize("team", ["skyherd", "team_1", "T", "_x", "fleet2"])
def test_the_names_skyherd_makes_pass_rclpys_validators(team):
    pytest.importorskip("rclpy")
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name

    keys, topics = Keys(team), Topics(team)
    assert validate_namespace(f"/{keys.team}")
    names = [topics.cmd_vel(0), topics.odom(17), topics.neighbours(3), topics.detections, topics.broadcast]
    names += [topics.estimate, topics.desired, topics.aerial_pose, topics.clock, cdr.cmd_vel_topic(team, 9)]
    for name in names:
        assert validate_full_topic_name(name), name
    assert validate_node_name("robot_12")


def test_rclpy_refuses_what_keys_refuses():
    """The other direction: the names Keys refuses are refused by rclpy too (no stricter rule invented)."""
    pytest.importorskip("rclpy")
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name

    for team in ("my-team", "2fleet", "a//b"):
        with pytest.raises(InvalidTopicNameException):
            validate_full_topic_name(f"/{team}/robot_0/cmd_vel")


# -- (f) ROS_DOMAIN_ID -------------------------------------------------------------------------------------
def test_domain_id_reads_ros_domain_id():
    assert rz.domain_id({}) == 0
    assert rz.domain_id({"ROS_DOMAIN_ID": ""}) == 0
    assert rz.domain_id({"ROS_DOMAIN_ID": " 7 "}) == 7
    assert rz.domain_id({"ROS_DOMAIN_ID": "232"}) == 232
    for bad, why in (
        ("233", "out of range"),
        ("-1", "out of range"),
        ("abc", "not an integer"),
        ("1.5", "integer"),
    ):
        with pytest.raises(ConfigurationError, match=rf"ROS_DOMAIN_ID.*{why}.*0\.\.232"):
            rz.domain_id({"ROS_DOMAIN_ID": bad})


def _session(port: int | None = None, connect: int | None = None):
    pytest.importorskip("zenoh")
    from skyherd.transport.zenoh_bus import ZenohConfig, loopback, open_session

    return open_session(
        ZenohConfig(
            listen=(loopback(port),) if port else (),
            connect=(loopback(connect),) if connect else (),
        )
    )


def test_ros_domain_id_is_in_the_data_key_and_the_tokens(monkeypatch):
    from skyherd.transport.zenoh_bus import close_quietly

    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    session = _session()
    try:
        pub = rz.RosPublisher(
            session,
            "/unit/robot_0/cmd_vel",
            cdr.TWIST_STAMPED_TYPE,
            cdr.TWIST_STAMPED_HASH,
            "/unit",
            "robot_0",
        )
        try:
            zid = str(session.info.zid())
            assert pub.key == cdr.ros_topic_key("/unit/robot_0/cmd_vel", 42)
            assert pub.key.startswith("42/unit/robot_0/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/")
            assert pub.node_token_key == f"@ros2_lv/42/{zid}/0/0/NN/%/%unit/robot_0"
            assert pub.publisher_token_key.startswith(
                f"@ros2_lv/42/{zid}/0/1/MP/%/%unit/robot_0/%unit%robot_0"
            )
            assert pub.gid == rz.entity_gid(zid, 1)
        finally:
            pub.undeclare()
        monkeypatch.setenv("ROS_DOMAIN_ID", "300")
        with pytest.raises(ConfigurationError, match="ROS_DOMAIN_ID 300 is out of range"):
            rz.RosPublisher(session, "/unit/x", cdr.TWIST_TYPE, cdr.TWIST_HASH, "/unit", "n")
    finally:
        close_quietly(session)


def test_a_robot_process_with_a_bad_ros_domain_id_stops_before_opening_a_port(monkeypatch):
    pytest.importorskip("zenoh")
    import skyherd.runtime.robot as robot_mod
    from skyherd.cli.processes import resolve_scenario
    from skyherd.runtime.common import StopFlag
    from skyherd.transport.zenoh_bus import ZenohConfig

    opened = []
    monkeypatch.setattr(robot_mod, "open_session", opened.append)
    monkeypatch.setenv("ROS_DOMAIN_ID", "robots")
    with pytest.raises(SkyherdError, match="ROS_DOMAIN_ID='robots' is not an integer"):
        robot_mod.RobotNode(
            resolve_scenario("waypoints"),
            robot_mod.RobotOptions(robot_id=0),
            ZenohConfig(),
            Keys("unit"),
            StopFlag(),
        )
    assert opened == []


# -- (g) live, on loopback --------------------------------------------------------------------------------
class _Events:
    def __init__(self) -> None:
        self.items: list = []
        self.cond = threading.Condition()

    def add(self, item) -> None:
        with self.cond:
            self.items.append(item)
            self.cond.notify_all()

    def wait(self, pred, timeout: float = 10.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: pred(self.items), timeout)


def test_live_sample_carries_the_attachment_and_the_tokens_come_and_go(monkeypatch):
    """A subscriber session and a publisher session on 127.0.0.1 (multicast and gossip scouting off):
    the subscriber sees the NN and MP tokens, samples on the data key with 33-byte attachments whose
    sequence numbers count up from 0 with this publisher's GID and a wall-clock source time, and the tokens
    go away when the publisher is undeclared."""
    zenoh = pytest.importorskip("zenoh")
    from skyherd.transport.zenoh_bus import close_quietly, free_port

    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    port = free_port()
    listener = _session(port=port)
    talker = None
    tokens, samples = _Events(), _Events()
    token_sub = listener.liveliness().declare_subscriber(
        "@ros2_lv/7/**", lambda s: tokens.add((str(s.key_expr), s.kind == zenoh.SampleKind.PUT)), history=True
    )
    topic = Topics("unit").cmd_vel(5)
    key = cdr.ros_topic_key(topic, 7)
    data_sub = listener.declare_subscriber(
        key,
        lambda s: samples.add(
            (str(s.key_expr), s.payload.to_bytes(), None if s.attachment is None else s.attachment.to_bytes())
        ),
    )
    try:
        talker = _session(connect=port)
        pub = rz.RosPublisher(
            talker,
            topic,
            cdr.TWIST_STAMPED_TYPE,
            cdr.TWIST_STAMPED_HASH,
            "/unit",
            "robot_5",
            qos=rz.Qos(depth=10),
        )
        want = {pub.node_token_key, pub.publisher_token_key}
        assert tokens.wait(lambda items: want <= {k for k, up in items if up})
        assert pub.publisher_token_key.endswith(
            "/%unit%robot_5%cmd_vel/" + key.split("/", 4)[4] + "/::,10:,:,:,,"
        )
        payload = cdr.encode_cmd_vel(2.5, base_frame(5), 0.4, -0.2)
        before = time.time_ns()
        sent = []
        deadline = time.monotonic() + 10
        while not samples.items and time.monotonic() < deadline:  # until the subscription has reached us
            sent.append(pub.put(payload))
            samples.wait(bool, 0.05)
        for _ in range(3):
            sent.append(pub.put(payload))
        last = len(sent) - 1
        assert samples.wait(lambda items: rz.parse_attachment(items[-1][2] or b"").seq == last)
        after = time.time_ns()
        assert [a.seq for a in sent] == list(range(len(sent)))
        got_key, got_payload, got_att = samples.items[-1]
        assert got_key == key and got_payload == payload
        assert got_att is not None and len(got_att) == 33
        att = rz.parse_attachment(got_att)
        assert att.gid == pub.gid == rz.entity_gid(str(talker.info.zid()), 1)
        assert before <= att.source_timestamp_ns <= after
        assert att.seq == last and len(samples.items) >= 4
        seqs = [rz.parse_attachment(a).seq for _, _, a in samples.items]
        assert seqs == list(range(seqs[0], len(sent)))  # in order, none lost once the route is up
        decoded = cdr.decode_twist_stamped(got_payload)
        assert decoded == (2, 500_000_000, "robot_5/base_link", (0.4, 0.0, 0.0), (0.0, 0.0, -0.2))
        pub.undeclare()
        assert tokens.wait(lambda items: want <= {k for k, up in items if not up})
    finally:
        close_quietly(data_sub, token_sub, talker, listener)


def test_robot_node_counts_non_finite_commands_and_keeps_its_wheels(monkeypatch):
    """A command whose v is NaN goes out as Wheels exactly as before, never on the ROS key, and is counted."""
    pytest.importorskip("zenoh")
    import skyherd.runtime.robot as robot_mod
    from skyherd.cli.processes import resolve_scenario
    from skyherd.runtime.common import StopFlag
    from skyherd.transport.messages import Pose, Wheels
    from skyherd.transport.zenoh_bus import ZenohConfig

    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    node = robot_mod.RobotNode(
        resolve_scenario("waypoints"),
        robot_mod.RobotOptions(robot_id=0),
        ZenohConfig(),
        Keys("unit"),
        StopFlag(),
    )
    try:
        assert node.ros_pub is not None
        wheels, ros = [], []
        monkeypatch.setattr(node, "pub", type("P", (), {"put": lambda self, b: wheels.append(b)})())
        real_put = node.ros_pub.put
        monkeypatch.setattr(node.ros_pub, "put", lambda b: ros.append(real_put(b)))
        pose = Pose(stamp=1.0, step=50, robot=0, q=np.array([0.3, -0.2]), heading=np.array([1.0, 0.0]))
        with node.cond:
            node._publish(pose)
        assert len(wheels) == 1 and len(ros) == 1 and ros[0].seq == 0
        monkeypatch.setattr(robot_mod, "wheels_to_unicycle", lambda *a: (math.nan, 0.0))
        with node.cond:
            node._publish(pose)
        assert len(wheels) == 2 and len(ros) == 1
        first, second = Wheels.from_bytes(wheels[0]), Wheels.from_bytes(wheels[1])
        assert (first.left, first.right, first.flags) == (second.left, second.right, second.flags)
        stats = node.stats()
        assert stats["ros_refused"] == 1 and stats["ros_published"] == 1
    finally:
        node.close()
