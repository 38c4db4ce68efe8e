"""``skyherd robot``: one ground robot's controller as its own process.

It hears two things: the aerial robot's broadcast (the same for every robot) and the tracker's report
of its own pose and its neighbours' positions. From them it evaluates ``ground_command``, the very
function ``skyherd run`` evaluates on the stacked team (a single robot is its (2,) case), with the
avoidance term when ``skyherd.abstraction.nullspace`` is present, and publishes its wheel speeds, also as a
ROS 2 ``Twist``.

Faults it survives: a missed broadcast (it holds the last one and extrapolates a along a_dot to the
pose's time), no broadcast for longer than ``timeout`` (it stops: both wheels 0), and anything on its
keys that is not a valid message (counted, dropped).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.abstraction.nullspace import in_danger, robot_avoidance
from skyherd.ground.controller import ground_command
from skyherd.ground.motor import wheels_to_unicycle
from skyherd.model.diffdrive import DiffDrive
from skyherd.runtime.common import ClockConfig, StopFlag, parse_stop, run_node, write_stats
from skyherd.sim.scenario import Scenario
from skyherd.transport import cdr
from skyherd.transport.broadcast import Broadcast
from skyherd.transport.messages import EXTRAPOLATED, LEAVING, ON_BROADCAST, STOPPED, Pose, Wheels
from skyherd.transport.zenoh_bus import Counters, Inbox, Keys, ZenohConfig, close_quietly, open_session

Avoidance = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, bool]]


def load_avoidance(scenario: Scenario, robot: DiffDrive) -> Avoidance | None:
    """(u^_i, in danger) from the robot's own view: ``robot_avoidance`` and ``in_danger`` (Eqs. 12-19),
    the one-robot form of the rule the simulator evaluates on the team; None with avoidance off."""
    if not scenario.avoidance.enabled:
        return None
    config = scenario.avoidance_config(robot)

    def avoid(q: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray, bool]:
        u_hat = np.asarray(robot_avoidance(q, nb, config), dtype=float).reshape(2)
        return u_hat, bool(in_danger(q, nb, config))

    return avoid


@dataclass(frozen=True)
class RobotOptions:
    """What a robot process needs besides the scenario."""

    robot_id: int
    clock: ClockConfig = ClockConfig()
    timeout: float = 0.5
    """Seconds (of the pose's clock) without a fresh broadcast after which the robot stops."""
    drop: float = 0.0
    """Fraction of received broadcasts thrown away on arrival (a lossy link, seeded)."""
    ros: bool = True
    startup: float = 30.0
    stats: Path | None = None


def extrapolate(msg: Broadcast, t: float) -> Broadcast:
    """The last broadcast carried to time t: a moves along a_dot, a_dot is held (shape kept positive)."""
    age = t - msg.stamp
    a = msg.a + age * msg.a_dot
    a[3:] = np.maximum(a[3:], 1e-6)
    return Broadcast(stamp=t, a=a, a_dot=msg.a_dot, seq=msg.seq)


def decide(
    pose: Pose,
    last: Broadcast | None,
    scenario: Scenario,
    robot: Any,
    timeout: float,
    avoidance: Avoidance | None,
) -> tuple[Any, int]:
    """(GroundCommand or None to stop, flags) for this pose and the newest broadcast held."""
    if last is None or pose.stamp - last.stamp > timeout + 1e-9:
        return None, STOPPED
    flags = 0
    msg = last
    if pose.stamp - last.stamp > 1e-9:
        msg, flags = extrapolate(last, pose.stamp), EXTRAPOLATED
    if avoidance is None:
        cmd = ground_command(pose.q, pose.heading, msg, robot, scenario.controller.law)
    else:  # a robot in danger keeps only the non-compressive part of the field (``hold``)
        u_hat, danger = avoidance(pose.q, pose.neighbours)
        cmd = ground_command(pose.q, pose.heading, msg, robot, scenario.controller.law, u_hat, hold=danger)
    return cmd, flags


class RobotNode:
    """The robot's process state: the newest broadcast, the newest pose, and the two publishers."""

    def __init__(
        self, scenario: Scenario, options: RobotOptions, zcfg: ZenohConfig, keys: Keys, stop: StopFlag
    ) -> None:
        self.sc, self.opt, self.keys, self.stop = scenario, options, keys, stop
        self.robot = scenario.robot.build()
        self.avoidance = load_avoidance(scenario, self.robot)
        self.rng = np.random.default_rng([scenario.seed, options.robot_id, 7])
        self.counters = Counters()
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        self.last: Broadcast | None = None
        self.seen_seq = -1
        self.used_seq = -1
        self.pose: Pose | None = None
        self.dropped = self.computed = self.stopped = self.extrapolated = 0
        self.session = open_session(zcfg)
        rid = options.robot_id
        self.pub = self.session.declare_publisher(keys.wheels(rid))
        self.ros_pub = (
            self.session.declare_publisher(cdr.ros_topic_key(cdr.cmd_vel_topic(keys.team, rid)))
            if options.ros
            else None
        )
        self.bcast_in = Inbox(
            self.session,
            keys.broadcast,
            "broadcast",
            Broadcast.from_bytes,
            self.counters,
            on_message=self._on_broadcast,
            keep=False,
        )
        self.pose_in: Inbox[Pose] = Inbox(
            self.session, keys.pose(rid), "pose", Pose.from_bytes, self.counters
        )
        self.ctl_in = Inbox(
            self.session,
            keys.control("all"),
            "control",
            parse_stop,
            self.counters,
            on_message=lambda _k, m: self.stop.set() if m == "stop" else None,
            keep=False,
        )
        self.token = None

    # -- receiving -------------------------------------------------------------------------------------
    def _on_broadcast(self, _key: str, msg: Broadcast) -> None:
        with self.cond:
            self.seen_seq = max(self.seen_seq, msg.seq)
            if self.opt.drop > 0 and self.rng.random() < self.opt.drop:
                self.dropped += 1
            elif self.last is None or msg.stamp >= self.last.stamp:
                # the newest by the world's clock wins (a late, reordered one is not taken back)
                self.last = msg
            self.cond.notify_all()
            pose = self.pose
            if (
                self.opt.clock.kind == "wall"
                and pose is not None
                and self.last is msg
                and pose.stamp >= msg.stamp - 1e-9
            ):
                # real time: the pose of this tick is in, act on the broadcast at once
                self._publish(pose, ON_BROADCAST)
                self.used_seq = msg.seq

    # -- deciding and publishing -----------------------------------------------------------------------
    def _publish(self, pose: Pose, extra_flags: int = 0) -> None:
        """Decide and publish for ``pose`` (caller holds the lock)."""
        cmd, flags = decide(pose, self.last, self.sc, self.robot, self.opt.timeout, self.avoidance)
        flags |= extra_flags
        self.computed += 1
        if cmd is None:
            self.stopped += 1
            left = right = 0.0
            u_t = u_h = np.zeros(2)
        else:
            self.extrapolated += bool(flags & EXTRAPOLATED)
            left, right = float(cmd.left), float(cmd.right)
            u_t, u_h = np.asarray(cmd.u_tilde, float), np.asarray(cmd.u_hat, float)
        seq = -1 if self.last is None else self.last.seq
        msg = Wheels(
            stamp=pose.stamp,
            step=pose.step,
            robot=self.opt.robot_id,
            left=left,
            right=right,
            u_tilde=u_t,
            u_hat=u_h,
            bcast_seq=seq,
            flags=flags,
            sent_at=time.monotonic(),
        )
        self.pub.put(msg.to_bytes())
        if self.ros_pub is not None:
            v, omega = wheels_to_unicycle(left, right, self.robot.wheel_base)
            self.ros_pub.put(cdr.encode_twist((float(v), 0.0, 0.0), (0.0, 0.0, float(omega))))

    def _handshake(self) -> None:
        """Make sure the aerial robot knows this robot's subscription before the world counts it live:
        a query to the aerial robot travels the same link after the subscription's declaration."""
        deadline = time.monotonic() + self.opt.startup
        while not self.stop and time.monotonic() < deadline:
            try:
                replies = list(self.session.get(f"{self.keys.team}/aerial/ping", timeout=1.0))
            except Exception:
                replies = []
            if any(getattr(r, "ok", None) is not None for r in replies):
                return
            time.sleep(0.05)

    def run(self) -> int:
        self._handshake()
        self.token = self.session.liveliness().declare_token(self.keys.alive("robot", self.opt.robot_id))
        sim = self.opt.clock.kind == "sim"
        while not self.stop:
            got = self.pose_in.get(0.1)
            if got is None:
                continue
            pose = got[1]
            while True:  # only the newest pose matters
                newer = self.pose_in.get(0)
                if newer is None:
                    break
                pose = newer[1]
            with self.cond:
                self.pose = pose
                if sim:
                    if pose.bcast_seq > self.seen_seq:
                        # lock-step: the broadcast of this step is on its way; wait for it (or the deadline)
                        self.cond.wait_for(
                            lambda: self.seen_seq >= pose.bcast_seq or bool(self.stop),
                            timeout=self.opt.clock.deadline,
                        )
                    self._publish(pose)
                    continue
                # real time: one command per tick, on whichever of pose and broadcast comes second;
                # a pose whose broadcast is overdue by more than a period is answered alone
                last = self.last
                fresh = last is not None and last.stamp >= pose.stamp - 1e-9
                if fresh and last.seq != self.used_seq:
                    self._publish(pose, ON_BROADCAST)
                    self.used_seq = last.seq
                elif last is None or pose.stamp - last.stamp > 1.5 * self.sc.dt:
                    self._publish(pose)
        leaving = self.stop.signal is not None
        if leaving and self.pose is not None:
            with self.cond:
                p = self.pose
                self.pub.put(
                    Wheels(
                        stamp=p.stamp,
                        step=p.step,
                        robot=self.opt.robot_id,
                        left=0.0,
                        right=0.0,
                        flags=LEAVING | STOPPED,
                        sent_at=time.monotonic(),
                    ).to_bytes()
                )
        return 0

    def close(self) -> None:
        write_stats(self.opt.stats, self.stats())
        close_quietly(self.token, self.bcast_in, self.pose_in, self.ctl_in, self.pub, self.ros_pub)
        close_quietly(self.session)

    def stats(self) -> dict[str, Any]:
        return {
            "role": "robot",
            "id": self.opt.robot_id,
            "computed": self.computed,
            "stopped": self.stopped,
            "extrapolated": self.extrapolated,
            "broadcasts_dropped": self.dropped,
            "avoidance": self.avoidance is not None,
            **self.counters.as_dict(),
        }


def run_robot(scenario: Scenario, options: RobotOptions, zcfg: ZenohConfig, keys: Keys) -> int:
    return run_node(RobotNode, scenario, options, zcfg, keys)
