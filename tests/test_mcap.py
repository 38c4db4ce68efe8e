"""The MCAP export, read back with readers skyherd did not write: mcap's reader with mcap-ros2-support's
decoder, and rclpy's own deserializer, against the run's trajectory.npz."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy.serialization
from click.testing import CliRunner
from geometry_msgs.msg import TwistStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from skyherd.cli import cli
from skyherd.cli import export as export_cli  # noqa: F401  (registers the command)
from skyherd.cli import run as run_cli  # noqa: F401
from skyherd.errors import ConfigurationError
from skyherd.sim import mcap_export
from skyherd.sim.mcap_export import export_mcap, message_definition
from skyherd.sim.scenario import load_scenario
from skyherd.transport.ros2_topics import BROADCAST_NAMES, quaternion_yaw

NS = "skyherd"
WHEEL_BASE = load_scenario("waypoints").robot.wheel_base


def invoke(*args: str) -> Any:
    return CliRunner().invoke(cli, list(args), catch_exceptions=True)


def read_mcap(path: Path) -> tuple[dict[str, list[Any]], Any]:
    """Every message by topic as (schema, channel, record, decoded), and the reader's summary."""
    by_topic: dict[str, list[Any]] = defaultdict(list)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            by_topic[channel.topic].append((schema, channel, message, decoded))
        header = reader.get_header()
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return dict(by_topic), (header, summary, metadata)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("run")
    res = invoke(
        "run",
        "waypoints",
        "--duration",
        "2",
        "--estimator",
        "tracker",
        "--out",
        str(out),
        "--no-figures",
        "--mcap",
        str(out / "run.mcap"),
    )
    assert res.exit_code == 0, res.output
    with np.load(out / "trajectory.npz") as z:
        arrays = {k: z[k] for k in z.files}
    assert np.abs(arrays["a_est"] - arrays["a"]).max() > 1e-6  # the estimate is not the truth
    messages, (header, summary, metadata) = read_mcap(out / "run.mcap")
    return {
        "dir": out,
        "arrays": arrays,
        "messages": messages,
        "header": header,
        "summary": summary,
        "metadata": metadata,
    }


def decoded(recorded: dict[str, Any], topic: str) -> list[Any]:
    return [m[3] for m in recorded["messages"][topic]]


def stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def test_file_is_ros2_profile_with_ros2msg_schemas_and_cdr(recorded: dict[str, Any]) -> None:
    assert recorded["header"].profile == "ros2"
    schemas = recorded["summary"].schemas
    channels = recorded["summary"].channels
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in channels.values()} == {"cdr"}
    kinds = {c.topic: schemas[c.schema_id].name for c in channels.values()}
    n = recorded["arrays"]["pose"].shape[1]
    want = {
        f"/{NS}/broadcast": "sensor_msgs/msg/JointState",
        f"/{NS}/team/estimate": "geometry_msgs/msg/PoseWithCovarianceStamped",
        f"/{NS}/team/desired": "geometry_msgs/msg/PoseWithCovarianceStamped",
        f"/{NS}/team/true": "geometry_msgs/msg/PoseWithCovarianceStamped",
        f"/{NS}/aerial/pose": "geometry_msgs/msg/PoseStamped",
        f"/{NS}/detections": "geometry_msgs/msg/PoseArray",
        **{f"/{NS}/robot_{i}/odom": "nav_msgs/msg/Odometry" for i in range(n)},
        **{f"/{NS}/robot_{i}/cmd_vel": "geometry_msgs/msg/TwistStamped" for i in range(n)},
    }
    assert kinds == want
    t = recorded["arrays"]["t"]
    counts = recorded["summary"].statistics.channel_message_counts
    assert set(counts.values()) == {len(t)} and len(counts) == len(want)
    odom = next(s for s in schemas.values() if s.name == "nav_msgs/msg/Odometry").data.decode()
    assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in odom
    assert "\n" + "=" * 80 + "\nMSG: builtin_interfaces/Time\n" in odom
    meta = recorded["metadata"]["skyherd"]
    assert meta["scenario"] == "waypoints" and float(meta["wheel_base"]) == WHEEL_BASE
    assert meta["wheel_base_source"] == "the run's scenario (robot.wheel_base)"


def test_stamps_and_log_times_are_the_runs_clock(recorded: dict[str, Any]) -> None:
    t_ns = [round(float(t) * 1e9) for t in recorded["arrays"]["t"]]
    for topic, msgs in recorded["messages"].items():
        assert [m[2].log_time for m in msgs] == t_ns, topic
        assert [m[2].publish_time for m in msgs] == t_ns, topic
        assert [stamp_ns(m[3]) for m in msgs] == t_ns, topic
        assert [m[2].sequence for m in msgs] == list(range(len(t_ns))), topic
    assert max(abs(ns * 1e-9 - t) for ns, t in zip(t_ns, recorded["arrays"]["t"], strict=True)) < 1e-12


def test_odometry_is_the_axle_pose_and_the_wheels_twist(recorded: dict[str, Any]) -> None:
    pose, wheels = recorded["arrays"]["pose"], recorded["arrays"]["wheels"]
    for i in range(pose.shape[1]):
        msgs = decoded(recorded, f"/{NS}/robot_{i}/odom")
        assert {m.header.frame_id for m in msgs} == {"world"}
        assert {m.child_frame_id for m in msgs} == {f"robot_{i}/base_link"}
        xyz = np.array(
            [[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in msgs]
        )
        np.testing.assert_array_equal(xyz[:, :2], pose[:, i, :2])
        assert not xyz[:, 2].any()
        quat = np.array([[getattr(m.pose.pose.orientation, c) for c in "xyzw"] for m in msgs])
        heading = pose[:, i, 2]
        np.testing.assert_allclose(quat[:, 2], np.sin(heading / 2), rtol=0, atol=1e-15)
        np.testing.assert_allclose(quat[:, 3], np.cos(heading / 2), rtol=0, atol=1e-15)
        assert not quat[:, :2].any()
        yaw = np.array([quaternion_yaw(*q) for q in quat])
        assert np.abs(np.angle(np.exp(1j * (yaw - heading)))).max() < 1e-12
        v = np.array([m.twist.twist.linear.x for m in msgs])
        w = np.array([m.twist.twist.angular.z for m in msgs])
        np.testing.assert_array_equal(v, 0.5 * (wheels[:, i, 0] + wheels[:, i, 1]))
        np.testing.assert_array_equal(w, (wheels[:, i, 1] - wheels[:, i, 0]) / WHEEL_BASE)
        assert all(list(m.pose.covariance) == [0.0] * 36 for m in msgs)


def test_cmd_vel_is_v_and_omega_in_the_body_frame(recorded: dict[str, Any]) -> None:
    wheels = recorded["arrays"]["wheels"]
    for i in range(wheels.shape[1]):
        msgs = decoded(recorded, f"/{NS}/robot_{i}/cmd_vel")
        assert {m.header.frame_id for m in msgs} == {f"robot_{i}/base_link"}
        tw = np.array([[m.twist.linear.x, m.twist.linear.y, m.twist.angular.z] for m in msgs])
        np.testing.assert_array_equal(tw[:, 0], 0.5 * (wheels[:, i, 0] + wheels[:, i, 1]))
        np.testing.assert_array_equal(tw[:, 2], (wheels[:, i, 1] - wheels[:, i, 0]) / WHEEL_BASE)
        assert not tw[:, 1].any()
        assert np.abs(tw).max() > 0  # the robots moved


def test_cmd_vel_bytes_deserialize_with_rclpy(recorded: dict[str, Any]) -> None:
    wheels, t = recorded["arrays"]["wheels"], recorded["arrays"]["t"]
    k = 7
    record = recorded["messages"][f"/{NS}/robot_2/cmd_vel"][k][2]
    msg = rclpy.serialization.deserialize_message(record.data, TwistStamped)
    assert msg.header.frame_id == "robot_2/base_link"
    assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == round(t[k] * 1e9)
    assert msg.twist.linear.x == 0.5 * (wheels[k, 2, 0] + wheels[k, 2, 1])
    assert msg.twist.angular.z == (wheels[k, 2, 1] - wheels[k, 2, 0]) / WHEEL_BASE
    assert (msg.twist.linear.y, msg.twist.linear.z, msg.twist.angular.x, msg.twist.angular.y) == (0, 0, 0, 0)
    # rclpy's own serializer gives a message of the same layout (its padding bytes are not zeroed)
    assert len(rclpy.serialization.serialize_message(msg)) == len(record.data)


@pytest.mark.parametrize(("topic", "key"), [("estimate", "a_est"), ("desired", "a_des"), ("true", "a")])
def test_team_ellipses(recorded: dict[str, Any], topic: str, key: str) -> None:
    a = recorded["arrays"][key]
    msgs = decoded(recorded, f"/{NS}/team/{topic}")
    assert len(msgs) == len(a) and {m.header.frame_id for m in msgs} == {"world"}
    for m, ak in zip(msgs, a, strict=True):
        p = m.pose.pose
        assert (p.position.x, p.position.y, p.position.z) == (ak[0], ak[1], 0.0)
        yaw = quaternion_yaw(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
        assert abs(math.remainder(yaw - ak[2], 2 * math.pi)) < 1e-12
        c, s = math.cos(ak[2]), math.sin(ak[2])
        rot = np.array([[c, -s], [s, c]])
        sigma = rot @ np.diag(ak[3:5]) @ rot.T
        cov = np.array(m.pose.covariance).reshape(6, 6)
        np.testing.assert_allclose(cov[:2, :2], sigma, rtol=0, atol=1e-12)
        cov[:2, :2] = 0
        assert not cov.any()
        # the block's eigenvalues are the shape variables
        np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(sigma)), np.sort(ak[3:5]), atol=1e-12)


def test_broadcast_joint_state(recorded: dict[str, Any]) -> None:
    msgs = decoded(recorded, f"/{NS}/broadcast")
    assert all(list(m.name) == list(BROADCAST_NAMES) for m in msgs)
    assert all(m.header.frame_id == "world" and len(m.effort) == 0 for m in msgs)
    np.testing.assert_array_equal(np.array([m.position for m in msgs]), recorded["arrays"]["a_est"])
    np.testing.assert_array_equal(np.array([m.velocity for m in msgs]), recorded["arrays"]["a_dot_cmd"])


def test_aerial_pose(recorded: dict[str, Any]) -> None:
    msgs = decoded(recorded, f"/{NS}/aerial/pose")
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in msgs])
    np.testing.assert_array_equal(pos, recorded["arrays"]["aerial"])
    assert all((m.pose.orientation.z, m.pose.orientation.w) == (0.0, 1.0) for m in msgs)
    assert {m.header.frame_id for m in msgs} == {"world"}


def test_detections_are_the_poses_sorted_without_ids(recorded: dict[str, Any]) -> None:
    pose = recorded["arrays"]["pose"]
    for m, pk in zip(decoded(recorded, f"/{NS}/detections"), pose, strict=True):
        got = np.array([[p.position.x, p.position.y] for p in m.poses])
        want = pk[np.lexsort((pk[:, 1], pk[:, 0])), :2]
        np.testing.assert_array_equal(got, want)
        assert list(got[:, 0]) == sorted(got[:, 0])


def test_export_command_and_record_every(recorded: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "sub" / "again.mcap"
    res = invoke("export", str(recorded["dir"]), "--mcap", str(path), "--record-every", "3")
    assert res.exit_code == 0, res.output
    assert "/skyherd/broadcast" in res.output and "nav_msgs/msg/Odometry" in res.output
    messages, (_, summary, metadata) = read_mcap(path)
    t = recorded["arrays"]["t"]
    kept = t[::3]
    assert len(kept) == math.ceil(len(t) / 3) < len(t)
    assert set(summary.statistics.channel_message_counts.values()) == {len(kept)}
    assert [m[2].log_time for m in messages[f"/{NS}/aerial/pose"]] == [round(x * 1e9) for x in kept]
    np.testing.assert_array_equal(
        [m[3].position for m in messages[f"/{NS}/broadcast"]], recorded["arrays"]["a_est"][::3]
    )
    meta = metadata["skyherd"]
    assert meta["record_every"] == "3" and meta["wheel_base_source"] == "built-in scenario 'waypoints'"


def test_namespace_and_wheel_base_option(recorded: dict[str, Any], tmp_path: Path) -> None:
    path = tmp_path / "ns.mcap"
    res = invoke(
        "export", str(recorded["dir"]), "--mcap", str(path), "--namespace", "team_b", "--wheel-base", "0.5"
    )
    assert res.exit_code == 0, res.output
    messages, (_, _, metadata) = read_mcap(path)
    assert all(topic.startswith("/team_b/") for topic in messages)
    wheels = recorded["arrays"]["wheels"]
    w = [m[3].twist.angular.z for m in messages["/team_b/robot_0/cmd_vel"]]
    np.testing.assert_array_equal(w, (wheels[:, 0, 1] - wheels[:, 0, 0]) / 0.5)
    assert metadata["skyherd"]["wheel_base_source"] == "--wheel-base option"
    bad = invoke("export", str(recorded["dir"]), "--mcap", str(path), "--namespace", "9lives")
    assert bad.exit_code == 2 and "namespace" in bad.output


def test_launch_scenario_gives_the_wheel_base(recorded: dict[str, Any], tmp_path: Path) -> None:
    from skyherd.cli.export import run_wheel_base

    sc = load_scenario("waypoints").override({"robot.wheel_base": 0.3})
    (tmp_path / "runtime").mkdir()
    (tmp_path / "runtime" / "scenario.json").write_text(json.dumps(sc.model_dump(mode="json")))
    base, source = run_wheel_base(tmp_path, {"scenario": "waypoints"}, None)
    assert base == 0.3 and "runtime/scenario.json" in source
    assert run_wheel_base(tmp_path / "nowhere", {"scenario": "mine"}, None)[0] == 0.21


def test_folder_without_trajectory_is_one_clear_error(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text("{}")
    res = invoke("export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap"))
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == [
        f"error: {tmp_path}: no trajectory.npz (a folder written by skyherd run or launch)"
    ]
    assert not (tmp_path / "x.mcap").exists()


def test_wrong_arrays_are_one_clear_error(recorded: dict[str, Any], tmp_path: Path) -> None:
    arrays = dict(recorded["arrays"])
    del arrays["wheels"]
    np.savez(tmp_path / "trajectory.npz", **arrays)
    (tmp_path / "summary.json").write_text(json.dumps({"scenario": "waypoints"}))
    res = invoke("export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap"))
    assert (
        res.exit_code == 2 and "no array wheels" in res.output and len(res.output.strip().splitlines()) == 1
    )
    arrays["wheels"] = recorded["arrays"]["wheels"][:, :2]
    np.savez(tmp_path / "trajectory.npz", **arrays)
    res = invoke("export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap"))
    assert res.exit_code == 2 and "'wheels' has shape" in res.output


def test_non_finite_values_are_refused_but_absent_robots_skipped(
    recorded: dict[str, Any], tmp_path: Path
) -> None:
    base = {k: np.array(v, dtype=float) for k, v in recorded["arrays"].items()}
    bad = {**base, "a_des": base["a_des"].copy()}
    bad["a_des"][5, 3] = np.inf
    with pytest.raises(ConfigurationError, match=r"'a_des' has a non-finite value at step 5"):
        export_mcap(bad, tmp_path / "bad.mcap", wheel_base=WHEEL_BASE)
    half = {**base, "pose": base["pose"].copy()}
    half["pose"][4, 1, 0] = np.nan
    with pytest.raises(ConfigurationError, match=r"robot 1 at step 4"):
        export_mcap(half, tmp_path / "bad.mcap", wheel_base=WHEEL_BASE)
    assert not (tmp_path / "bad.mcap").exists()

    gone = {
        **base,
        "pose": base["pose"].copy(),
        "wheels": base["wheels"].copy(),
        "a_est": base["a_est"].copy(),
    }
    gone["pose"][10:20, 3] = np.nan
    gone["wheels"][10:20, 3] = np.nan
    gone["a_est"][:2] = np.nan  # before the first broadcast
    report = export_mcap(gone, tmp_path / "gone.mcap", wheel_base=WHEEL_BASE)
    t = len(base["t"])
    assert report.messages[f"/{NS}/robot_3/odom"] == report.messages[f"/{NS}/robot_3/cmd_vel"] == t - 10
    assert report.messages[f"/{NS}/robot_0/odom"] == t
    assert report.messages[f"/{NS}/broadcast"] == report.messages[f"/{NS}/team/estimate"] == t - 2
    messages, _ = read_mcap(tmp_path / "gone.mcap")
    sizes = [len(m[3].poses) for m in messages[f"/{NS}/detections"]]
    assert sizes[9:21] == [4] + [3] * 10 + [4]
    times = [m[2].log_time for m in messages[f"/{NS}/robot_3/odom"]]
    assert round(base["t"][10] * 1e9) not in times and round(base["t"][20] * 1e9) in times


def test_schema_is_rosbag2s_ros2msg_concatenation() -> None:
    import sys

    share = Path(sys.prefix) / "share"

    def text(pkg: str, name: str) -> str:
        return (share / pkg / "msg" / f"{name}.msg").read_text()

    sep = "\n" + "=" * 80 + "\nMSG: "
    want = (
        text("geometry_msgs", "TwistStamped")
        + f"{sep}geometry_msgs/Twist\n"
        + text("geometry_msgs", "Twist")
        + f"{sep}geometry_msgs/Vector3\n"
        + text("geometry_msgs", "Vector3")
        + f"{sep}std_msgs/Header\n"
        + text("std_msgs", "Header")
        + f"{sep}builtin_interfaces/Time\n"
        + text("builtin_interfaces", "Time")
    )
    assert message_definition("geometry_msgs/msg/TwistStamped") == want


def test_missing_message_definitions_say_to_install_ros2(
    monkeypatch: pytest.MonkeyPatch, recorded: dict[str, Any], tmp_path: Path
) -> None:
    mcap_export._msg_text.cache_clear()
    mcap_export.message_definition.cache_clear()
    monkeypatch.setattr(mcap_export, "_share_dirs", lambda package: [])
    try:
        with pytest.raises(ConfigurationError, match=r"install skyherd\[ros2\]"):
            export_mcap(recorded["arrays"], tmp_path / "x.mcap", wheel_base=WHEEL_BASE)
    finally:
        mcap_export._msg_text.cache_clear()
        mcap_export.message_definition.cache_clear()
    assert not (tmp_path / "x.mcap").exists()
