"""``skyherd robot``: one ground robot's controller as its own process.

It hears two things: the aerial robot's broadcast (the same for every robot) and the tracker's report
of its own pose and its neighbours' positions. From them it runs ``skyherd.ground.law.robot_step``, the
very function ``skyherd run`` evaluates on the stacked team (a single robot is its (2,) case), with its
own view of its neighbours for avoidance, and publishes its wheel speeds, also as a ROS 2 ``TwistStamped``
on ``/<team>/robot_<id>/cmd_vel`` the way rmw_zenoh publishes (``skyherd.transport.rmw_zenoh``: data key in
``ROS_DOMAIN_ID``, attachment on every sample, node and publisher liveliness tokens while it runs).
When it answers is the robot's half of the step's exchange (``skyherd.runtime.lockstep.RobotTurn``).

Faults it survives: a missed broadcast (it holds the last one and ``robot_step`` extrapolates a along a_dot
to the pose's time), no broadcast for longer than ``timeout`` (it stops: both wheels 0), and anything on its
keys that is not a valid message (counted, dropped). A lost link (no pose for longer than ``timeout``) is
logged and timed (``outages`` in its stats); Zenoh reconnects by itself and the robot answers the first
pose that arrives again. At start-up it waits for the world and the aerial robot, saying so every few
seconds, and gives up after ``startup`` seconds (``TransportError``: exit 2).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.errors import MessageError
from skyherd.ground.avoidance import SensedNeighbours
from skyherd.ground.law import GroundCommand, GroundConfig, robot_step, warm_up
from skyherd.model.diffdrive import wheels_to_unicycle
from skyherd.runtime.clock import ClockConfig, make_clock
from skyherd.runtime.common import StopFlag, parse_stop, run_node, say, wait_for_peers, write_stats
from skyherd.runtime.lockstep import RobotTurn
from skyherd.sim.compose import ground_config
from skyherd.sim.scenario import Scenario
from skyherd.transport import cdr
from skyherd.transport.broadcast import Broadcast
from skyherd.transport.messages import EXTRAPOLATED, LEAVING, ON_BROADCAST, STOPPED, Pose, Wheels
from skyherd.transport.rmw_zenoh import Qos, RosPublisher, domain_id
from skyherd.transport.ros2_topics import Topics, base_frame
from skyherd.transport.zenoh_bus import (
    Counters,
    Inbox,
    Keys,
    Liveliness,
    ZenohConfig,
    close_quietly,
    connect_report,
    open_session,
)


@dataclass(frozen=True)
class RobotOptions:
    """What a robot process needs besides the scenario."""

    robot_id: int
    clock: ClockConfig = field(default_factory=ClockConfig)
    timeout: float = 0.5
    """Seconds (of the pose's clock) without a fresh broadcast after which the robot stops."""
    drop: float = 0.0
    """Fraction of received broadcasts thrown away on arrival (a lossy link, seeded)."""
    ros: bool = True
    startup: float = 30.0
    stats: Path | None = None


def decide(pose: Pose, last: Broadcast | None, config: GroundConfig) -> tuple[GroundCommand, int]:
    """The robot's law (``robot_step``) for this pose, its own view of its neighbours and the newest
    broadcast held, and the flags that say how the broadcast was used (stopped, extrapolated)."""
    view = SensedNeighbours(pose.q, pose.neighbours)
    cmd = robot_step(pose.q, pose.heading, last, config, view, t=pose.stamp)
    flags = (STOPPED if cmd.stopped else 0) | (EXTRAPOLATED if cmd.extrapolated else 0)
    return cmd, flags


class RobotNode:
    """The robot's process state: the newest broadcast, the newest pose, and the two publishers."""

    def __init__(
        self, scenario: Scenario, options: RobotOptions, zcfg: ZenohConfig, keys: Keys, stop: StopFlag
    ) -> None:
        self.sc, self.opt, self.keys, self.stop = scenario, options, keys, stop
        self.robot = scenario.robot
        self.ground = ground_config(scenario, options.timeout)
        """This robot's law: body, field form, avoidance rule, broadcast timeout (``ground.law``)."""
        self.turn = RobotTurn(make_clock(options.clock, scenario.dt))
        self.rng = np.random.default_rng([scenario.seed, options.robot_id, 7])
        self.counters = Counters()
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        self.last: Broadcast | None = None
        self.pose: Pose | None = None
        self.dropped = self.computed = self.stopped = self.extrapolated = 0
        self.ros_refused = 0
        """Commands not published on the ROS key because v or omega was not finite."""
        rid = options.robot_id
        self.frame = base_frame(rid)
        ros_domain = domain_id() if options.ros else 0  # a bad ROS_DOMAIN_ID fails before any port opens
        self.session = open_session(zcfg)
        self.pub = self.session.declare_publisher(keys.wheels(rid))
        self.ros_pub: RosPublisher | None = None
        if options.ros:
            try:
                self.ros_pub = RosPublisher(
                    self.session,
                    Topics(keys.team).cmd_vel(rid),
                    cdr.TWIST_STAMPED_TYPE,
                    cdr.TWIST_STAMPED_HASH,
                    namespace=f"/{keys.team}",
                    node_name=f"robot_{rid}",
                    domain=ros_domain,
                    qos=Qos(reliable=True, depth=10),
                )
            except Exception:
                close_quietly(self.pub, self.session)
                raise
        self.bcast_in = Inbox(
            self.session,
            keys.broadcast,
            "broadcast",
            Broadcast.from_bytes,
            self.counters,
            on_message=self._on_broadcast,
            keep=False,
        )
        self.waiting: Pose | None = None
        """Lock-step: the pose received whose broadcast has not come yet (answered when it does)."""
        self.answered: Pose | None = None
        """Lock-step: the newest pose answered."""
        self.pose_in: Inbox[Pose] = Inbox(
            self.session,
            keys.pose(rid),
            "pose",
            Pose.from_bytes,
            self.counters,
            on_message=self._on_pose if self.turn.clock.lockstep else self._on_pose_now,
            keep=self.turn.clock.lockstep,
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
        self.zcfg = zcfg
        self.started = time.monotonic()
        self.live = Liveliness(self.session, keys)
        self.last_pose_at: float | None = None
        self.lost_at: float | None = None
        self.outages: list[float] = []
        """Wall seconds without a pose, one entry per lost link (longer than the timeout)."""

    # -- receiving -------------------------------------------------------------------------------------
    def _on_broadcast(self, _key: str, msg: Broadcast) -> None:
        with self.cond:
            self.turn.seen_seq = max(self.turn.seen_seq, msg.seq)
            if self.opt.drop > 0 and self.rng.random() < self.opt.drop:
                self.dropped += 1
            elif self.last is None or msg.stamp >= self.last.stamp:
                # the newest by the world's clock wins (a late, reordered one is not taken back)
                self.last = msg
            self.cond.notify_all()
            if self.turn.clock.lockstep:
                self._answer_if_ready()
            elif self.pose is not None and self.turn.on_broadcast(msg, self.last, self.pose):
                # real time: the pose of this tick is in, act on the broadcast at once
                self._publish(self.pose, ON_BROADCAST)

    def _on_pose(self, _key: str, pose: Pose) -> None:
        """Lock-step, on Zenoh's thread: answer the pose at once if its broadcast is in, else when it comes
        (``_on_broadcast``); the main loop answers it if the broadcast does not come within the window.
        Answering here saves the hand-over to the main thread (a wake-up per robot on each step's path)."""
        with self.cond:
            self.pose = self.waiting = pose
            self._answer_if_ready()

    def _on_pose_now(self, _key: str, pose: Pose) -> None:
        """Real time, on Zenoh's thread: take the pose and answer it now if its broadcast is in (else the
        broadcast's arrival answers it, ``_on_broadcast``). A pose older than the one held (reordered on
        the way) is dropped: only the newest matters."""
        with self.cond:
            if self.pose is not None and pose.stamp < self.pose.stamp:
                return
            self._link(True)
            self.pose = pose
            flags = self.turn.on_pose(pose, self.last)
            if flags is not None:
                self._publish(pose, flags)

    def _answered(self, pose: Pose) -> Callable[[], bool]:
        """Whether ``pose`` has been answered (by ``_on_pose`` or ``_on_broadcast``)."""
        return lambda: self.answered is pose

    def _answer_if_ready(self) -> None:
        """Lock-step (caller holds the lock): answer the waiting pose if its broadcast has come."""
        pose = self.waiting
        if pose is not None and self.turn.seen_seq >= pose.bcast_seq:
            self.waiting, self.answered = None, pose
            self._publish(pose, 0)

    # -- deciding and publishing -----------------------------------------------------------------------
    def _publish(self, pose: Pose, extra_flags: int = 0) -> None:
        """Decide and publish for ``pose`` (caller holds the lock)."""
        cmd, flags = decide(pose, self.last, self.ground)
        flags |= extra_flags
        self.computed += 1
        self.stopped += cmd.stopped
        self.extrapolated += cmd.extrapolated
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
            try:
                payload = cdr.encode_cmd_vel(pose.stamp, self.frame, float(v), float(omega))
            except MessageError:
                self.ros_refused += 1  # NaN / inf: never on the ROS key; the Wheels above are unchanged
            else:
                self.ros_pub.put(payload)

    def _aerial_answers(self) -> bool:
        """Whether the aerial robot answers a query: it then knows this robot's subscription (the query
        travels the same link after the subscription's declaration), before the world counts it live."""
        try:
            replies = list(self.session.get(f"{self.keys.team}/aerial/ping", timeout=0.5))
        except Exception:  # noqa: BLE001  (the aerial robot is not up yet: ask again)
            replies = []
        return any(getattr(r, "ok", None) is not None for r in replies)

    def _missing(self) -> list[str]:
        if self._aerial_answers():
            return []
        world = "seen" if self.live.is_alive("world") else "not seen either"
        return [f"the aerial robot (the world: {world})"]

    def _handshake(self) -> None:
        """Wait for the aerial robot (saying so every few seconds; ``startup`` at most)."""
        wait_for_peers(
            f"robot {self.opt.robot_id}",
            self._missing,
            lambda: connect_report(self.session, self.zcfg),
            self.opt.startup,
            self.stop,
        )

    def _first_pose(self) -> None:
        """Wait for the world's first pose, within what is left of ``startup``; say so every few seconds."""

        def missing() -> list[str]:
            if self.pose is not None or not self.pose_in.queue.empty():
                return []
            world = "its token is live" if self.live.is_alive("world") else "not seen"
            return [f"the world's first pose on {self.keys.pose(self.opt.robot_id)} (the world: {world})"]

        left = self.opt.startup - (time.monotonic() - self.started)
        wait_for_peers(
            f"robot {self.opt.robot_id}",
            missing,
            lambda: connect_report(self.session, self.zcfg),
            max(left, 0.0),
            self.stop,
            poll=0.02,
            whole=self.opt.startup,
        )

    def _link(self, got_pose: bool) -> None:
        """Real time: log and time a lost link (no pose for longer than the timeout, then the first pose
        again). In lock-step a pose comes when the world is ready: a gap there is no fault."""
        if self.turn.clock.lockstep:
            return
        now = time.monotonic()
        if got_pose:
            if self.lost_at is not None:
                gap = now - self.lost_at + self.opt.timeout
                self.outages.append(round(gap, 3))
                say(f"robot {self.opt.robot_id}", f"poses again after {gap:.2f} s without")
                self.lost_at = None
            self.last_pose_at = now
        elif self.lost_at is None and self.last_pose_at is not None:
            if now - self.last_pose_at > self.opt.timeout:
                self.lost_at = now
                say(
                    f"robot {self.opt.robot_id}",
                    f"no pose for {self.opt.timeout:g} s: link lost? (the world's watchdog stops the motors)",
                )

    def _warm_up(self) -> None:
        """What the law compiles on its first call costs its time before this robot is live."""
        warm_up(self.ground)

    def run(self) -> int:
        self._warm_up()
        self._handshake()
        self.token = self.session.liveliness().declare_token(self.keys.alive("robot", self.opt.robot_id))
        self._first_pose()
        while not self.stop:
            if not self.turn.clock.lockstep:
                # real time: poses are answered on arrival (``_on_pose_now``); here only the link is watched
                self.stop.event.wait(0.1)
                with self.cond:
                    self._link(False)
                continue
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
                # answered on arrival, or when its broadcast came (``_on_pose``); else after the window
                self.turn.wait_for_broadcast(self.cond, pose, self.stop.event, self._answered(pose))
                if self.answered is not pose:
                    self.waiting, self.answered = None, pose
                    self._publish(pose, 0)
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
        close_quietly(self.token, self.live, self.bcast_in, self.pose_in, self.ctl_in, self.pub, self.ros_pub)
        close_quietly(self.session)

    def stats(self) -> dict[str, Any]:
        return {
            "role": "robot",
            "id": self.opt.robot_id,
            "computed": self.computed,
            "stopped": self.stopped,
            "extrapolated": self.extrapolated,
            "broadcasts_dropped": self.dropped,
            "ros_published": 0 if self.ros_pub is None else self.ros_pub.seq,
            "ros_refused": self.ros_refused,
            "avoidance": self.ground.avoidance is not None,
            "outages": self.outages,
            **self.counters.as_dict(),
        }


def run_robot(scenario: Scenario, options: RobotOptions, zcfg: ZenohConfig, keys: Keys) -> int:
    return run_node(RobotNode, scenario, options, zcfg, keys)
