"""The ground robot's law: own pose, own view of the neighbours and the broadcast in, wheel speeds out.

``robot_step`` is the one place where the chain of Fig. 1(b)'s ground robot is assembled:

1. the broadcast's freshness (with a time ``t``): a broadcast older than ``timeout`` stops the robot; an older
   one than ``t`` is carried to ``t`` along a_dot;
2. avoidance from the robot's own view (Eqs. 12-19), when configured: u^_i, and whether it is in danger;
3. the minimum-norm field at the robot's reference point (Eqs. 10-11): u~_i = mu_dot + A (q_i - mu), where a
   robot in danger keeps only the non-compressive part A_+;
4. u_i = u~_i + u^_i (Eq. 15), mapped through Eq. 3 to (v, omega), then to the wheels under the motor limits.

It is written for one robot, shapes (2,), and evaluated unchanged on stacked robots, shapes (N, 2), each
treated alone: the simulator calls it once per block of the team, the robot process once per pose. It
reads no team state: only what its arguments carry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.field import apply_field, field_matrix, lyapunov_field_matrix, noncompressive_part
from skyherd.abstraction.nullspace import AvoidanceConfig
from skyherd.ground.avoidance import SensedNeighbours
from skyherd.ground.motor import apply_motor_limits, reference_point, reference_to_unicycle
from skyherd.model.diffdrive import SCARAB, DiffDrive, unicycle_to_wheels

LawForm = Literal["lyapunov", "eq11"]
Array = NDArray[np.float64]


class BroadcastLike(Protocol):
    """What a robot reads of the aerial robot's broadcast (``skyherd.transport.broadcast.Broadcast``)."""

    @property
    def stamp(self) -> float: ...
    @property
    def a(self) -> Array: ...
    @property
    def a_dot(self) -> Array: ...


class Neighbourhood(Protocol):
    """What a robot senses of its neighbours, enough to run the avoidance rule for itself; stacked, for each
    of many robots from its own view."""

    def avoidance(self, config: AvoidanceConfig) -> tuple[Array, NDArray[np.bool_]]:
        """(u^ (..., 2), in danger (...)) of the robot(s) this view belongs to."""
        ...


@dataclass(frozen=True)
class GroundConfig:
    """Everything a ground robot is configured with: its body, the law's form, the avoidance rule (None: off)
    and how old a broadcast may be before it stops (s)."""

    robot: DiffDrive = SCARAB
    law: LawForm = "lyapunov"
    avoidance: AvoidanceConfig | None = None
    timeout: float = 0.5


@dataclass(frozen=True)
class GroundCommand:
    """What a robot decided this step: the abstract term u~ (Eq. 11), the avoidance term u^ (Eq. 14), the
    wheel speeds the motors run at, and whether the broadcast was stale (stopped) or carried forward."""

    u_tilde: Array
    u_hat: Array
    left: Array
    right: Array
    stopped: bool = False
    extrapolated: bool = False


def field_of(a: Array, a_dot: Array, law: LawForm = "lyapunov") -> tuple[Array, Array]:
    """(mu_dot, A) of the minimum-norm field for the broadcast (a, a_dot), by either of its two forms."""
    if law == "eq11":
        return field_matrix(a, a_dot)
    return lyapunov_field_matrix(a, a_dot)


def extrapolate(broadcast: BroadcastLike, t: float) -> tuple[Array, Array]:
    """(a, a_dot) of the broadcast carried to time t: a moves along a_dot, a_dot is held, the shape kept
    positive."""
    a = broadcast.a + (t - broadcast.stamp) * broadcast.a_dot
    a[3:] = np.maximum(a[3:], 1e-6)
    return a, broadcast.a_dot


def _stopped(q: Array) -> GroundCommand:
    zero = np.zeros_like(q)
    return GroundCommand(zero, zero.copy(), zero[..., 0].copy(), zero[..., 1].copy(), stopped=True)


def robot_step(
    q: Array,
    heading: Array,
    broadcast: BroadcastLike | None,
    config: GroundConfig = GroundConfig(),
    neighbours: Neighbourhood | None = None,
    t: float | None = None,
) -> GroundCommand:
    """The robot's decision (module docstring) for reference point(s) q and heading unit vector(s), (..., 2).

    ``neighbours`` is the robot's own view (required when ``config.avoidance`` is set, ignored otherwise);
    ``t`` the time of the pose: with it the broadcast's age is checked, without it the broadcast is taken
    as current (the simulator's lock-step).
    """
    if broadcast is None:
        return _stopped(q)
    a, a_dot, extrapolated = broadcast.a, broadcast.a_dot, False
    if t is not None:
        age = t - broadcast.stamp
        if age > config.timeout + 1e-9:
            return _stopped(q)
        if age > 1e-9:
            (a, a_dot), extrapolated = extrapolate(broadcast, t), True
    u_hat = hold = None
    if config.avoidance is not None:
        if neighbours is None:
            neighbours = SensedNeighbours(np.asarray(q), np.empty((0, 2)))
        u_hat, hold = neighbours.avoidance(config.avoidance)
    mu_dot, mat = field_of(a, a_dot, config.law)
    held = None if hold is None else np.asarray(hold, dtype=bool)
    if held is not None and held.any():
        # a robot in danger keeps the non-compressive part of the field: it never brings two of them closer
        u_held = apply_field(q, a[:2], mu_dot, noncompressive_part(mat))
        if held.all():
            u_tilde = u_held
        else:
            u_tilde = np.where(held[..., None], u_held, apply_field(q, a[:2], mu_dot, mat))
    else:
        u_tilde = apply_field(q, a[:2], mu_dot, mat)
    if u_hat is None:
        u_hat = np.zeros_like(u_tilde)
        u = u_tilde
    else:
        u = np.add(u_tilde, u_hat, order="F")  # each component contiguous (what Eq. 3 reads)
    robot = config.robot
    v, omega = reference_to_unicycle(u, heading, robot.offset)
    left, right = apply_motor_limits(*unicycle_to_wheels(v, omega, robot.wheel_base), robot)
    return GroundCommand(u_tilde, u_hat, left, right, extrapolated=extrapolated)


@dataclass(frozen=True)
class _Fresh:
    stamp: float
    a: Array
    a_dot: Array


def warm_up(config: GroundConfig) -> None:
    """Decide once on a made-up pose with one neighbour in reach and a fresh broadcast, the answer thrown
    away: what the law loads or compiles on its first call (the triad rule's kernels) costs its time here,
    before a robot declares itself live, not in its first control period."""
    q, heading = np.zeros(2), np.array([1.0, 0.0])
    reach = 0.5 * config.avoidance.radius if config.avoidance is not None else 1.0
    view = SensedNeighbours(q, np.array([[reach, 0.0]]))
    fresh = _Fresh(0.0, np.array([0.0, 0.0, 0.0, 1.0, 0.5]), np.zeros(5))
    robot_step(q, heading, fresh, config, view, 0.0)


@dataclass
class GroundRobot:
    """A single ground robot's controller, as it would run on board: ``robot_step`` for one robot.

    >>> robot = GroundRobot()
    >>> left, right = robot.step(pose=(0.0, 0.0, 0.0), broadcast=msg)   # doctest: +SKIP
    """

    robot: DiffDrive = field(default_factory=lambda: SCARAB)
    law: LawForm = "lyapunov"
    avoidance: AvoidanceConfig | None = None
    timeout: float = 0.5

    @property
    def config(self) -> GroundConfig:
        return GroundConfig(self.robot, self.law, self.avoidance, self.timeout)

    def decide(
        self,
        pose: ArrayLike,
        broadcast: BroadcastLike | None,
        neighbours: ArrayLike = (),
        t: float | None = None,
    ) -> GroundCommand:
        """Own axle pose (x, y, heading), the newest broadcast, the neighbours' reference points sensed
        (K, 2) and the pose's time -> the whole decision."""
        x, y, th = (float(v) for v in np.asarray(pose, dtype=float).reshape(3))
        heading = np.array([np.cos(th), np.sin(th)])
        q = reference_point(np.array([x, y]), heading, self.robot.offset)
        view = SensedNeighbours(q, np.asarray(neighbours, dtype=float).reshape(-1, 2))
        return robot_step(q, heading, broadcast, self.config, view, t)

    def step(
        self, pose: ArrayLike, broadcast: BroadcastLike | None, neighbours: ArrayLike = ()
    ) -> tuple[float, float]:
        """Own pose (x, y, heading) of the axle centre and the latest broadcast -> (left, right) m/s."""
        cmd = self.decide(pose, broadcast, neighbours)
        return float(cmd.left), float(cmd.right)
