"""The broadcast: one constant-size message from the aerial robot to every ground robot.

It carries the estimated abstract state a and the commanded abstract velocity a_dot (Fig. 1(b)), a stamp
and a sequence number; nothing in it depends on the number of robots or on which robot is which.

Binary layout (little-endian, 104 bytes):

========  =====  ==========================================
offset    type   field
========  =====  ==========================================
0         4s     magic ``b"SKYH"``
4         u16    version (1)
6         u16    reserved (0)
8         f64    stamp, seconds
16        u64    sequence number
24        5 f64  a = (mu_x, mu_y, theta, s1, s2)
64        5 f64  a_dot
========  =====  ==========================================
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from skyherd.errors import MessageError

MAGIC = b"SKYH"
VERSION = 1
_LAYOUT = struct.Struct("<4sHHdQ5d5d")
SIZE = _LAYOUT.size


@dataclass(frozen=True)
class Broadcast:
    """(stamp, seq, a, a_dot): all a ground robot learns of the team."""

    stamp: float
    a: NDArray[np.float64]
    a_dot: NDArray[np.float64]
    seq: int = 0
    version: int = field(default=VERSION, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", np.asarray(self.a, dtype=float).reshape(5))
        object.__setattr__(self, "a_dot", np.asarray(self.a_dot, dtype=float).reshape(5))

    def to_bytes(self) -> bytes:
        """Encode in the fixed layout above."""
        return _LAYOUT.pack(MAGIC, VERSION, 0, self.stamp, self.seq, *self.a.tolist(), *self.a_dot.tolist())

    @classmethod
    def from_bytes(cls, data: bytes) -> Broadcast:
        """Decode, rejecting anything that is not a version-1 broadcast with finite values."""
        if len(data) != SIZE:
            raise MessageError(f"a broadcast is {SIZE} bytes, got {len(data)}")
        magic, version, _, stamp, seq, *vals = _LAYOUT.unpack(data)
        if magic != MAGIC:
            raise MessageError(f"not a skyherd broadcast (magic {magic!r})")
        if version != VERSION:
            raise MessageError(f"unsupported broadcast version {version} (this build reads {VERSION})")
        if not all(map(math.isfinite, vals)) or not math.isfinite(stamp):
            raise MessageError("broadcast carries non-finite values")
        arr = np.array(vals)
        return cls(stamp=stamp, seq=seq, a=arr[:5], a_dot=arr[5:])
