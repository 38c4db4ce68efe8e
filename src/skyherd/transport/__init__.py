"""How messages travel between the roles: in-process by default."""

from skyherd.transport.inprocess import InProcessBus

__all__ = ["InProcessBus"]
