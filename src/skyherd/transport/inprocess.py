"""The in-process transport: the aerial robot publishes, every ground robot reads the latest broadcast.

It passes the message as encoded bytes, as a network would, so that nothing a robot receives can carry
more than the broadcast's fixed layout.
"""

from __future__ import annotations

from skyherd.transport.broadcast import Broadcast


class InProcessBus:
    """A latest-value channel for the broadcast."""

    def __init__(self) -> None:
        self._last: bytes | None = None
        self.sent = 0
        self.bytes_sent = 0

    def publish(self, msg: Broadcast) -> None:
        self._last = msg.to_bytes()
        self.sent += 1
        self.bytes_sent += len(self._last)

    def latest(self) -> Broadcast | None:
        """The newest broadcast, decoded, or None before the first."""
        return None if self._last is None else Broadcast.from_bytes(self._last)
