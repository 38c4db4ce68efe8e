"""``skyherd aerial``: the aerial robot as its own process (estimation, trajectory, Eq. 20, the broadcast).

On each observation of the team it runs what ``Simulation.step`` runs for the aerial robot, with the
same objects: ``make_estimator`` -> the scenario's trajectory -> ``AbstractController.command`` -> one
``Broadcast``, then ``AerialRobot.step`` towards the team's mean (Eq. 4) at the altitude policy's z.
It also publishes its own telemetry (``AerialState``) for the world's record; robots never read it.

A restarted aerial robot resumes from its last reported position (the world carries it in the
observation: a process restart does not move the vehicle). A ``blackout`` window withholds the
broadcast (a radio outage) while everything else goes on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.aerial.broadcast import SIZE, Broadcast
from skyherd.aerial.controller import AbstractController
from skyherd.aerial.estimator import Observation, make_estimator
from skyherd.aerial.flight import AerialRobot
from skyherd.aerial.perception import make_altitude_policy
from skyherd.runtime.common import ClockConfig, StopFlag, write_stats
from skyherd.sim.scenario import Scenario
from skyherd.transport.messages import BLACKOUT, AerialState, ObservationMsg
from skyherd.transport.zenoh_bus import Counters, Inbox, Keys, ZenohConfig, close_quietly, open_session


@dataclass(frozen=True)
class AerialOptions:
    clock: ClockConfig = ClockConfig()
    blackout: tuple[float, float] | None = None
    """[t0, t1) of the observation clock during which no broadcast is sent."""
    stats: Path | None = None


class AerialNode:
    def __init__(
        self, scenario: Scenario, options: AerialOptions, zcfg: ZenohConfig, keys: Keys, stop: StopFlag
    ) -> None:
        self.sc, self.opt, self.keys, self.stop = scenario, options, keys, stop
        self.robot = scenario.robot.build()
        self.trajectory = scenario.trajectory.build()
        self.controller = AbstractController(scenario.controller.build(self.robot))
        self.estimator = make_estimator(scenario.estimator, scenario=scenario, robot=self.robot)
        self.altitude = make_altitude_policy(scenario)
        self.aerial = AerialRobot(scenario.aerial.build())
        self.resumed = False
        self.shape_raised = 0
        self.counters = Counters()
        self.sent = self.bytes_sent = self.withheld = 0
        self.session = open_session(zcfg)
        self.pub = self.session.declare_publisher(keys.broadcast)
        self.state_pub = self.session.declare_publisher(keys.aerial_state)
        self.obs_in: Inbox[ObservationMsg] = Inbox(
            self.session, keys.obs, "observation", ObservationMsg.from_bytes, self.counters
        )
        self.ctl_in = Inbox(
            self.session,
            keys.control("all"),
            "control",
            _control,
            self.counters,
            on_message=lambda _k, m: self.stop.set(),
            keep=False,
        )
        self.ping = self.session.declare_queryable(f"{keys.team}/aerial/ping", self._pong)
        self.token = self.session.liveliness().declare_token(keys.alive("aerial"))

    def _pong(self, query: Any) -> None:
        try:
            query.reply(f"{self.keys.team}/aerial/ping", b"ok")
        except Exception:
            pass

    def handle(self, obs: ObservationMsg) -> None:
        """One control period of the aerial robot (the aerial half of ``Simulation.step``)."""
        if not self.resumed:
            self.resumed = True
            if np.all(np.isfinite(obs.aerial)):
                self.aerial.position = np.asarray(obs.aerial, dtype=float).copy()
        t = obs.stamp
        position = self.aerial.position.copy()
        yaw = self.sc.perception.aerial_yaw(t)
        est = self.estimator.estimate(Observation(t, obs.q, position, heading=obs.heading, aerial_yaw=yaw))
        a_des, a_dot_des = self.trajectory(t)
        has_est = bool(np.all(np.isfinite(est.a)))
        if has_est:
            a_cmd, a_dot_cmd = a_des, a_dot_des
            if getattr(getattr(self.sc, "avoidance", None), "packing_bound", False):
                # a commanded shape too small to pack the robots seen is raised (as Simulation.step does)
                from skyherd.aerial.admissible import admissible_command

                a_cmd, a_dot_cmd, raised = admissible_command(
                    np.asarray(a_des, dtype=float),
                    np.asarray(a_dot_des, dtype=float),
                    int(est.n_seen),
                    self.sc.packing_radius(self.robot),
                )
                self.shape_raised += int(bool(raised))
            a_b, a_dot = self.controller.command(est.a, a_cmd, a_dot_cmd)
        else:  # nothing seen yet: hold the team still (as Simulation.step does)
            a_b, a_dot = np.asarray(a_des, dtype=float), np.zeros(5)
        flags = 0
        bo = self.opt.blackout
        if bo is not None and bo[0] - 1e-9 <= t < bo[1] - 1e-9:
            flags |= BLACKOUT
            self.withheld += 1
        payload = Broadcast(stamp=t, a=a_b, a_dot=a_dot, seq=obs.step).to_bytes()
        sent_at = time.monotonic()
        if not flags & BLACKOUT:
            self.pub.put(payload)
            self.sent += 1
            self.bytes_sent += SIZE
        self.state_pub.put(
            AerialState(
                stamp=t,
                seq=obs.step,
                n_seen=est.n_seen,
                position=position,
                a_des=a_des,
                sent_at=sent_at,
                flags=flags,
            ).to_bytes()
        )
        z_des = None
        if self.altitude is not None:
            z_des = self.altitude.z_des(est.a, est.n_seen, getattr(self.estimator, "n_cut", 0), position, yaw)
        self.aerial.step(est.a[:2] if has_est else position[:2], self.sc.dt, z_des=z_des)

    def run(self) -> int:
        wall = self.opt.clock.kind == "wall"
        while not self.stop:
            got = self.obs_in.get(0.1)
            if got is None:
                continue
            obs = got[1]
            while wall:  # in real time only the newest observation is worth acting on
                newer = self.obs_in.get(0)
                if newer is None:
                    break
                obs = newer[1]
            try:
                self.handle(obs)
            except Exception as err:  # a degenerate observation must not end the process
                self.counters.errors.append(f"step {obs.step}: {err}")
        return 0

    def close(self) -> None:
        write_stats(
            self.opt.stats,
            {
                "role": "aerial",
                "broadcasts": self.sent,
                "broadcast_bytes": self.bytes_sent,
                "bytes_per_broadcast": SIZE,
                "withheld": self.withheld,
                "shape_raised": self.shape_raised,
                **self.counters.as_dict(),
            },
        )
        close_quietly(self.token, self.ping, self.obs_in, self.ctl_in, self.pub, self.state_pub)
        close_quietly(self.session)


def _control(data: bytes) -> str:
    text = bytes(data).decode("ascii")
    if text != "stop":
        raise ValueError(f"unknown control {text[:20]!r}")
    return text


def run_aerial(scenario: Scenario, options: AerialOptions, zcfg: ZenohConfig, keys: Keys) -> int:
    stop = StopFlag().install()
    node = AerialNode(scenario, options, zcfg, keys, stop)
    try:
        return node.run()
    finally:
        node.close()
