"""``skyherd bench --transport``: the launch's hop against a bare Zenoh fan-out of the same shape.

The bare fan-out (``bare_fanout``) has the launch's processes and payloads and nothing of skyherd's work:
one publisher process sends a broadcast-size payload (``Broadcast``, 104 bytes) at the launch's rate to
``subscribers`` subscribers spread over ``processes`` worker processes; each answers with a wheel-command-
size payload (``Wheels``, 96 bytes) to one collector (this process). Every process is a Zenoh peer on
127.0.0.1 (``ZenohConfig``: no scouting), as in a launch: the publisher and the collector listen, the
workers connect to both. Each sample is stamped with ``time.monotonic`` (one clock for every process on
this machine), so two latencies are measured per answer: publish -> answer sent (the launch's definition
of latency, ``WorldNode.latencies``) and publish -> answer received (the round trip).

The skyherd hop (``skyherd_hop``) is a real ``launch`` on the wall clock; its latency is the world's own
(aerial publish of broadcast s -> a robot's wheel command computed on it), its missed ticks the world's
deadline misses. ``lockstep_cost`` times a short lock-step launch and reads the world's split of a step
(``phases_ms`` in its ``world.json``).

The workers are ``python -m skyherd.runtime.transport_bench worker ...`` (and ``publisher ...``).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from skyherd.errors import ConfigurationError, TransportError
from skyherd.transport.broadcast import SIZE as BROADCAST_SIZE
from skyherd.transport.messages import POSE_HEADER, WHEELS_SIZE
from skyherd.transport.zenoh_bus import ZenohConfig, close_quietly, free_port, loopback, open_session

KEY = "skyherd_bench"
"""The key prefix of the bare fan-out (no launch uses it)."""
_TICK = struct.Struct("<qd")  # seq, publish time (monotonic s); padded to the broadcast's size
_ANSWER = struct.Struct("<qqdd")  # seq, subscriber, publish time, answer-sent time; padded to the wheels'
WARM = -1
"""The sequence number of the warm-up samples sent until every subscriber has answered one."""


def distribution(seconds: NDArray[np.float64], missed: int) -> dict[str, Any]:
    """p50, p90, p99 and max in ms of latencies given in seconds, their count, and the missed ticks."""
    ms = np.asarray(seconds, dtype=float) * 1e3
    if ms.size == 0:
        return {"p50": None, "p90": None, "p99": None, "max": None, "samples": 0, "missed_ticks": missed}
    p50, p90, p99 = (float(v) for v in np.percentile(ms, [50, 90, 99]))
    return {
        "p50": p50,
        "p90": p90,
        "p99": p99,
        "max": float(ms.max()),
        "samples": int(ms.size),
        "missed_ticks": int(missed),
    }


@dataclass(frozen=True)
class FanoutConfig:
    """The shape of the bare fan-out: a 25-robot launch's by default (25 robots in 25 processes)."""

    subscribers: int = 25
    processes: int | None = None
    """Worker processes the subscribers are spread over [default: one per subscriber, as in a launch]."""
    rate: float = 50.0
    """Broadcasts per second (the launch's 1 / dt)."""
    duration: float = 4.0
    """Seconds of timed broadcasts (after every subscriber has answered a warm-up)."""
    startup: float = 120.0
    pattern: Literal["fanout", "launch"] = "fanout"
    """``fanout``: one publisher's broadcast to every subscriber, one answer each. ``launch``: a launch's
    messages without its work (``launch_pattern``)."""
    pose_bytes: tuple[int, ...] = ()
    """``launch``: each subscriber's pose payload, bytes [default: a pose with no neighbours]."""
    observation_bytes: int = 0
    """``launch``: the world's observation to the aerial process, bytes [default: a pose's header]."""

    def __post_init__(self) -> None:
        if self.pattern not in ("fanout", "launch"):
            raise ConfigurationError(f"pattern must be 'fanout' or 'launch', got {self.pattern!r}")
        if self.pose_bytes and len(self.pose_bytes) != self.subscribers:
            raise ConfigurationError(
                f"pose_bytes needs one size per subscriber ({self.subscribers}), got {len(self.pose_bytes)}"
            )
        if self.subscribers < 1:
            raise ConfigurationError(f"subscribers must be at least 1, got {self.subscribers}")
        if self.processes is not None and not 1 <= self.processes <= self.subscribers:
            raise ConfigurationError(
                f"processes must be between 1 and the {self.subscribers} subscribers, got {self.processes}"
            )
        for name, value in (("rate", self.rate), ("duration", self.duration), ("startup", self.startup)):
            if not (np.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be a positive number, got {value!r}")

    @property
    def workers(self) -> int:
        return self.subscribers if self.processes is None else self.processes

    @property
    def ticks(self) -> int:
        return max(1, round(self.duration * self.rate))


def _spawn(role: str, *args: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-m", "skyherd.runtime.transport_bench", role, *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )


def _collector(answers: list[tuple[int, int, float, float, float]], warm: set[int]) -> Callable[[Any], None]:
    """The callback of the answers' subscriber: a warm-up answer marks its subscriber warm; a timed one is
    kept with the time it arrived (seq, subscriber, publish time, answer-sent time, received time)."""

    def on_answer(sample: Any) -> None:
        now = time.monotonic()
        seq, sub, t_pub, t_sent = _ANSWER.unpack_from(sample.payload.to_bytes())
        if seq == WARM:
            warm.add(sub)
        else:
            answers.append((seq, sub, t_pub, t_sent, now))

    return on_answer


def _await_warm(
    warm: set[int],
    n: int,
    procs: list[subprocess.Popen[bytes]],
    startup: float,
    what: str,
    poke: Callable[[], None],
) -> None:
    """Wait until all n subscribers have answered a warm-up (``poke``, every 20 ms, sends one if this
    process is the one that sends them); a bench process that ends, or ``startup`` s passing, fails."""
    end = time.monotonic() + startup
    while len(warm) < n:
        if time.monotonic() > end:
            raise TransportError(f"{what}: {len(warm)} of {n} subscribers answered within {startup:g} s")
        if any(p.poll() is not None for p in procs):
            bad = next(p for p in procs if p.poll() is not None)
            tail = bad.stderr.read().decode(errors="replace")[-400:] if bad.stderr else ""
            raise TransportError(f"{what}: a bench process ended early: {tail}")
        poke()
        time.sleep(0.02)


def _stop_all(ctl: Any, procs: list[subprocess.Popen[bytes]]) -> None:
    """Tell every bench process to stop and wait for each (killed after 10 s)."""
    try:
        ctl.put(b"stop")
    except Exception:  # noqa: BLE001 - best effort on the way out
        pass
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _every_period(rate: float, ticks: int, send: Callable[[int], None]) -> int:
    """``send(k)`` for k = 0 .. ticks - 1 at ``rate`` Hz; a tick more than one period late is skipped and
    counted (as the wall clock's world counts its deadline misses). Returns how many were skipped."""
    period = 1.0 / rate
    origin = time.monotonic() + period
    late = 0
    for k in range(ticks):
        delay = origin + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -period:
            late += 1
            continue
        send(k)
    return late


def bare_fanout(cfg: FanoutConfig) -> dict[str, Any]:
    """Run the bare fan-out once; the two latency distributions, the missed ticks and the shape."""
    if cfg.pattern == "launch":
        return launch_pattern(cfg)
    pub_port, col_port = free_port(), free_port()
    session = open_session(ZenohConfig(listen=(loopback(col_port),)))
    answers: list[tuple[int, int, float, float, float]] = []
    warm: set[int] = set()
    done = threading.Event()
    pub_stats: dict[str, Any] = {}

    def on_pub_done(sample: Any) -> None:
        pub_stats.update(json.loads(sample.payload.to_bytes()))
        done.set()

    sub = session.declare_subscriber(f"{KEY}/answer/*", _collector(answers, warm))
    stats_sub = session.declare_subscriber(f"{KEY}/publisher/done", on_pub_done)
    ctl = session.declare_publisher(f"{KEY}/control")
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(
            _spawn(
                "publisher",
                str(pub_port),
                str(col_port),
                repr(cfg.rate),
                str(cfg.ticks),
            )
        )
        ids = np.array_split(np.arange(cfg.subscribers), cfg.workers)
        for chunk in ids:
            procs.append(_spawn("worker", str(pub_port), str(col_port), ",".join(map(str, chunk))))
        _await_warm(warm, cfg.subscribers, procs, cfg.startup, "bare fan-out", lambda: None)
        ctl.put(b"go")
        if not done.wait(cfg.duration * 3 + 30):
            raise TransportError("bare fan-out: the publisher did not finish")
        time.sleep(min(0.5, 10 / cfg.rate))  # the last answers
    finally:
        _stop_all(ctl, procs)
        close_quietly(sub, stats_sub, ctl)
        close_quietly(session)
    late = int(pub_stats.get("late_ticks", 0))
    return _result(cfg, answers, late)


ATTACHMENT_BYTES = 33
"""An rmw_zenoh sample's attachment (``transport.rmw_zenoh.attachment``): seq, source time, GID."""
TWIST_BYTES = 84
"""A robot's ``TwistStamped`` CDR payload (``transport.cdr.encode_cmd_vel`` with a frame like
``robot_12/base_link``)."""


def launch_pattern(cfg: FanoutConfig) -> dict[str, Any]:
    """A launch's messages with none of its work, in a launch's processes: the floor of its hop here.

    This process plays the world, one ``aerial`` process the aerial robot, one process per subscriber a
    ground robot. Every tick the world puts each robot's pose (``cfg.pose_bytes``) and then the observation
    (``cfg.observation_bytes``) to the aerial process, which answers it at once with the broadcast (104
    bytes). A robot that holds both the tick's pose and its broadcast puts its wheel command (96 bytes) to
    the world and a ``TwistStamped``-size payload with an rmw_zenoh attachment (nobody subscribes to it, as
    in a launch without ROS tools). No decoding, no law: Zenoh and the Python callbacks only. The latency
    is the launch's: broadcast put -> wheel command put.
    """
    n = cfg.subscribers
    pose_sizes = cfg.pose_bytes or (POSE_HEADER,) * n
    obs_size = max(cfg.observation_bytes, POSE_HEADER)
    world_port, aerial_port = free_port(), free_port()
    session = open_session(ZenohConfig(listen=(loopback(world_port),)))
    answers: list[tuple[int, int, float, float, float]] = []
    warm: set[int] = set()

    sub = session.declare_subscriber(f"{KEY}/answer/*", _collector(answers, warm))
    poses = [session.declare_publisher(f"{KEY}/pose/{i}") for i in range(n)]
    obs = session.declare_publisher(f"{KEY}/obs")
    ctl = session.declare_publisher(f"{KEY}/control")
    pads = [bytes(max(size - _TICK.size, 0)) for size in pose_sizes]
    obs_pad = bytes(max(obs_size - _TICK.size, 0))

    def tick(k: int) -> None:
        for pub, pad in zip(poses, pads, strict=True):
            pub.put(_TICK.pack(k, time.monotonic()) + pad)
        obs.put(_TICK.pack(k, time.monotonic()) + obs_pad)

    procs: list[subprocess.Popen[bytes]] = []
    late = 0
    try:
        procs.append(_spawn("aerial", str(aerial_port), str(world_port)))
        for chunk in np.array_split(np.arange(n), cfg.workers):
            ids = ",".join(map(str, chunk))
            procs.append(_spawn("worker", str(aerial_port), str(world_port), ids, "launch"))
        _await_warm(warm, n, procs, cfg.startup, "bare launch pattern", lambda: tick(WARM))
        time.sleep(0.1)  # the last warm answers
        late = _every_period(cfg.rate, cfg.ticks, tick)
        time.sleep(min(0.5, 10 / cfg.rate))  # the last answers
    finally:
        _stop_all(ctl, procs)
        close_quietly(sub, ctl, obs, *poses)
        close_quietly(session)
    return _result(cfg, answers, late) | {
        "pose_bytes_mean": float(np.mean(pose_sizes)),
        "observation_bytes": obs_size,
        "twist_bytes": TWIST_BYTES,
        "attachment_bytes": ATTACHMENT_BYTES,
    }


def _result(
    cfg: FanoutConfig, answers: list[tuple[int, int, float, float, float]], late: int
) -> dict[str, Any]:
    """The distributions of a bare run's answers; a tick is missed when late or not answered by all."""
    got = np.array([a[1:] for a in answers], dtype=float).reshape(-1, 4)
    seqs = np.array([a[0] for a in answers], dtype=np.int64)
    complete = np.bincount(seqs, minlength=cfg.ticks)[: cfg.ticks] if seqs.size else np.zeros(cfg.ticks)
    missed = late + int(np.count_nonzero(complete < cfg.subscribers))
    return {
        "pattern": cfg.pattern,
        "subscribers": cfg.subscribers,
        "processes": cfg.workers + 2,
        "worker_processes": cfg.workers,
        "rate_hz": cfg.rate,
        "ticks": cfg.ticks,
        "broadcast_bytes": BROADCAST_SIZE,
        "answer_bytes": WHEELS_SIZE,
        "late_ticks": late,
        "publish_to_answer_ms": distribution(got[:, 2] - got[:, 1], missed),
        "round_trip_ms": distribution(got[:, 3] - got[:, 1], missed),
    }


def _peer(pub_port: int, col_port: int, listen: int | None) -> Any:
    """A bench process's session: listening on ``listen`` (if any), connected to the others."""
    mine = () if listen is None else (loopback(listen),)
    others = tuple(loopback(p) for p in (pub_port, col_port) if p != listen)
    return open_session(ZenohConfig(listen=mine or (loopback(0),), connect=others))


def _run_publisher(pub_port: int, col_port: int, rate: float, ticks: int) -> None:
    """Warm-ups every 20 ms until ``go``, then ``ticks`` stamped broadcasts at ``rate`` Hz (a tick more
    than one period late is skipped and counted, as the wall clock's world counts its deadline misses)."""
    session = _peer(pub_port, col_port, pub_port)
    go, stop = threading.Event(), threading.Event()

    def on_ctl(sample: Any) -> None:
        (go if sample.payload.to_bytes() == b"go" else stop).set()

    ctl = session.declare_subscriber(f"{KEY}/control", on_ctl)
    pub = session.declare_publisher(f"{KEY}/broadcast")
    pad = bytes(BROADCAST_SIZE - _TICK.size)
    while not go.wait(0.02):
        if stop.is_set():
            return
        pub.put(_TICK.pack(WARM, time.monotonic()) + pad)
    late = _every_period(rate, ticks, lambda k: pub.put(_TICK.pack(k, time.monotonic()) + pad))
    session.put(f"{KEY}/publisher/done", json.dumps({"late_ticks": late}).encode())
    stop.wait(30)
    close_quietly(ctl, pub)
    close_quietly(session)


def _run_worker(pub_port: int, col_port: int, ids: list[int]) -> None:
    """One worker process: a subscriber per id, each answering every broadcast with its stamped answer."""
    session = _peer(pub_port, col_port, None)
    stop = threading.Event()
    ctl = session.declare_subscriber(
        f"{KEY}/control", lambda s: stop.set() if s.payload.to_bytes() == b"stop" else None
    )
    pad = bytes(WHEELS_SIZE - _ANSWER.size)
    handles: list[Any] = []

    def answerer(i: int, pub: Any) -> Callable[[Any], None]:
        def on_tick(sample: Any) -> None:
            seq, t_pub = _TICK.unpack_from(sample.payload.to_bytes())
            pub.put(_ANSWER.pack(seq, i, t_pub, time.monotonic()) + pad)

        return on_tick

    for i in ids:
        pub = session.declare_publisher(f"{KEY}/answer/{i}")
        handles += [pub, session.declare_subscriber(f"{KEY}/broadcast", answerer(i, pub))]
    stop.wait(600)
    close_quietly(ctl, *handles)
    close_quietly(session)


def _run_aerial(aerial_port: int, world_port: int) -> None:
    """The launch pattern's aerial robot: each observation answered at once by a stamped broadcast."""
    session = _peer(aerial_port, world_port, aerial_port)
    stop = threading.Event()
    ctl = session.declare_subscriber(
        f"{KEY}/control", lambda s: stop.set() if s.payload.to_bytes() == b"stop" else None
    )
    pub = session.declare_publisher(f"{KEY}/broadcast")
    pad = bytes(BROADCAST_SIZE - _TICK.size)

    def on_observation(sample: Any) -> None:
        seq, _ = _TICK.unpack_from(sample.payload.to_bytes())
        pub.put(_TICK.pack(seq, time.monotonic()) + pad)

    sub = session.declare_subscriber(f"{KEY}/obs", on_observation)
    stop.wait(600)
    close_quietly(ctl, sub, pub)
    close_quietly(session)


def _run_robots(aerial_port: int, world_port: int, ids: list[int]) -> None:
    """The launch pattern's ground robots: each answers a tick once it holds the tick's pose and broadcast
    (whichever comes second), with its wheel command and a twist with an attachment."""
    session = _peer(aerial_port, world_port, None)
    stop = threading.Event()
    ctl = session.declare_subscriber(
        f"{KEY}/control", lambda s: stop.set() if s.payload.to_bytes() == b"stop" else None
    )
    pad = bytes(WHEELS_SIZE - _ANSWER.size)
    twist, att = bytes(TWIST_BYTES), bytes(ATTACHMENT_BYTES)
    handles: list[Any] = []

    def robot(i: int, pub: Any, ros: Any) -> tuple[Callable[[Any], None], Callable[[Any], None]]:
        lock = threading.Lock()
        held = {"pose": -2, "bcast": -2, "t_pub": 0.0, "done": -2}

        def answer() -> None:  # caller holds the lock
            seq = held["pose"]
            if seq == held["bcast"] and (seq != held["done"] or seq == WARM):
                held["done"] = seq
                pub.put(_ANSWER.pack(seq, i, held["t_pub"], time.monotonic()) + pad)
                ros.put(twist, attachment=att)

        def on_pose(sample: Any) -> None:
            seq, _ = _TICK.unpack_from(sample.payload.to_bytes())
            with lock:
                held["pose"] = seq
                answer()

        def on_broadcast(sample: Any) -> None:
            seq, t_pub = _TICK.unpack_from(sample.payload.to_bytes())
            with lock:
                held["bcast"], held["t_pub"] = seq, t_pub
                answer()

        return on_pose, on_broadcast

    for i in ids:
        pub = session.declare_publisher(f"{KEY}/answer/{i}")
        ros = session.declare_publisher(f"{KEY}/twist/{i}")
        on_pose, on_broadcast = robot(i, pub, ros)
        handles += [pub, ros, session.declare_subscriber(f"{KEY}/pose/{i}", on_pose)]
        handles.append(session.declare_subscriber(f"{KEY}/broadcast", on_broadcast))
    stop.wait(600)
    close_quietly(ctl, *handles)
    close_quietly(session)


def percentiles_of_launch(latency_s: NDArray[np.float64], deadline_misses: int | None) -> dict[str, Any]:
    """The launch's latency series (seconds) as the bench's distribution."""
    return distribution(latency_s, int(deadline_misses or 0))


def _launched(scenario: Any, out: Path, clock: Literal["sim", "wall"], startup: float) -> Any:
    """A ``launch`` of ``scenario`` on the ``clock`` ("sim": lock-step, "wall"), without figures."""
    from skyherd.runtime.clock import ClockConfig
    from skyherd.runtime.launch import LaunchOptions, launch

    opts = LaunchOptions(clock=ClockConfig(kind=clock), startup=startup)
    result, _paths = launch(scenario, out, opts, figures=False, animation=False)
    return result


def skyherd_hop(scenario: Any, out: Path, startup: float = 180.0) -> dict[str, Any]:
    """A real ``launch`` of ``scenario`` on the wall clock: the world's latency (aerial publish of a
    broadcast -> a robot's wheel command computed on it), its deadline misses, the step's wall time."""
    result = _launched(scenario, out, "wall", startup)
    rt = result.summary["runtime"]
    with np.load(out / "transport.npz") as net:
        latency = np.asarray(net["latency"], dtype=float)
    return {
        "robots": scenario.robots,
        "processes": scenario.robots + 2,
        "rate_hz": 1.0 / scenario.dt,
        "steps": result.summary["steps"],
        "publish_to_command_ms": percentiles_of_launch(latency, rt.get("deadline_misses")),
        "step_wall_ms": rt.get("step_wall_ms"),
        **message_sizes(out / "runtime", scenario.robots),
    }


def message_sizes(runtime: Path, robots: int) -> dict[str, Any]:
    """The mean payload of each robot's poses and of the aerial robot's observations, as received in a
    launch (its processes' stats files): what the launch pattern sends (``pose_bytes``,
    ``observation_bytes``)."""

    def mean(stats: Path, kind: str) -> int:
        d = json.loads(stats.read_text())
        count = d.get("received", {}).get(kind, 0)
        return round(d.get("payload_bytes", {}).get(kind, 0) / count) if count else 0

    poses = [mean(runtime / f"robot{i}.stats.json", "pose") for i in range(robots)]
    return {"pose_bytes": poses, "observation_bytes": mean(runtime / "aerial.stats.json", "observation")}


def lockstep_cost(scenario: Any, out: Path, startup: float = 180.0) -> dict[str, Any]:
    """A lock-step ``launch`` of ``scenario``: its wall time per step and the world's split of a step."""
    result = _launched(scenario, out, "sim", startup)
    rt = result.summary["runtime"]
    return {
        "robots": scenario.robots,
        "steps": int(result.summary["steps"]),
        "step_wall_ms": rt.get("step_wall_ms"),
        "phases_ms": rt.get("phases_ms"),
    }


def main(argv: list[str]) -> int:
    """``python -m skyherd.runtime.transport_bench publisher|worker ...`` (the bench's own processes)."""
    role, *args = argv
    if role == "publisher":
        _run_publisher(int(args[0]), int(args[1]), float(args[2]), int(args[3]))
    elif role == "worker" and args[3:] == ["launch"]:
        _run_robots(int(args[0]), int(args[1]), [int(i) for i in args[2].split(",")])
    elif role == "worker":
        _run_worker(int(args[0]), int(args[1]), [int(i) for i in args[2].split(",")])
    elif role == "aerial":
        _run_aerial(int(args[0]), int(args[1]))
    else:
        raise SystemExit(f"unknown role {role!r}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
