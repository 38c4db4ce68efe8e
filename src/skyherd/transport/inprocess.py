"""The in-process transport: the aerial robot publishes, every ground robot reads the latest broadcast.

It passes the message as encoded bytes, as a network would, so that nothing a robot receives can carry
more than the broadcast's fixed layout.

With a ``LossyLink`` (``skyherd.transport.link``) the bytes go through the link's latency, jitter and loss:
``publish`` sends them at the broadcast's stamp and ``latest(t)`` returns the newest broadcast that has
reached the ground robots by time t. Without one the channel is perfect and ``latest`` ignores t.
"""

from __future__ import annotations

from skyherd.transport.broadcast import Broadcast
from skyherd.transport.link import LossyLink


class InProcessBus:
    """A latest-value channel for the broadcast, perfect or through a ``LossyLink``."""

    def __init__(self, link: LossyLink | None = None) -> None:
        self.link = link
        """The disturbed link the broadcast goes through, or None for a perfect channel."""
        self._last: bytes | None = None
        self._stamp: float | None = None
        self.sent = 0
        """Broadcasts the aerial robot sent (lost ones included)."""
        self.bytes_sent = 0
        """Bytes the aerial robot sent (lost ones included)."""

    def publish(self, msg: Broadcast) -> None:
        """Send one broadcast, at its stamp."""
        data = msg.to_bytes()
        self.sent += 1
        self.bytes_sent += len(data)
        if self.link is None:
            self._last = data
        else:
            self._stamp = msg.stamp
            self.link.send(data, msg.stamp)

    def latest(self, t: float | None = None) -> Broadcast | None:
        """The newest broadcast delivered by time t, decoded, or None before the first.

        Without a link: the newest published, whatever t. With one: the newest the link delivered by t
        (None: the stamp of the latest publish); t must not go back (the link's one clock).
        """
        if self.link is None:
            data = self._last
        else:
            when = self._stamp if t is None else t
            data = None if when is None else self.link.receive(when)
        return None if data is None else Broadcast.from_bytes(data)
