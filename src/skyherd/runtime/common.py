"""Pieces every runtime process shares: the scenario, signals, and the stats file."""

from __future__ import annotations

import ctypes
import json
import os
import signal
import threading
from pathlib import Path
from typing import Any

from skyherd.errors import MessageError, ScenarioError
from skyherd.sim.scenario import Scenario, load_scenario, parse_scenario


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


def run_node(node_class: Any, scenario: Any, options: Any, zcfg: Any, keys: Any) -> int:
    """Build a role's node with a stop flag on SIGTERM/SIGINT, run it, and always close it (ports, tokens)."""
    stop = StopFlag().install()
    node = node_class(scenario, options, zcfg, keys, stop)
    try:
        code: int = node.run()
        return code
    finally:
        node.close()
