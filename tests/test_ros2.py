"""skyherd's ROS 2 nodes against ROS 2 itself (rclpy from the registry's wheels, Fast DDS), on this machine.

The ROS 2 side of these tests is plain rclpy written here, not skyherd code: a lock-stepped "robot base"
that takes ``cmd_vel`` and integrates unicycles, a "detector" that publishes the anonymous ``PoseArray`` of
their poses, and a "range sensor" that publishes each robot's neighbours. Every test runs in a ROS domain
of its own with discovery kept to localhost.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")  # installed by the test command (skyherd[ros2]); never skipped there

from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from skyherd.abstraction.phi import abstract_state  # noqa: E402
from skyherd.sim import metrics  # noqa: E402
from skyherd.sim.compose import build_trajectory, initial_poses  # noqa: E402
from skyherd.sim.record import mse_windows  # noqa: E402
from skyherd.sim.reproduce import table2_scenario  # noqa: E402

pytestmark = pytest.mark.slow
PAPER_TABLE2 = {"xy": 0.001, "theta": 0.008, "shape": 0.017}


def _domain(offset: int) -> str:
    """A ROS domain of this test's own (ids 120 .. 219, apart from other runs on the machine)."""
    return str(120 + (os.getpid() * 7 + offset) % 100)


def _env(domain: str) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def _start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "skyherd.cli.processes", *args],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )


def _stop(procs: list[subprocess.Popen[bytes]]) -> list[int | None]:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(10))
        except subprocess.TimeoutExpired:
            p.kill()
            codes.append(p.wait(5))
    return codes


def _yaw_q(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))


def _stamp(msg, t: float) -> None:
    ns = round(t * 1e9)
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000


class Bases(Node):
    """Plain rclpy: N unicycle bases (odom out, cmd_vel in), a detector and a range sensor, on /clock."""

    def __init__(self, ns: str, poses: np.ndarray, offset: float, radius: float) -> None:
        super().__init__("test_bases", context=CONTEXT[0])
        self.ns, self.pose, self.offset, self.radius = ns, poses.astype(float).copy(), offset, radius
        n = poses.shape[0]
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.det_pub = self.create_publisher(PoseArray, f"/{ns}/detections", 10)
        self.odom_pub = [self.create_publisher(Odometry, f"/{ns}/robot_{i}/odom", 10) for i in range(n)]
        self.nb_pub = [self.create_publisher(PoseArray, f"/{ns}/robot_{i}/neighbours", 10) for i in range(n)]
        self.cmd: dict[int, tuple[float, float, float]] = {}
        for i in range(n):
            self.create_subscription(
                TwistStamped, f"/{ns}/robot_{i}/cmd_vel", lambda m, i=i: self._cmd(i, m), 10
            )

    def _cmd(self, i: int, m: TwistStamped) -> None:
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
        self.cmd[i] = (t, m.twist.linear.x, m.twist.angular.z)

    def ref_points(self) -> np.ndarray:
        th = self.pose[:, 2]
        return self.pose[:, :2] + self.offset * np.column_stack([np.cos(th), np.sin(th)])

    def publish(self, t: float) -> None:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = round(t * 1e9) // 10**9, round(t * 1e9) % 10**9
        self.clock_pub.publish(clock)
        det = PoseArray()
        det.header.frame_id = "world"
        _stamp(det, t)
        order = np.lexsort((self.pose[:, 1], self.pose[:, 0]))  # anonymous
        det.poses = [
            Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=_yaw_q(th))
            for x, y, th in self.pose[order]
        ]
        self.det_pub.publish(det)
        q = self.ref_points()
        for i in range(len(self.odom_pub)):
            nb = PoseArray()
            nb.header.frame_id = "world"
            _stamp(nb, t)
            d = np.linalg.norm(q - q[i], axis=1)
            nb.poses = [
                Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=Quaternion(w=1.0))
                for j, (x, y) in enumerate(q)
                if j != i and d[j] <= self.radius
            ]
            self.nb_pub[i].publish(nb)
            od = Odometry()
            od.header.frame_id, od.child_frame_id = "world", f"robot_{i}/base_link"
            _stamp(od, t)
            x, y, th = self.pose[i]
            od.pose.pose = Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=_yaw_q(th))
            self.odom_pub[i].publish(od)

    def integrate(self, dt: float) -> None:
        for i, (_, v, w) in self.cmd.items():
            x, y, th = self.pose[i]
            self.pose[i] = (x + dt * v * np.cos(th), y + dt * v * np.sin(th), th + dt * w)


CONTEXT: list[Context] = []


@pytest.fixture
def ros_domain(request):
    domain = _domain(len(request.node.name))
    os.environ["ROS_DOMAIN_ID"] = domain
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(domain))
    CONTEXT[:] = [ctx]
    yield domain
    rclpy.shutdown(context=ctx)
    CONTEXT.clear()


def test_plain_rclpy_bases_and_detector_close_the_loop_with_skyherd(tmp_path: Path, ros_domain: str) -> None:
    """4 plain-rclpy bases, skyherd's aerial node and 4 skyherd robot nodes reach the paper's two way-points
    with the MSE of Table II or below; the graph lists every node's topics with their types."""
    sc = table2_scenario("truth").override({"controller.law": "lyapunov"})
    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps(sc.model_dump(mode="json")))
    ns, env = "interop", _env(ros_domain)
    common = [str(scenario), "--transport", "ros2", "--team", ns, "--clock", "sim", "--deadline", "5"]
    procs = [_start(["aerial", *common], env, tmp_path / "aerial.log")]
    procs += [_start(["robot", *common, "--id", str(i)], env, tmp_path / f"robot{i}.log") for i in range(4)]
    bases = Bases(ns, initial_poses(sc), sc.robot.offset, float(sc.avoidance_config().radius))
    ex = SingleThreadedExecutor(context=CONTEXT[0])
    ex.add_node(bases)
    try:
        # the team is up when every subscription and publisher has matched (ROS 2's graph)
        end = time.monotonic() + 120
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
            up = all(bases.count_publishers(f"/{ns}/robot_{i}/cmd_vel") == 1 for i in range(4))
            up &= all(bases.odom_pub[i].get_subscription_count() == 1 for i in range(4))
            up &= bases.det_pub.get_subscription_count() == 1
            if up:
                break
        assert up, "the skyherd nodes did not come up: " + (tmp_path / "aerial.log").read_text()[-800:]
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
        topics = dict(bases.get_topic_names_and_types())
        want = {
            f"/{ns}/broadcast": "sensor_msgs/msg/JointState",
            f"/{ns}/team/estimate": "geometry_msgs/msg/PoseWithCovarianceStamped",
            f"/{ns}/team/desired": "geometry_msgs/msg/PoseWithCovarianceStamped",
            f"/{ns}/aerial/pose": "geometry_msgs/msg/PoseStamped",
            f"/{ns}/detections": "geometry_msgs/msg/PoseArray",
            **{f"/{ns}/robot_{i}/cmd_vel": "geometry_msgs/msg/TwistStamped" for i in range(4)},
            **{f"/{ns}/robot_{i}/odom": "nav_msgs/msg/Odometry" for i in range(4)},
            **{f"/{ns}/robot_{i}/neighbours": "geometry_msgs/msg/PoseArray" for i in range(4)},
        }
        for topic, type_name in want.items():
            assert topics.get(topic) == [type_name], (topic, topics.get(topic))
        info = bases.get_publishers_info_by_topic(f"/{ns}/broadcast")
        assert [(p.node_name, p.topic_type) for p in info] == [("aerial", "sensor_msgs/msg/JointState")]
        info = bases.get_publishers_info_by_topic(f"/{ns}/robot_2/cmd_vel")
        assert [p.node_name for p in info] == ["robot_2"]

        traj = build_trajectory(sc)
        steps, dt = sc.steps, sc.dt
        a_true, a_des, ts = np.empty((steps, 5)), np.empty((steps, 5)), np.empty(steps)
        theta = None
        for k in range(steps):
            t = k * dt
            q = bases.ref_points()
            a_true[k] = abstract_state(q, theta_ref=theta)
            theta = a_true[k, 2]
            a_des[k], ts[k] = traj(t)[0], t
            bases.publish(t)
            end = time.monotonic() + 10
            while not all(i in bases.cmd and bases.cmd[i][0] >= t - 1e-6 for i in range(4)):
                assert time.monotonic() < end, f"no cmd_vel from every robot for t = {t:.2f} s"
                ex.spin_once(timeout_sec=0.01)
            bases.integrate(dt)
        sq = metrics.squared_errors(a_true, a_des)
        mse = metrics.mse(ts, sq, mse_windows(sc, traj.segments(sc.duration)))
        print("closed loop over ROS 2, MSE:", mse)  # shown with pytest -s
        for key, paper in PAPER_TABLE2.items():
            assert mse[key] <= paper, (key, mse[key], paper)
    finally:
        ex.remove_node(bases)
        bases.destroy_node()
        ex.shutdown()
        codes = _stop(procs)
    assert all(c == 0 for c in codes), codes


def test_launch_over_ros2_equals_the_in_process_run_and_leaves_nothing(
    tmp_path: Path, ros_domain: str
) -> None:
    """``skyherd launch sinusoid --robots 8 --transport ros2`` on the simulated clock gives the in-process
    run's MSE to 1e-9, every process is gone afterwards, and the summary has every key of a run's."""
    from click.testing import CliRunner

    from skyherd.cli import cli, processes, run  # noqa: F401  (registers the commands)

    common = ["sinusoid", "--robots", "8", "--duration", "12", "--no-figures"]
    # lock-step: a step's answers are waited for up to 5 wall seconds (the default 0.5 s can run out on a
    # loaded 2-core machine; then the world goes on with the last commands and the run is no longer exact)
    runner = CliRunner()
    res = runner.invoke(cli, ["run", *common, "--out", str(tmp_path / "run")], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    mcap = tmp_path / "ros.mcap"
    ros_args = ["launch", *common, "--transport", "ros2", "--deadline", "5", "--out", str(tmp_path / "ros")]
    ros_args += ["--mcap", str(mcap)]
    res = runner.invoke(cli, ros_args, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    a = json.loads((tmp_path / "run" / "summary.json").read_text())
    b = json.loads((tmp_path / "ros" / "summary.json").read_text())
    assert set(a) <= set(b)
    # a step whose answers did not all come in time makes the run inexact: say so before comparing
    assert b["runtime"]["deadline_misses"] == 0, b["runtime"]
    for key in ("xy", "theta", "shape"):
        assert b["mse_whole_run"][key] == pytest.approx(a["mse_whole_run"][key], rel=1e-9, abs=1e-15)
    assert b["runtime"]["middleware"].startswith("ros2")
    assert b["runtime"]["ros_domain_id"] == int(ros_domain)
    assert b["runtime"]["leftovers"]["alive_after"] == []
    qa = np.load(tmp_path / "run" / "trajectory.npz")["q"]
    qb = np.load(tmp_path / "ros" / "trajectory.npz")["q"]
    np.testing.assert_allclose(qb, qa, atol=1e-9)
    left = subprocess.run(["pgrep", "-f", str(tmp_path / "ros")], capture_output=True, text=True, check=False)
    assert left.stdout.strip() == ""
    # the launch's --mcap, read by mcap-ros2-support's decoder: robot 3's odom is its pose at every step
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        odom = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/skyherd/robot_3/odom"])]
    pose = np.load(tmp_path / "ros" / "trajectory.npz")["pose"][:, 3]
    assert len(odom) == pose.shape[0]
    got = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in odom])
    np.testing.assert_allclose(got, pose[:, :2], rtol=0, atol=1e-12)


def test_ros2_names_are_checked_up_front(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from skyherd.cli import cli, processes, run  # noqa: F401

    for bad in ("my-team", "2fleet"):
        res = CliRunner().invoke(cli, ["launch", "waypoints", "--transport", "ros2", "--team", bad])
        assert res.exit_code == 2, res.output
        assert "ROS 2 namespace" in res.output and bad in res.output


def test_ctrl_c_in_a_ros2_launch_exits_130_and_leaves_nothing(tmp_path: Path, ros_domain: str) -> None:
    """Ctrl-C while the ROS 2 team runs: exit code 130 and no node left."""
    out = tmp_path / "interrupted"
    argv = [
        "launch",
        "waypoints",
        "--transport",
        "ros2",
        "--duration",
        "600",
        "--out",
        str(out),
        "--no-figures",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-c", "from skyherd.cli import main; main()", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        env=_env(ros_domain),
    )
    try:
        # running: the world node publishes /clock once the team is up (seen through ROS 2 itself)
        probe = Node("probe", context=CONTEXT[0])
        ticks: list[int] = []
        # /clock is best effort (as ROS 2's own publishers of it): a best-effort subscription receives it
        probe.create_subscription(
            Clock, "/clock", lambda m: ticks.append(m.clock.sec), qos_profile_sensor_data
        )
        ex = SingleThreadedExecutor(context=CONTEXT[0])
        ex.add_node(probe)
        end = time.monotonic() + 120
        while time.monotonic() < end and len(ticks) < 20:
            ex.spin_once(timeout_sec=0.1)
        ex.remove_node(probe)
        probe.destroy_node()
        ex.shutdown()
        assert len(ticks) >= 20, "the ROS 2 team did not start"
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        code = proc.wait(60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True, check=False)
    assert left.stdout.strip() == ""
    assert code == 130, proc.stdout.read().decode()[-2000:] if proc.stdout else code
