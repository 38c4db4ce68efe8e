"""The runtime's wire formats: layouts byte by byte, round trips, rejection of anything else; the ROS 2
Twist against the CDR layout; the robot's decision under missing broadcasts; fault specs and outcomes."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from skyherd.errors import ScenarioError
from skyherd.ground.law import GroundConfig, extrapolate, robot_step
from skyherd.runtime.faults import JUNK, converged_mask, parse_fault, time_to_converge
from skyherd.runtime.robot import decide
from skyherd.sim.compose import ground_config
from skyherd.sim.scenario import load_scenario
from skyherd.transport import cdr, zenoh_bus
from skyherd.transport.broadcast import SIZE, Broadcast, MessageError
from skyherd.transport.messages import (
    AERIAL_SIZE,
    EXTRAPOLATED,
    STOPPED,
    WHEELS_SIZE,
    AerialState,
    ObservationMsg,
    Pose,
    Wheels,
)
from skyherd.transport.zenoh_bus import Keys, TransportError, ZenohConfig

finite = st.floats(-1e6, 1e6, allow_nan=False)


def test_broadcast_is_the_same_104_bytes_for_any_team():
    msg = Broadcast(stamp=1.5, a=[1, 2, 0.3, 2, 1], a_dot=[0.1, 0, 0, 0, 0], seq=7)
    raw = msg.to_bytes()
    assert len(raw) == SIZE == 104
    assert raw[:4] == b"SKYH" and struct.unpack_from("<H", raw, 4)[0] == 1
    assert struct.unpack_from("<dQ", raw, 8) == (1.5, 7)


@settings(max_examples=40, deadline=None)
@given(
    stamp=finite,
    step=st.integers(0, 2**63),
    rid=st.integers(0, 2**32 - 1),
    m=st.integers(0, 6),
    seq=st.integers(-1, 2**62),
    data=st.data(),
)
def test_pose_round_trip_and_layout(stamp, step, rid, m, seq, data):
    q = np.array(data.draw(st.lists(finite, min_size=2, max_size=2)))
    ang = data.draw(st.floats(-np.pi, np.pi))
    nb = np.array(data.draw(st.lists(finite, min_size=2 * m, max_size=2 * m))).reshape(m, 2)
    msg = Pose(
        stamp=stamp,
        step=step,
        robot=rid,
        q=q,
        heading=np.array([np.cos(ang), np.sin(ang)]),
        neighbours=nb,
        bcast_seq=seq,
    )
    raw = msg.to_bytes()
    assert len(raw) == 72 + 16 * m
    assert raw[:4] == b"SKYP"
    assert struct.unpack_from("<dQII", raw, 8) == (stamp, step, rid, m)
    assert struct.unpack_from("<q", raw, 64)[0] == seq
    back = Pose.from_bytes(raw)
    assert back.step == step and back.robot == rid and back.bcast_seq == seq
    np.testing.assert_array_equal(back.q, q)
    np.testing.assert_array_equal(back.neighbours, nb)


@settings(max_examples=40, deadline=None)
@given(vals=st.lists(finite, min_size=7, max_size=7), flags=st.integers(0, 15), seq=st.integers(-1, 2**62))
def test_wheels_round_trip_and_layout(vals, flags, seq):
    msg = Wheels(
        stamp=vals[0],
        step=3,
        robot=9,
        left=vals[1],
        right=vals[2],
        u_tilde=np.array(vals[3:5]),
        u_hat=np.array(vals[5:7]),
        bcast_seq=seq,
        flags=flags,
        sent_at=12.5,
    )
    raw = msg.to_bytes()
    assert len(raw) == WHEELS_SIZE == 96
    assert raw[:4] == b"SKYW" and struct.unpack_from("<H", raw, 6)[0] == flags
    assert struct.unpack_from("<2d", raw, 40) == (vals[1], vals[2])
    assert struct.unpack_from("<d", raw, 88)[0] == 12.5
    back = Wheels.from_bytes(raw)
    assert (back.left, back.right, back.flags, back.bcast_seq) == (vals[1], vals[2], flags, seq)


def test_observation_and_aerial_state_round_trip():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 2))
    ang = rng.uniform(-np.pi, np.pi, 5)
    h = np.column_stack([np.cos(ang), np.sin(ang)])
    obs = ObservationMsg(stamp=2.0, step=100, q=q, heading=h, aerial=np.array([1.0, 2.0, 3.0]))
    raw = obs.to_bytes()
    assert len(raw) == 64 + 32 * 5
    back = ObservationMsg.from_bytes(raw)
    np.testing.assert_array_equal(back.q, q)
    np.testing.assert_array_equal(back.heading, h)
    st_ = AerialState(
        stamp=1.0, seq=50, n_seen=5, position=np.ones(3), a_des=np.arange(5.0), sent_at=3.0, flags=1
    )
    raw = st_.to_bytes()
    assert len(raw) == AERIAL_SIZE == 128
    back = AerialState.from_bytes(raw)
    assert back.seq == 50 and back.flags == 1
    np.testing.assert_array_equal(back.a_des, np.arange(5.0))


@pytest.mark.parametrize(
    "decode",
    [
        Broadcast.from_bytes,
        Pose.from_bytes,
        Wheels.from_bytes,
        ObservationMsg.from_bytes,
        AerialState.from_bytes,
    ],
)
def test_every_junk_payload_is_rejected_by_every_decoder(decode):
    for payload in JUNK:
        with pytest.raises(MessageError):
            decode(payload)


def test_foreign_kinds_are_rejected_by_magic():
    pose = Pose(stamp=0.0, step=0, robot=0, q=np.zeros(2), heading=np.array([1.0, 0.0])).to_bytes()
    wheels = Wheels(stamp=0.0, step=0, robot=0, left=0.1, right=0.1).to_bytes()
    with pytest.raises(MessageError, match="magic"):
        Wheels.from_bytes(
            pose[:WHEELS_SIZE] if len(pose) >= WHEELS_SIZE else pose + bytes(WHEELS_SIZE - len(pose))
        )
    with pytest.raises(MessageError, match="magic"):
        Pose.from_bytes(wheels)
    bad_version = bytearray(wheels)
    bad_version[4] = 2
    with pytest.raises(MessageError, match="version"):
        Wheels.from_bytes(bytes(bad_version))
    nan = bytearray(wheels)
    nan[40:48] = struct.pack("<d", float("nan"))
    with pytest.raises(MessageError, match="non-finite"):
        Wheels.from_bytes(bytes(nan))


def test_twist_cdr_matches_the_layout_byte_by_byte():
    raw = cdr.encode_twist((0.25, 0.0, 0.0), (0.0, 0.0, -1.5))
    assert len(raw) == cdr.TWIST_SIZE == 52
    assert raw[:4] == b"\x00\x01\x00\x00"  # CDR_LE encapsulation, no options
    expected = struct.pack("<d", 0.25) + bytes(8 * 4) + struct.pack("<d", -1.5)
    assert raw[4:] == expected
    assert raw[4:12] == bytes.fromhex("000000000000d03f")  # 0.25 as IEEE-754 little-endian
    assert cdr.decode_twist(raw) == ((0.25, 0.0, 0.0), (0.0, 0.0, -1.5))
    big = b"\x00\x00\x00\x00" + struct.pack(">6d", 1, 2, 3, 4, 5, 6)
    assert cdr.decode_twist(big) == ((1, 2, 3), (4, 5, 6))
    with pytest.raises(MessageError):
        cdr.decode_twist(raw[:-1])
    with pytest.raises(MessageError):
        cdr.decode_twist(b"\x00\x07" + raw[2:])
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(MessageError, match=r"angular\.z"):
            cdr.encode_twist((0.25, 0.0, 0.0), (0.0, 0.0, bad))


def test_twist_stamped_cdr_matches_the_layout_byte_by_byte():
    raw = cdr.encode_twist_stamped(3, 5, "robot_3/base_link", (0.25, 0.0, 0.0), (0.0, 0.0, -1.5))
    assert len(raw) == 84
    assert raw[:4] == b"\x00\x01\x00\x00"
    assert raw[4:8] == (3).to_bytes(4, "little") and raw[8:12] == (5).to_bytes(4, "little")
    assert raw[12:16] == (18).to_bytes(4, "little")  # 17 characters and the NUL
    assert raw[16:34] == b"robot_3/base_link\x00"
    assert raw[34:36] == b"\x00\x00"  # 30 bytes after the header: padded to 32 for the float64s
    assert raw[36:] == struct.pack("<6d", 0.25, 0, 0, 0, 0, -1.5)
    empty = cdr.encode_twist_stamped(0, 0, "", (0, 0, 0), (0, 0, 0))
    assert empty[12:24] == b"\x01\x00\x00\x00" + bytes(8) and len(empty) == 4 + 16 + 48  # NUL, 7 pad
    assert cdr.decode_twist_stamped(raw) == (3, 5, "robot_3/base_link", (0.25, 0.0, 0.0), (0.0, 0.0, -1.5))
    with pytest.raises(MessageError, match=r"linear\.y"):
        cdr.encode_twist_stamped(3, 5, "world", (0.0, float("nan"), 0.0), (0.0, 0.0, 0.0))


def test_ros_key_expression_is_rmw_zenoh_form():
    key = cdr.ros_topic_key(cdr.cmd_vel_topic("skyherd", 3))
    assert key == (
        "0/skyherd/robot_3/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
    )
    assert cdr.ros_topic_key("/cmd_vel", domain_id=7, type_name=cdr.TWIST_TYPE, type_hash=cdr.TWIST_HASH) == (
        "7/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    with pytest.raises(ValueError):
        cdr.ros_topic_key("cmd_vel")
    with pytest.raises(ValueError):
        cdr.ros_topic_key("/cmd_vel", domain_id=233)
    with pytest.raises(ValueError):
        cdr.cmd_vel_topic("my-team", 0)


def test_keys_and_config_reject_bad_input():
    assert Keys("team1").pose(4) == "team1/robot/4/pose"
    with pytest.raises(TransportError):
        Keys("a/b")
    with pytest.raises(TransportError):
        ZenohConfig(listen=("127.0.0.1:7447",))


def test_free_ports_are_outside_the_range_outgoing_connections_take(monkeypatch: pytest.MonkeyPatch):
    """A listening port is chosen where no outgoing connection's source port can take it first."""
    import socket

    lo, hi = zenoh_bus._ephemeral_range()
    ports = {zenoh_bus.free_port() for _ in range(50)}
    assert len(ports) > 40  # drawn at random, not the same few
    for port in ports:
        assert not lo <= port <= hi and zenoh_bus.LISTEN_PORTS[0] <= port <= zenoh_bus.LISTEN_PORTS[1]
    port = min(ports)
    with socket.socket() as taken:  # of two ports, the one someone listens on is never given out
        taken.bind(("127.0.0.1", port))
        taken.listen()
        monkeypatch.setattr(zenoh_bus, "LISTEN_PORTS", (port, port + 1))
        assert {zenoh_bus.free_port() for _ in range(20)} == {port + 1}


def _pose(t: float) -> Pose:
    return Pose(
        stamp=t,
        step=round(t / 0.02),
        robot=0,
        q=np.array([0.3, -0.2]),
        heading=np.array([np.cos(0.4), np.sin(0.4)]),
    )


def _config(avoidance: bool = False) -> GroundConfig:
    sc = load_scenario("waypoints").override({"avoidance.enabled": avoidance})
    return ground_config(sc, timeout=0.5)


def test_decide_is_the_robot_law_on_a_fresh_broadcast():
    config = _config()
    msg = Broadcast(stamp=1.0, a=[0.1, 0.2, 0.3, 1.2, 0.6], a_dot=[0.05, 0, 0.1, -0.1, 0.02], seq=50)
    cmd, flags = decide(_pose(1.0), msg, config)
    ref = robot_step(np.array([0.3, -0.2]), np.array([np.cos(0.4), np.sin(0.4)]), msg, config)
    assert flags == 0
    assert float(cmd.left) == float(ref.left) and float(cmd.right) == float(ref.right)


def test_decide_extrapolates_then_stops_after_the_timeout():
    config = _config()
    msg = Broadcast(stamp=1.0, a=[0.1, 0.2, 0.3, 1.2, 0.6], a_dot=[0.05, 0, 0.1, -0.1, 0.02], seq=50)
    cmd, flags = decide(_pose(1.2), msg, config)
    assert flags == EXTRAPOLATED
    a, a_dot = extrapolate(msg, 1.2)
    np.testing.assert_allclose(a, msg.a + 0.2 * msg.a_dot)
    carried = Broadcast(stamp=1.2, a=a, a_dot=a_dot, seq=50)
    ref = robot_step(np.array([0.3, -0.2]), np.array([np.cos(0.4), np.sin(0.4)]), carried, config)
    assert float(cmd.left) == float(ref.left)
    cmd, flags = decide(_pose(1.52), msg, config)
    assert cmd.stopped and flags == STOPPED and float(cmd.left) == 0.0 == float(cmd.right)
    cmd, flags = decide(_pose(0.0), None, config)
    assert cmd.stopped and flags == STOPPED


def test_fault_specs_parse_and_bad_ones_say_why():
    f = parse_fault("kill-robot:3@10+2.5")
    assert (f.kind, f.robot, f.at, f.duration, f.end) == ("kill-robot", 3, 10.0, 2.5, 12.5)
    assert parse_fault("drop:0.3").fraction == 0.3
    assert parse_fault("kill-aerial@4").duration == 2.0
    assert parse_fault("add-robot@8").at == 8.0
    for bad, why in [
        ("kill-robot@3", "robot id"),
        ("drop:1.5", r"\[0, 1\)"),
        ("blackout@3", "length"),
        ("explode@3", "expected one of"),
        ("junk", "time"),
    ]:
        with pytest.raises(ScenarioError, match=why):
            parse_fault(bad)


def test_time_to_converge_needs_the_error_to_stay_small():
    t = np.arange(0, 10, 0.5)
    ok = np.zeros(t.size, bool)
    ok[4] = True  # a single good sample at t = 2 does not count
    ok[8:] = True  # from t = 4 on it stays good
    assert time_to_converge(t, ok, 1.0, hold=1.0) == pytest.approx(3.0)
    assert time_to_converge(t, np.zeros(t.size, bool), 1.0) is None
    a = np.array([[1.0, 1.0, 0.5, 1.0, 0.5], [1.2, 1.0, 0.5, 1.0, 0.5]])
    assert converged_mask(a, a[[0, 0]]).tolist() == [True, False]


@pytest.mark.parametrize(
    "args, why",
    [
        (["robot", "waypoints", "--id", "0", "--drop", "1.5"], "--drop must be in"),
        (["robot", "waypoints", "--id", "0", "--timeout", "0"], "--timeout must be positive"),
        (["aerial", "waypoints", "--blackout", "soon"], "--blackout expects T0:T1"),
        (["launch", "waypoints", "--fault", "explode@3"], "expected one of"),
        (["launch", "waypoints", "--rate", "-5"], "--rate must be positive"),
        (["world", "nosuchscenario"], "no scenario"),
    ],
)
def test_process_commands_turn_bad_options_into_one_line(args, why):
    from click.testing import CliRunner

    from skyherd.cli import (
        cli,
        processes,  # noqa: F401
    )

    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2
    assert why in res.output


def test_decide_adds_avoidance_from_the_robots_own_view():
    """The robot process's decision from its own view equals the simulator's stacked evaluation of the same
    law with the team's avoidance (row 0), with a triad acting on robot 0."""
    from skyherd.sim.team import TeamView
    from skyherd.world.neighbours import NeighbourSensor

    config = _config(avoidance=True)
    assert config.avoidance is not None
    team = np.array([[0.0, 0.0], [0.35, 0.05], [0.6, 0.6], [-0.9, 0.4]])  # 0 and 1 in danger, 2 the third
    heading = np.tile([1.0, 0.0], (4, 1))
    msg = Broadcast(stamp=1.0, a=[0.1, 0.2, 0.3, 1.2, 0.6], a_dot=[0.05, 0, 0.1, -0.1, 0.02], seq=50)
    view = TeamView.sense(team, NeighbourSensor(config.avoidance.reach), config.avoidance)
    stacked = robot_step(team, heading, msg, config, view)
    assert np.any(stacked.u_hat[0] != 0)
    pose = Pose(stamp=1.0, step=50, robot=0, q=team[0], heading=heading[0], neighbours=team[1:])
    cmd, _ = decide(pose, msg, config)
    np.testing.assert_allclose(cmd.u_hat, stacked.u_hat[0], atol=1e-12)
    np.testing.assert_allclose(cmd.u_tilde, stacked.u_tilde[0], atol=1e-12)
    assert float(cmd.left) == pytest.approx(float(stacked.left[0]), abs=1e-12)


@given(
    field=st.integers(min_value=0, max_value=4 + 2 * 3 - 1),
    bad=st.sampled_from([float("nan"), float("inf"), -float("inf")]),
)
def test_a_pose_with_any_non_finite_number_is_refused(field: int, bad: float) -> None:
    """Every float of a pose (stamp, q, heading, each neighbour coordinate) is checked, whichever it is."""
    nb = np.arange(6.0).reshape(3, 2)
    values = [0.5, 1.0, 2.0, 0.6, 0.8, *nb.ravel()]
    values[field] = bad
    stamp, qx, qy, c, s, *rest = values
    msg = Pose(
        stamp=stamp,
        step=1,
        robot=0,
        q=np.array([qx, qy]),
        heading=np.array([c, s]),
        neighbours=np.array(rest).reshape(3, 2),
    )
    with pytest.raises(MessageError, match=r"non-finite|unit vector"):
        Pose.from_bytes(msg.to_bytes())
    good = Pose(
        stamp=0.5, step=1, robot=0, q=np.array([1.0, 2.0]), heading=np.array([0.6, 0.8]), neighbours=nb
    )
    back = Pose.from_bytes(good.to_bytes())
    assert np.array_equal(back.neighbours, nb) and back.stamp == 0.5
