"""Every error skyherd raises on purpose, in one place.

Each says what is wrong in words a user can act on, and each subclasses the built-in exception it refines,
so that ``except ValueError`` still catches a malformed scenario and ``except RuntimeError`` a transport
that failed. The command line turns any ``SkyherdError`` into one line and exit status 2.

========================  ==================  =========================================================
class                     refines             raised when
========================  ==================  =========================================================
``ScenarioError``         ``ValueError``      a scenario field or a command-line option is malformed
``ModelError``            ``ScenarioError``   a robot body cannot be built (MuJoCo model parameters)
``TeamStateError``        ``ValueError``      positions cannot be abstracted (NaN, < 3 robots, a line)
``ShapeCommandError``     ``ValueError``      a commanded abstract state cannot be realised
``MessageError``          ``ValueError``      bytes on a key are not the message that key carries
``CameraError``           ``ValueError``      a camera model or projection is impossible
``ConfigurationError``    ``ValueError``      parts of a run do not fit together (a world, an estimator)
``TransportError``        ``RuntimeError``    the middleware or a process of the runtime failed
``PhysicsError``          ``RuntimeError``    the physics simulation failed (MuJoCo)
``RenderError``           ``RuntimeError``    the offscreen renderer cannot run here
========================  ==================  =========================================================
"""

from __future__ import annotations


class SkyherdError(Exception):
    """Base class of every error skyherd raises on purpose."""


class ScenarioError(SkyherdError, ValueError):
    """A scenario file or option is malformed; the message names the field and the problem."""


class ModelError(ScenarioError):
    """A robot body cannot be built from its parameters (the MuJoCo model)."""


class TeamStateError(SkyherdError, ValueError):
    """The team's positions cannot be abstracted (NaN, too few robots, degenerate ellipse)."""


class ShapeCommandError(SkyherdError, ValueError):
    """A commanded abstract state cannot be realised (for example a non-positive shape variance)."""


class MessageError(SkyherdError, ValueError):
    """Bytes that are not a valid message of their kind (wrong size, magic, version, non-finite values)."""


class CameraError(SkyherdError, ValueError):
    """A camera model or a projection that cannot be computed (a point behind the camera, bad intrinsics)."""


class ConfigurationError(SkyherdError, ValueError):
    """The parts of a run do not fit together: an unknown world or estimator, arrays of the wrong shape."""


class TransportError(SkyherdError, RuntimeError):
    """The middleware or one of the runtime's processes failed."""


class PhysicsError(SkyherdError, RuntimeError):
    """The physics simulation failed or was driven wrongly."""


class RenderError(SkyherdError, RuntimeError):
    """The offscreen renderer cannot run here (no EGL or OSMesa), or was given a camera it cannot draw."""


class ShapeRaisedWarning(UserWarning):
    """The operator commanded a shape too small for the team; the aerial robot raised it."""
