"""Errors that skyherd raises on bad input: each says what is wrong in words a user can act on."""

from __future__ import annotations


class SkyherdError(Exception):
    """Base class of every error skyherd raises on purpose."""


class ScenarioError(SkyherdError):
    """A scenario file or option is malformed; the message names the field and the problem."""


class TeamStateError(SkyherdError):
    """The team's positions cannot be abstracted (NaN, too few robots, degenerate ellipse)."""


class ShapeCommandError(SkyherdError):
    """A commanded abstract state cannot be realised (for example a non-positive shape variance)."""
