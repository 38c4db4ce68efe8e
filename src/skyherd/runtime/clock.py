"""The clock of the multi-process runtime: simulated (lock-step) or wall time, behind one object.

In the spirit of Crazyswarm2's ``TimeHelper``, a node never asks which clock it runs on: it asks the
clock. A step of the world is one control period dt on either clock; what differs is who waits for whom:

* ``SimClock`` (lock-step): the world integrates step k once the aerial robot has answered observation k
  and every live robot has answered pose k, or when ``deadline`` wall seconds have passed; each robot
  waits (up to ``deadline``) for the broadcast of the step its pose belongs to. Deterministic when nobody
  fails. The world can hold at given times for the launcher's faults.
* ``WallClock``: the world integrates every dt of real time with the newest commands it holds; nobody
  waits for an answer, and each robot answers on whichever of pose and broadcast arrives second.

The exchange of one step (what is sent, what is awaited) is in ``skyherd.runtime.lockstep``.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Literal

from skyherd.errors import ScenarioError

ClockKind = Literal["sim", "wall"]


@dataclass(frozen=True)
class ClockConfig:
    """``sim``: lock-step, the world advances when every live robot answered the step or ``deadline`` (wall
    seconds) passed. ``wall``: the world ticks in real time every dt (``rate`` = 1 / dt Hz)."""

    kind: ClockKind = "sim"
    deadline: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in ("sim", "wall"):
            raise ScenarioError(f"--clock must be 'sim' or 'wall', got {self.kind!r}")
        if not self.deadline > 0:
            raise ScenarioError(f"--deadline must be positive, got {self.deadline!r}")


class Clock:
    """A control period of dt seconds of the run's time; subclasses say how it passes in wall time."""

    lockstep: bool = False
    """Whether the step's answers are awaited (simulated time) or the newest are taken (real time)."""

    def __init__(self, config: ClockConfig, dt: float) -> None:
        self.config = config
        self.dt = dt

    @property
    def kind(self) -> ClockKind:
        return self.config.kind

    @property
    def answer_window(self) -> float:
        """Wall seconds a node waits for an answer that belongs to this step (0: it does not wait)."""
        return self.config.deadline if self.lockstep else 0.0

    def time(self, step: int) -> float:
        """The run's time at the start of ``step``."""
        return step * self.dt

    def start(self) -> None:
        """The run begins now (step 0)."""

    def end_period(self, step: int, stop: threading.Event) -> bool:
        """Wait, if this clock does, for the end of ``step``'s period; False if it had already passed."""
        return True

    def holds(self, times: tuple[float, ...]) -> list[float]:
        """The fault times at which the world stops and waits for the launcher (lock-step only)."""
        return []


class SimClock(Clock):
    """Simulated time: a period ends when its answers are in; wall time does not enter."""

    lockstep = True

    def holds(self, times: tuple[float, ...]) -> list[float]:
        return sorted(times)


class WallClock(Clock):
    """Real time: period k ends dt x (k + 1) wall seconds after ``start``."""

    def start(self) -> None:
        self._origin = time.monotonic()

    def end_period(self, step: int, stop: threading.Event) -> bool:
        delay = self._origin + (step + 1) * self.dt - time.monotonic()
        if delay > 0:
            stop.wait(delay)
            return True
        return False


def make_clock(config: ClockConfig, dt: float) -> Clock:
    """The clock ``config`` names, with control period dt."""
    return SimClock(config, dt) if config.kind == "sim" else WallClock(config, dt)
