"""Pieces every runtime process shares: the scenario, signals, the stats file, and the broadcast's link."""

from __future__ import annotations

import ctypes
import gc
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from skyherd.errors import ConfigurationError, MessageError, ScenarioError, TransportError
from skyherd.sim.compose import build_link
from skyherd.sim.scenario import Scenario, load_scenario, parse_scenario
from skyherd.transport.broadcast import Broadcast


def load_any_scenario(spec: str | Path) -> Scenario:
    """A built-in name, a TOML file, or the JSON that ``skyherd launch`` writes for its processes."""
    path = Path(spec)
    if path.suffix == ".json" and path.is_file():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ScenarioError(f"{path}: not valid JSON: {err}") from None
        return parse_scenario(data, str(path))
    return load_scenario(spec)


class StopFlag:
    """Set by SIGTERM, SIGINT or a ``stop`` control message; the main loops poll it."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None

    def install(self) -> StopFlag:
        def handler(signum: int, _frame: Any) -> None:
            self.signal = signum
            self.event.set()

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)
        return self

    def set(self) -> None:
        self.event.set()

    def __bool__(self) -> bool:
        return self.event.is_set()


def die_with_parent() -> None:
    """Ask Linux to send SIGTERM to this process when its parent dies (so no orphan outlives a launcher
    that was itself killed). A no-op elsewhere."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def write_stats(path: Path | None, stats: dict[str, Any]) -> None:
    """Write a process's counters as JSON (atomically, so a reader never sees half a file)."""
    if path is None:
        return
    path = Path(path)
    tmp = path.with_suffix(path.suffix + f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(stats, indent=1, default=float) + "\n")
    tmp.replace(path)


def parse_stop(data: bytes) -> str:
    """The one control message the aerial robot and the robots take: ``stop``; anything else is rejected."""
    text = bytes(data).decode("ascii")
    if text != "stop":
        raise MessageError(f"unknown control {text[:20]!r}")
    return text


SAY_EVERY = 3.0
"""Seconds between two "still waiting" lines of a process that waits for the others at start-up."""


def say(role: str, text: str) -> None:
    """One line on stderr (a process's log), prefixed with who says it."""
    print(f"{time.strftime('%H:%M:%S')} {role}: {text}", file=sys.stderr, flush=True)


def wait_for_peers(
    role: str,
    missing: Callable[[], list[str]],
    report: Callable[[], str],
    startup: float,
    stop: StopFlag,
    every: float = SAY_EVERY,
    poll: float = 0.1,
    whole: float | None = None,
) -> bool:
    """Wait until ``missing()`` is empty; every ``every`` s say what is missing and how the endpoints are
    (``report``); after ``startup`` s give up with a ``TransportError`` naming both (and ``whole``, the
    whole start-up time, if this wait is its last part). False if stopped."""
    start = time.monotonic()
    next_say = start + every
    while not stop:
        lacking = missing()
        if not lacking:
            return True
        now = time.monotonic()
        if now - start >= startup:
            raise TransportError(
                f"{role}: gave up after {whole or startup:g} s (--startup) waiting for {', '.join(lacking)}; "
                f"endpoints: {report()}"
            )
        if now >= next_say:
            say(role, f"waiting for {', '.join(lacking)} ({now - start:.0f} s); endpoints: {report()}")
            next_say = now + every
        time.sleep(poll)
    return False


def run_node(node_class: Any, scenario: Any, options: Any, zcfg: Any, keys: Any) -> int:
    """Build a role's node with a stop flag on SIGTERM/SIGINT, run it, and always close it (ports, tokens)."""
    stop = StopFlag().install()
    node = node_class(scenario, options, zcfg, keys, stop)
    # everything imported and built so far lives as long as the process: out of the collector's sight, a
    # collection on a control period's path walks only what the periods allocate (not numpy's, scipy's,
    # numba's objects), so it stays short
    gc.collect()
    gc.freeze()
    try:
        code: int = node.run()
        return code
    finally:
        node.close()


class BroadcastLink:
    """The scenario's ``[disturbances.link]`` on a launched team's broadcast, at the aerial robot's publisher.

    The link is ``sim.compose.build_link``'s: the in-process run's ``LossyLink``, seeded from the same stream
    (scenario seed, ``LINK_STREAM``). Each tick the aerial robot ``pass_on``s its broadcast: it is sent into
    the link at its stamp t, and what the link holds at t (``LossyLink.receive``, the newest delivered by t)
    is published if it is not what was published last. One channel, one loss pattern, for every robot as
    for the in-process bus. Lock-step, step k publishes what the in-process bus gives the robots at step k;
    on the wall clock a broadcast is published at the first tick at or after its arrival (the link is read
    at the aerial robot's ticks). Without an active link every broadcast passes as it is.

    A late broadcast keeps its stamp (the robots carry it from there) and is published under the sequence
    number of the tick that publishes it: that is the number a lock-step world names in the step's poses
    and the robots wait for (``runtime.lockstep``), and the one a command's latency is timed from.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.link = build_link(scenario)
        self.published: bytes | None = None
        """The link's payload published last (None before the first)."""

    def pass_on(self, msg: Broadcast) -> Broadcast | None:
        """Send ``msg`` into the link at its stamp; the broadcast to publish now (``msg`` itself, or a late
        one numbered ``msg.seq``), or None: nothing new reached the robots."""
        if self.link is None:
            return msg
        data = msg.to_bytes()
        self.link.send(data, msg.stamp)
        held = self.link.receive(msg.stamp)
        if held is None or held is self.published:
            return None
        self.published = held
        return msg if held is data else replace(Broadcast.from_bytes(held), seq=msg.seq)

    def counters(self) -> dict[str, Any] | None:
        """The link's configuration and counters (sent, lost, delivered, stale, in flight); None without."""
        link = self.link
        if link is None:
            return None
        c = link.config
        return {
            "latency": c.latency,
            "jitter": c.jitter,
            "loss": c.loss,
            "burst": c.burst,
            "sent": link.sent,
            "lost": link.lost,
            "delivered": link.delivered,
            "stale": link.stale,
            "in_flight": link.in_flight,
        }


class HeldStamp:
    """Lock-step: the stamp of the broadcast the aerial robot's ``BroadcastLink`` holds at each tick, for a
    receiver to know which broadcast to wait for (or that none is coming).

    A replica of the link fed one message per tick, at the tick's time: which messages are lost and when
    they arrive depend only on the seeded draws and the send times, never on the payload, so the replica
    holds at t the stamp of what the aerial robot published by t (it sends one broadcast per tick).
    Without an active link the broadcast of t is the one of t.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.link = build_link(scenario)
        self.t = -math.inf
        self.stamp: float | None = None

    def at(self, t: float) -> float | None:
        """The stamp held at tick t (None: no broadcast delivered yet); ticks must not go back."""
        if self.link is None:
            return t
        if t > self.t:
            self.link.send(struct.pack("<d", t), t)
            held = self.link.receive(t)
            self.t, self.stamp = t, None if held is None else struct.unpack("<d", held)[0]
        return self.stamp


def check_launchable(scenario: Scenario) -> None:
    """Refuse, before any process starts, a ``[disturbances]`` setting the launched team cannot honour.

    Every launched robot checks the broadcast's age at its pose's time and carries a late one along its
    a_dot (``robot_step`` with t): ``disturbances.extrapolate = false`` with an active link would be
    ignored, so it is a ``ConfigurationError``. Sensing, actuation, the aerial robot's own error and
    ``predict`` need nothing here: the world and the aerial robot are built by ``sim.compose`` as the
    in-process run's are. The launcher checks before any process starts, the aerial robot when it starts
    (a team started by hand).
    """
    d = scenario.disturbances
    if d.link.active and not d.extrapolate:
        raise ConfigurationError(
            "disturbances.extrapolate = false is not supported by skyherd launch: its robots always carry "
            "a late broadcast along its a_dot to the pose's time (set it to true, or run in process)"
        )
