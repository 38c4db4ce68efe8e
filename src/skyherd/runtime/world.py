"""``skyherd world``: the simulated plant and the overhead tracker, standing in for real robots.

It owns the ``KinematicWorld`` (``make_world``, started from the same ``initial_poses`` as ``skyherd
run``) and, every step, tells the aerial robot what its camera sees (``ObservationMsg``), tells each
live robot its own pose and its neighbours' positions within ``sensing_radius`` (``Pose``), and takes
each robot's wheel speeds (``Wheels``). It records what happened for the run's artifacts.

Clocks:

* ``sim`` (lock-step): step k is integrated once the aerial robot has answered observation k and
  every live robot has answered pose k, or when ``deadline`` wall seconds have passed. Who is live is
  Zenoh's liveliness (a killed process's token disappears with its connection), so a dead process
  costs no waiting. With nobody failing, the run is deterministic.
* ``wall``: the world integrates every dt of real time with the newest commands it holds.

A robot whose process is gone has stopped motors (wheels 0) until it is back; a robot that is alive but
late keeps its last command. A robot that announces it is leaving is taken out of the world; a robot
that appears under a new id is put into it, clear of the others.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from skyherd.aerial.estimator import Observation, TruthEstimator
from skyherd.runtime.common import ClockConfig, StopFlag, run_node, write_stats
from skyherd.sim import metrics
from skyherd.sim.scenario import Scenario
from skyherd.sim.simulator import initial_poses
from skyherd.transport.broadcast import Broadcast
from skyherd.transport.messages import (
    BLACKOUT,
    LEAVING,
    ON_BROADCAST,
    STOPPED,
    AerialState,
    ObservationMsg,
    Pose,
    Wheels,
)
from skyherd.transport.zenoh_bus import (
    Counters,
    Inbox,
    Keys,
    Liveliness,
    TransportError,
    ZenohConfig,
    close_quietly,
    open_session,
)
from skyherd.world import make_world


@dataclass(frozen=True)
class WorldOptions:
    clock: ClockConfig = ClockConfig()
    sensing_radius: float | None = None
    """Neighbours within this distance of a robot's reference point are in its pose message, m
    [default: the avoidance rule's sensing radius, or 2 m with avoidance off]."""
    expect: int | None = None
    """Robots that must be live before step 0 (default: the scenario's count)."""
    startup: float = 90.0
    record: Path | None = None
    """Where the run's record goes (``.npz``, with a ``.json`` beside it)."""
    stats: Path | None = None
    holds: tuple[float, ...] = ()
    """Lock-step: times at which the world stops and waits for a ``go`` (the launcher's fault times)."""


@dataclass
class _Step:
    t: float
    ids: np.ndarray
    q: np.ndarray
    pose: np.ndarray
    wheels: np.ndarray
    u_tilde: np.ndarray
    u_hat: np.ndarray
    flags: np.ndarray
    a: np.ndarray
    a_des: np.ndarray
    a_est: np.ndarray
    a_dot: np.ndarray
    aerial: np.ndarray
    n_seen: int
    extra: dict[str, float] = field(default_factory=dict)


class WorldNode:
    def __init__(
        self, scenario: Scenario, options: WorldOptions, zcfg: ZenohConfig, keys: Keys, stop: StopFlag
    ) -> None:
        self.sc, self.opt, self.keys, self.stop = scenario, options, keys, stop
        self.robot = scenario.robot.build()
        self.trajectory = scenario.build_trajectory(self.robot)
        self.dt = scenario.dt
        rng = np.random.default_rng(scenario.seed)
        self.world = make_world(scenario, initial_poses(scenario, rng), self.robot)
        self.ids: list[int] = list(range(scenario.robots))
        self.truth = TruthEstimator()
        # the robots sense as far as their avoidance rule needs (its own radius) unless told otherwise
        rule_radius = float(scenario.avoidance_config(self.robot).radius)
        self.radius = options.sensing_radius or rule_radius
        self.counters = Counters()
        self.last_cmd: dict[int, Wheels] = {}
        self.leaving: set[int] = set()
        self.departed: set[int] = set()
        self.events: list[dict[str, Any]] = []
        self.latest_bcast: Broadcast | None = None
        self.bcast_count = 0
        self.aerial_pos = np.array(scenario.aerial.start, dtype=float)
        self.aerial_known = False
        self.n_seen = 0
        self.pub_times: dict[int, float] = {}
        self.cmd_times: list[tuple[int, float]] = []
        self.deadline_misses = 0
        self.session = open_session(zcfg)
        self.obs_pub = self.session.declare_publisher(keys.obs)
        self.status_pub = self.session.declare_publisher(keys.status)
        self.ctl_pub = self.session.declare_publisher(keys.control("all"))
        self.pose_pubs: dict[int, Any] = {}
        self.wheels_in: Inbox[Wheels] = Inbox(
            self.session, keys.wheels("*"), "wheels", Wheels.from_bytes, self.counters
        )
        self.state_in: Inbox[AerialState] = Inbox(
            self.session, keys.aerial_state, "aerial state", AerialState.from_bytes, self.counters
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
        self.returns: dict[str, float] = {}
        self.holds = sorted(options.holds) if options.clock.kind == "sim" else []
        self.go = threading.Event()
        self.go_t: float | None = None
        self.ctl_in = Inbox(
            self.session,
            keys.control("world"),
            "control",
            _control,
            self.counters,
            on_message=self._on_control,
            keep=False,
        )
        self.live = Liveliness(self.session, keys, on_change=self._on_live)
        self.records: list[_Step] = []

    # -- callbacks -------------------------------------------------------------------------------------
    def _on_broadcast(self, _key: str, msg: Broadcast) -> None:
        self.bcast_count += 1
        if self.latest_bcast is None or msg.stamp >= self.latest_bcast.stamp:
            self.latest_bcast = msg

    def _on_control(self, _key: str, msg: Any) -> None:
        if msg == "stop":
            self.stop.set()
        elif "go" in msg:
            self.go_t = float(msg["go"])
            self.go.set()
        else:
            self.returns[str(msg["return"])] = float(msg["at"])

    def _hold(self, k: int, t: float) -> None:
        """Lock-step: at a hold time, wait (up to ``startup`` s) until the launcher has done its faults."""
        if not self.holds or t < self.holds[0] - 1e-9:
            return
        while self.holds and t >= self.holds[0] - 1e-9:
            self.holds.pop(0)
        self._status(k, t, "hold")
        end = time.monotonic() + self.opt.startup
        while not self.stop and time.monotonic() < end:
            if self.go.wait(0.05):
                self.go.clear()
                if self.go_t is not None and abs(self.go_t - t) < 1e-9:
                    return

    def _await_returns(self, t: float) -> None:
        """Lock-step: a process announced to (re)start at time t holds the world there until it is live,
        so that its start-up time, in wall seconds, is no time at all on the simulated clock."""
        due = [name for name, at in list(self.returns.items()) if at <= t + 1e-9]
        if due:
            self._status(int(round(t / self.dt)), t, "running")
        for name in due:
            self.live.wait_for(lambda alive: name in alive or bool(self.stop), self.opt.startup)
            self.returns.pop(name, None)

    def _on_live(self, name: str, up: bool) -> None:
        self.events.append({"wall": time.monotonic(), "who": name, "up": up})
        if not up and name.startswith("robot/"):
            try:
                self.departed.discard(int(name.split("/")[1]))
            except ValueError:
                pass

    # -- membership ------------------------------------------------------------------------------------
    def _membership(self, alive: set[int]) -> None:
        """Take out robots that left, put in robots that appeared; rebuild the world only if needed."""
        gone = [i for i in self.ids if i in self.leaving]
        new = sorted(
            i for i in alive if i not in self.ids and i not in self.departed and i not in self.leaving
        )
        if not gone and not new:
            self.leaving.clear()
            return
        poses = self.world.poses()
        keep = [r for r, i in enumerate(self.ids) if i not in self.leaving]
        ids = [self.ids[r] for r in keep]
        poses = poses[keep]
        for i in new:
            poses = np.vstack([poses, self._spawn_pose(poses)])
            ids.append(i)
        if len(ids) < 3:
            self.counters.errors.append(f"team would shrink to {len(ids)} robots; kept as is")
            self.leaving.clear()
            return
        for i in gone:
            self.departed.add(i)
            self.last_cmd.pop(i, None)
        self.leaving.clear()
        self.ids = ids
        self.world = make_world(self.sc, poses, self.robot)

    def _spawn_pose(self, poses: np.ndarray) -> np.ndarray:
        """A start just outside the team, on the side facing +x, clear of every robot by 4 epsilon."""
        q = poses[:, :2] + self.robot.offset * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        centre = q.mean(axis=0)
        reach = float(np.max(np.linalg.norm(q - centre, axis=1))) + 4 * self.robot.epsilon
        for angle in np.linspace(0, 2 * np.pi, 24, endpoint=False):
            p = centre + reach * np.array([np.cos(angle), np.sin(angle)])
            if np.min(np.linalg.norm(q - p, axis=1)) > 4 * self.robot.epsilon:
                return np.array([p[0] - self.robot.offset, p[1], 0.0])
        return np.array([centre[0] + reach + 1.0, centre[1], 0.0])

    # -- one step --------------------------------------------------------------------------------------
    def _pose_pub(self, i: int) -> Any:
        pub = self.pose_pubs.get(i)
        if pub is None:
            pub = self.pose_pubs[i] = self.session.declare_publisher(self.keys.pose(i))
        return pub

    def _publish(self, k: int, t: float, alive: set[int], bcast_seq: int) -> list[int]:
        q, h = self.world.q, self.world.heading
        targets = [r for r, i in enumerate(self.ids) if i in alive]
        if not targets:
            return []
        tree = cKDTree(q)
        near = tree.query_ball_point(q[targets], self.radius)
        for r, nb in zip(targets, near):
            others = [j for j in nb if j != r]
            msg = Pose(
                stamp=t,
                step=k,
                robot=self.ids[r],
                q=q[r],
                heading=h[r],
                neighbours=q[others],
                bcast_seq=bcast_seq,
            )
            self._pose_pub(self.ids[r]).put(msg.to_bytes())
        return [self.ids[r] for r in targets]

    def _observe(self, k: int, t: float) -> None:
        aerial = self.aerial_pos if self.aerial_known else np.full(3, np.nan)
        self.obs_pub.put(
            ObservationMsg(
                stamp=t, step=k, q=self.world.q, heading=self.world.heading, aerial=aerial
            ).to_bytes()
        )

    def _take_wheels(self, msg: Wheels) -> None:
        if msg.flags & LEAVING:
            self.leaving.add(msg.robot)
        if msg.flags & ON_BROADCAST and msg.bcast_seq >= 0:
            self.cmd_times.append((msg.bcast_seq, msg.sent_at))

    def _take_state(self, st: AerialState) -> None:
        self.aerial_pos = st.position.copy()
        self.aerial_known = True
        self.n_seen = st.n_seen
        if not st.flags & BLACKOUT:
            self.pub_times[st.seq] = st.sent_at

    def _wait_aerial(self, k: int) -> AerialState | None:
        end = time.monotonic() + self.opt.clock.deadline
        while time.monotonic() < end and not self.stop:
            got = self.state_in.get(0.005)
            if got is not None:
                self._take_state(got[1])
                if got[1].seq == k:
                    return got[1]
            elif not self.live.is_alive("aerial"):
                return None
        self.deadline_misses += 1
        return None

    def _wait_wheels(self, k: int, pending: set[int], got: dict[int, Wheels]) -> None:
        end = time.monotonic() + self.opt.clock.deadline
        while pending and not self.stop:
            remaining = end - time.monotonic()
            if remaining <= 0:
                self.deadline_misses += 1
                return
            item = self.wheels_in.get(min(remaining, 0.005))
            if item is None:
                pending &= self.live.robots()
                continue
            msg = item[1]
            self._take_wheels(msg)
            if msg.step == k and msg.robot in pending:
                got[msg.robot] = msg
                pending.discard(msg.robot)

    def _apply(self, t: float, alive: set[int], got: dict[int, Wheels]) -> tuple[np.ndarray, np.ndarray]:
        """Wheel speeds per row: this step's answer, else the last one held while alive, else stopped."""
        n = len(self.ids)
        wheels, u_t, u_h = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
        flags = np.zeros(n, dtype=np.int64)
        for r, i in enumerate(self.ids):
            msg = got.get(i)
            if msg is not None:
                self.last_cmd[i] = msg
            elif i in alive:
                msg = self.last_cmd.get(i)
            if msg is None:
                flags[r] = STOPPED | 256  # 256: no controller
                continue
            wheels[r] = (msg.left, msg.right)
            u_t[r], u_h[r], flags[r] = msg.u_tilde, msg.u_hat, msg.flags
        self._cmd = (wheels, u_t, u_h, flags)
        return wheels[:, 0].copy(), wheels[:, 1].copy()

    def _record(self, k: int, t: float, wall: float, alive: set[int]) -> None:
        q = self.world.q.copy()
        wheels, u_t, u_h, flags = self._cmd
        a = self.truth.estimate(Observation(t, q, self.aerial_pos, heading=self.world.heading)).a
        a_des, _ = self.trajectory(t)
        b = self.latest_bcast
        a_est = b.a if b is not None else np.full(5, np.nan)
        a_dot = b.a_dot if b is not None else np.full(5, np.nan)
        age = t - b.stamp if b is not None else np.inf
        moving = int(np.count_nonzero(np.any(wheels != 0, axis=1)))
        self.records.append(
            _Step(
                t,
                np.array(self.ids),
                q,
                self.world.poses(),
                wheels,
                u_t,
                u_h,
                flags,
                a,
                np.asarray(a_des, float),
                a_est.copy(),
                a_dot.copy(),
                self.aerial_pos.copy(),
                self.n_seen,
                {
                    "alive": len(alive & set(self.ids)),
                    "moving": moving,
                    "stopped": int(np.count_nonzero(flags & STOPPED)),
                    "bcast_age": age,
                    "step_wall": wall,
                    "aerial_alive": float(self.live.is_alive("aerial")),
                },
            )
        )

    def _status(self, k: int, t: float, state: str = "running") -> None:
        self.status_pub.put(json.dumps({"state": state, "step": k, "t": t, "robots": len(self.ids)}).encode())

    # -- the loops -------------------------------------------------------------------------------------
    def wait_for_team(self) -> None:
        expect = self.sc.robots if self.opt.expect is None else self.opt.expect
        want = {f"robot/{i}" for i in range(expect)} | {"aerial"}
        deadline = time.monotonic() + self.opt.startup
        ready = False
        while not ready and not self.stop and time.monotonic() < deadline:  # polled, so a stop ends the wait
            ready = self.live.wait_for(
                lambda alive: want <= alive, min(0.1, max(deadline - time.monotonic(), 0.0))
            )
        if not ready and not self.stop:
            missing = sorted(want - self.live.snapshot())
            raise TransportError(
                f"world: after {self.opt.startup:g} s still waiting for {', '.join(missing[:8])}"
                + (" ..." if len(missing) > 8 else "")
            )

    def run(self) -> int:
        self._status(-1, 0.0, "waiting")
        self.wait_for_team()
        if self.opt.clock.kind == "sim":
            self._run_lockstep()
        else:
            self._run_wall()
        if self.stop and len(self.records) < self.sc.steps:
            # stopped before the end (Ctrl-C, SIGTERM or a stop message): say so, with the shell's code
            self._status(len(self.records), len(self.records) * self.dt, "stopped")
            return 130
        self._status(len(self.records), len(self.records) * self.dt, "done")
        return 0

    def _run_lockstep(self) -> None:
        for k in range(self.sc.steps):
            if self.stop:
                break
            w0 = time.perf_counter()
            t = k * self.dt
            self._hold(k, t)
            self._await_returns(t)
            self._drain()
            alive = self.live.robots()
            self._membership(alive)
            self._observe(k, t)
            st = self._wait_aerial(k) if self.live.is_alive("aerial") else None
            if st is not None and not st.flags & BLACKOUT:
                bcast_seq = k
            else:
                bcast_seq = self.latest_bcast.seq if self.latest_bcast is not None else -1
            targets = self._publish(k, t, alive, bcast_seq)
            got: dict[int, Wheels] = {}
            self._wait_wheels(k, set(targets), got)
            left, right = self._apply(t, self.live.robots(), got)
            self._record(k, t, time.perf_counter() - w0, alive)
            self.world.step(left, right, self.dt)
            self._status(k, t)

    def _drain(self) -> None:
        while (item := self.wheels_in.get(0)) is not None:
            msg = item[1]
            self._take_wheels(msg)
            if msg.robot in self.ids:
                prev = self.last_cmd.get(msg.robot)
                if prev is None or msg.step >= prev.step or msg.sent_at > prev.sent_at:
                    self.last_cmd[msg.robot] = msg
        while (item := self.state_in.get(0)) is not None:
            self._take_state(item[1])

    def _run_wall(self) -> None:
        tick = time.monotonic()
        for k in range(self.sc.steps):
            if self.stop:
                break
            w0 = time.perf_counter()
            t = k * self.dt
            self._drain()
            alive = self.live.robots()
            self._membership(alive)
            self._observe(k, t)
            bcast_seq = self.latest_bcast.seq if self.latest_bcast is not None else -1
            self._publish(k, t, alive, bcast_seq)
            tick += self.dt
            delay = tick - time.monotonic()
            if delay > 0:
                self.stop.event.wait(delay)
            else:
                self.deadline_misses += 1
            self._drain()
            left, right = self._apply(t, self.live.robots(), {})
            self._record(k, t, time.perf_counter() - w0, alive)
            self.world.step(left, right, self.dt)
            if k % 5 == 0:
                self._status(k, t)

    # -- the record ------------------------------------------------------------------------------------
    def arrays(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(trajectory arrays as ``skyherd run`` writes them, transport arrays). Robots absent at a step
        are NaN in the per-robot arrays (slots are robot ids)."""
        recs = self.records
        slots = max(int(r.ids.max()) for r in recs) + 1 if recs else 0
        T = len(recs)

        def per_robot(name: str, width: int, fill: float) -> np.ndarray:
            out = np.full((T, slots, width), fill)
            for k, r in enumerate(recs):
                out[k, r.ids] = getattr(r, name)
            return out

        arrays = {
            "t": np.array([r.t for r in recs]),
            "q": per_robot("q", 2, np.nan),
            "pose": per_robot("pose", 3, np.nan),
            "a": np.array([r.a for r in recs]),
            "a_des": np.array([r.a_des for r in recs]),
            "a_est": np.array([r.a_est for r in recs]),
            "a_dot_cmd": np.array([r.a_dot for r in recs]),
            "u_tilde": per_robot("u_tilde", 2, np.nan),
            "u_hat": per_robot("u_hat", 2, np.nan),
            "aerial": np.array([r.aerial for r in recs]),
            "wheels": per_robot("wheels", 2, np.nan),
            "n_seen": np.array([r.n_seen for r in recs]),
        }
        flags = np.full((T, slots), -1, dtype=np.int64)
        for k, r in enumerate(recs):
            flags[k, r.ids] = r.flags
        transport = {key: np.array([r.extra[key] for r in recs]) for key in recs[0].extra} if recs else {}
        transport["flags"] = flags
        transport["present"] = np.array([len(r.ids) for r in recs])
        eps2 = 2 * self.robot.epsilon
        nn_min, coll = np.empty(T), np.empty(T, dtype=np.int64)
        for k, r in enumerate(recs):
            nn = metrics.nearest_neighbour_distances(r.q)
            nn_min[k], coll[k] = nn.min(), np.count_nonzero(nn < eps2)
        transport["min_separation"], transport["collisions"] = nn_min, coll
        return arrays, transport

    def latencies(self) -> np.ndarray:
        """Seconds from the aerial robot's publish of broadcast s to a robot's wheel command computed on
        it."""
        lat = [sent - self.pub_times[s] for s, sent in self.cmd_times if s in self.pub_times]
        return np.array(lat, dtype=float)

    def write_record(self) -> None:
        if self.opt.record is None or not self.records:
            return
        arrays, transport = self.arrays()
        path = Path(self.opt.record)
        np.savez_compressed(
            path,
            **{f"traj_{k}": v for k, v in arrays.items()},
            **{f"net_{k}": v for k, v in transport.items()},
            latency=self.latencies(),
        )
        t0 = min((e["wall"] for e in self.events), default=0.0)
        info = {
            "broadcasts_received": self.bcast_count,
            "broadcast_bytes_received": self.counters.payload_bytes.get("broadcast", 0),
            "deadline_misses": self.deadline_misses,
            "steps": len(self.records),
            "dt": self.dt,
            "clock": self.opt.clock.kind,
            "sensing_radius": self.radius,
            "liveliness": [{**e, "wall": e["wall"] - t0} for e in self.events[-200:]],
            **self.counters.as_dict(),
        }
        path.with_suffix(".json").write_text(json.dumps(info, indent=1, default=float) + "\n")

    def close(self) -> None:
        try:
            self.ctl_pub.put(b"stop")
        except Exception:
            pass
        try:
            self.write_record()
        finally:
            write_stats(
                self.opt.stats,
                {
                    "role": "world",
                    "steps": len(self.records),
                    "deadline_misses": self.deadline_misses,
                    **self.counters.as_dict(),
                },
            )
            close_quietly(
                self.live,
                self.wheels_in,
                self.state_in,
                self.bcast_in,
                self.ctl_in,
                self.obs_pub,
                self.status_pub,
                self.ctl_pub,
                *self.pose_pubs.values(),
            )
            close_quietly(self.session)


def _control(data: bytes) -> Any:
    """``stop``; ``{"go": t}`` (leave a hold); or ``{"return": "robot/3", "at": 12.0}``: that process
    will be live again from t = 12."""
    text = bytes(data).decode("ascii")
    if text == "stop":
        return text
    msg = json.loads(text)
    if isinstance(msg, dict) and isinstance(msg.get("go"), (int, float)):
        return msg
    if (
        not isinstance(msg, dict)
        or not isinstance(msg.get("return"), str)
        or not isinstance(msg.get("at"), (int, float))
    ):
        raise ValueError(f"unknown control {text[:40]!r}")
    return msg


def run_world(scenario: Scenario, options: WorldOptions, zcfg: ZenohConfig, keys: Keys) -> int:
    return run_node(WorldNode, scenario, options, zcfg, keys)
