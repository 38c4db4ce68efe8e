"""The runtime's binary messages besides the broadcast: fixed, versioned, little-endian layouts.

Every message starts with a 4-byte magic that names its kind and a u16 version, so that a process can
reject anything that is not what its key should carry (``MessageError``) instead of misreading it. The
broadcast itself (aerial -> every robot) is ``skyherd.transport.broadcast.Broadcast`` (magic ``SKYH``,
104 bytes for any N). The others:

``Pose`` (world -> robot i: the overhead tracker's report of robot i), 72 + 16 M bytes:

========  ======  ==============================================================
offset    type    field
========  ======  ==============================================================
0         4s      magic ``b"SKYP"``
4         u16     version (1)
6         u16     reserved (0)
8         f64     stamp (world time of the step), s
16        u64     step
24        u32     robot id
28        u32     M, number of neighbours that follow
32        2 f64   q_i, the robot's reference point (world frame), m
48        2 f64   heading unit vector (cos theta_i, sin theta_i)
64        i64     newest broadcast sequence the world has seen for this step (-1: none)
72        M x 2   neighbours' reference points within the sensing radius, f64 (x, y)
========  ======  ==============================================================

``Wheels`` (robot i -> world: what its motors are told), 96 bytes:

========  ======  ==============================================================
0         4s      magic ``b"SKYW"``
4         u16     version (1)
6         u16     flags: 1 stopped (no fresh broadcast), 2 extrapolated, 4 leaving the team,
                  8 the first command computed on a new broadcast (clock wall)
8         f64     stamp of the pose it answers, s
16        u64     step of the pose it answers
24        u32     robot id
28        u32     reserved (0)
32        i64     sequence of the broadcast it used (-1: none)
40        2 f64   left, right wheel speed, m/s
56        2 f64   u~_i (Eq. 11), m/s
72        2 f64   u^_i (Eq. 14), m/s
88        f64     sender's monotonic clock at publication, s (for latency on one machine)
========  ======  ==============================================================

``Observation`` (world -> aerial: what the aerial robot's sensors would see), 64 + 32 N bytes:

========  ======  ==============================================================
0         4s      magic ``b"SKYO"``
4         u16     version (1)
6         u16     reserved (0)
8         f64     stamp, s
16        u64     step
24        u32     N, robots that follow
28        u32     reserved (0)
32        3 f64   the aerial robot's last reported position (NaN before the first), m
56        f64     reserved (0)
64        N x 2   reference points, f64 (x, y)
64 + 16N  N x 2   heading unit vectors, f64 (cos, sin)
========  ======  ==============================================================

``AerialState`` (aerial -> world: telemetry for recording, never read by robots), 128 bytes:

========  ======  ==============================================================
0         4s      magic ``b"SKYA"``
4         u16     version (1)
6         u16     flags: 1 broadcast withheld this step (blackout)
8         f64     stamp, s
16        u64     sequence of the broadcast of this step
24        u32     robots counted (n_seen)
28        u32     reserved (0)
32        3 f64   the aerial robot's position at the stamp, m
56        5 f64   a_des at the stamp
96        f64     sender's monotonic clock when the broadcast was published, s
104       3 f64   reserved (0)
========  ======  ==============================================================
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.errors import MessageError

Array = NDArray[np.float64]

VERSION = 1

STOPPED = 1
EXTRAPOLATED = 2
LEAVING = 4
ON_BROADCAST = 8
NO_CONTROLLER = 256
"""Recorded by the world only (never on the wire): the robot had no live controller, its motors were
stopped."""

BLACKOUT = 1


def _header(data: bytes, magic: bytes, name: str, minimum: int) -> None:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"a {name} message must be bytes, got {type(data).__name__}")
    if len(data) < minimum:
        raise MessageError(f"a {name} message is at least {minimum} bytes, got {len(data)}")
    if bytes(data[:4]) != magic:
        raise MessageError(f"not a skyherd {name} message (magic {bytes(data[:4])!r})")
    version = struct.unpack_from("<H", data, 4)[0]
    if version != VERSION:
        raise MessageError(f"unsupported {name} version {version} (this build reads {VERSION})")


def _all_finite(*values: float) -> bool:
    """Every scalar finite (math.isfinite: a fraction of a numpy call's cost)."""
    return all(map(math.isfinite, values))


def _finite(name: str, *values: ArrayLike) -> None:
    for v in values:
        if not np.all(np.isfinite(v)):
            raise MessageError(f"{name} message carries non-finite values")


_POSE = struct.Struct("<4sHHdQII2d2dq")
_NONE = np.empty((0, 2))
_NONE.setflags(write=False)
POSE_HEADER = _POSE.size


@dataclass(frozen=True)
class Pose:
    """The tracker's report to one robot: its own reference point and heading, and its neighbours."""

    stamp: float
    step: int
    robot: int
    q: Array
    heading: Array
    neighbours: Array = field(default_factory=lambda: np.empty((0, 2)))
    bcast_seq: int = -1

    def to_bytes(self) -> bytes:
        nb = np.ascontiguousarray(self.neighbours, dtype="<f8").reshape(-1, 2)
        head = _POSE.pack(
            b"SKYP",
            VERSION,
            0,
            self.stamp,
            self.step,
            self.robot,
            nb.shape[0],
            *np.asarray(self.q, float).tolist(),
            *np.asarray(self.heading, float).tolist(),
            self.bcast_seq,
        )
        return head + nb.tobytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> Pose:
        _header(data, b"SKYP", "pose", POSE_HEADER)
        _, _, _, stamp, step, robot, m, qx, qy, c, s, seq = _POSE.unpack_from(data)
        if len(data) != POSE_HEADER + 16 * m:
            raise MessageError(
                f"a pose message with {m} neighbours is {POSE_HEADER + 16 * m} bytes, got {len(data)}"
            )
        nb = np.frombuffer(data, dtype="<f8", offset=POSE_HEADER).reshape(m, 2).astype(float) if m else _NONE
        # scalars checked with math, the neighbours in one call: this runs for every robot every step
        if not (_all_finite(stamp, qx, qy, c, s) and (m == 0 or bool(np.isfinite(nb).all()))):
            raise MessageError("pose message carries non-finite values")
        if abs(math.hypot(c, s) - 1.0) > 1e-6:
            raise MessageError("pose message's heading is not a unit vector")
        q, h = np.array([qx, qy]), np.array([c, s])
        return cls(stamp=stamp, step=step, robot=robot, q=q, heading=h, neighbours=nb, bcast_seq=seq)


_WHEELS = struct.Struct("<4sHHdQIIq2d2d2dd")
WHEELS_SIZE = _WHEELS.size


@dataclass(frozen=True)
class Wheels:
    """One robot's command for one step: wheel speeds, the two velocity terms, and bookkeeping."""

    stamp: float
    step: int
    robot: int
    left: float
    right: float
    u_tilde: Array = field(default_factory=lambda: np.zeros(2))
    u_hat: Array = field(default_factory=lambda: np.zeros(2))
    bcast_seq: int = -1
    flags: int = 0
    sent_at: float = 0.0

    def to_bytes(self) -> bytes:
        return _WHEELS.pack(
            b"SKYW",
            VERSION,
            self.flags,
            self.stamp,
            self.step,
            self.robot,
            0,
            self.bcast_seq,
            self.left,
            self.right,
            *np.asarray(self.u_tilde, float).tolist(),
            *np.asarray(self.u_hat, float).tolist(),
            self.sent_at,
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> Wheels:
        _header(data, b"SKYW", "wheels", WHEELS_SIZE)
        if len(data) != WHEELS_SIZE:
            raise MessageError(f"a wheels message is {WHEELS_SIZE} bytes, got {len(data)}")
        (_, _, flags, stamp, step, robot, _, seq, left, right, utx, uty, uhx, uhy, sent_at) = _WHEELS.unpack(
            data
        )
        if not _all_finite(stamp, left, right, utx, uty, uhx, uhy, sent_at):
            raise MessageError("wheels message carries non-finite values")
        return cls(
            stamp=stamp,
            step=step,
            robot=robot,
            left=left,
            right=right,
            u_tilde=np.array([utx, uty]),
            u_hat=np.array([uhx, uhy]),
            bcast_seq=seq,
            flags=flags,
            sent_at=sent_at,
        )


_OBS = struct.Struct("<4sHHdQII3dd")
OBS_HEADER = _OBS.size


@dataclass(frozen=True)
class ObservationMsg:
    """The team's reference points as the aerial robot's sensor reports them, and its own position."""

    stamp: float
    step: int
    q: Array
    heading: Array
    aerial: Array = field(default_factory=lambda: np.full(3, np.nan))

    def to_bytes(self) -> bytes:
        q = np.ascontiguousarray(self.q, dtype="<f8").reshape(-1, 2)
        h = np.ascontiguousarray(self.heading, dtype="<f8").reshape(-1, 2)
        if h.shape != q.shape:
            raise MessageError(f"observation: {q.shape[0]} reference points but {h.shape[0]} headings")
        return (
            _OBS.pack(
                b"SKYO",
                VERSION,
                0,
                self.stamp,
                self.step,
                q.shape[0],
                0,
                *np.asarray(self.aerial, float),
                0.0,
            )
            + q.tobytes()
            + h.tobytes()
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> ObservationMsg:
        _header(data, b"SKYO", "observation", OBS_HEADER)
        _, _, _, stamp, step, n, _, ax, ay, az, _ = _OBS.unpack_from(data)
        if len(data) != OBS_HEADER + 32 * n:
            raise MessageError(
                f"an observation of {n} robots is {OBS_HEADER + 32 * n} bytes, got {len(data)}"
            )
        body = np.frombuffer(data, dtype="<f8", offset=OBS_HEADER).astype(float)
        q, h = body[: 2 * n].reshape(n, 2), body[2 * n :].reshape(n, 2)
        _finite("observation", stamp, q, h)
        return cls(stamp=stamp, step=step, q=q, heading=h, aerial=np.array([ax, ay, az]))


_AERIAL = struct.Struct("<4sHHdQII3d5dd3d")
AERIAL_SIZE = _AERIAL.size


@dataclass(frozen=True)
class AerialState:
    """The aerial robot's telemetry for one step."""

    stamp: float
    seq: int
    n_seen: int
    position: Array
    a_des: Array
    sent_at: float = 0.0
    flags: int = 0

    def to_bytes(self) -> bytes:
        return _AERIAL.pack(
            b"SKYA",
            VERSION,
            self.flags,
            self.stamp,
            self.seq,
            self.n_seen,
            0,
            *np.asarray(self.position, float),
            *np.asarray(self.a_des, float),
            self.sent_at,
            0.0,
            0.0,
            0.0,
        )

    @classmethod
    def from_bytes(cls, data: bytes) -> AerialState:
        _header(data, b"SKYA", "aerial state", AERIAL_SIZE)
        if len(data) != AERIAL_SIZE:
            raise MessageError(f"an aerial state message is {AERIAL_SIZE} bytes, got {len(data)}")
        vals = _AERIAL.unpack(data)
        flags, stamp, seq, n_seen = vals[2], vals[3], vals[4], vals[5]
        pos, a_des, sent_at = np.array(vals[7:10]), np.array(vals[10:15]), vals[15]
        _finite("aerial state", stamp, pos, a_des, sent_at)
        return cls(
            stamp=stamp, seq=seq, n_seen=n_seen, position=pos, a_des=a_des, sent_at=sent_at, flags=flags
        )


assert WHEELS_SIZE == 96 and POSE_HEADER == 72 and OBS_HEADER == 64 and AERIAL_SIZE == 128
