"""One ground robot's controller: own pose + broadcast -> wheel speeds (Eqs. 3, 11, 15).

``ground_command`` is written for one robot and evaluated, unchanged, on stacked poses: the simulator
calls it once for the whole team; ``GroundRobot`` wraps it for a single robot running its own loop.
Its inputs are the robot's own pose and the broadcast, and nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.abstraction.field import apply_field, field_matrix, lyapunov_field_matrix
from skyherd.aerial.broadcast import Broadcast
from skyherd.ground.motor import (
    apply_motor_limits,
    reference_point,
    reference_to_unicycle,
    unicycle_to_wheels,
)
from skyherd.ground.robot import SCARAB, DiffDrive

LawForm = Literal["lyapunov", "eq11"]
Array = NDArray[np.float64]


@dataclass(frozen=True)
class GroundCommand:
    """What a robot decided this step: the abstract term u~ (Eq. 11), the avoidance term u^ (Eq. 14),
    and the wheel speeds the motors run at."""

    u_tilde: Array
    u_hat: Array
    left: Array
    right: Array


def field_of(broadcast: Broadcast, law: LawForm = "lyapunov") -> tuple[Array, Array]:
    """(mu_dot, A) of the minimum-norm field for this broadcast, by either of its two forms."""
    if law == "eq11":
        return field_matrix(broadcast.a, broadcast.a_dot)
    return lyapunov_field_matrix(broadcast.a, broadcast.a_dot)


def ground_command(
    q: Array,
    heading: Array,
    broadcast: Broadcast,
    robot: DiffDrive = SCARAB,
    law: LawForm = "lyapunov",
    u_hat: Array | None = None,
    *,
    hold: ArrayLike | None = None,
) -> GroundCommand:
    """The whole per-robot chain for a robot's reference point q and heading unit vector, shapes (2,),
    or (N, 2) for many robots, each treated alone.

    u = u~ + u^ (Eq. 15), u~ the minimum-norm field at the robot's reference point (Eq. 11), mapped
    through Eq. 3 to (v, omega), then to wheel speeds under the motor limits.

    ``hold`` (a bool, or (N,) bools): robots in danger of a collision (Eq. 12). They keep only the
    non-compressive part of the field, mu_dot + A_+ (q - mu), so that the abstract term never brings two
    of them closer (``skyherd.ground.avoidance``).
    """
    mu_dot, mat = field_of(broadcast, law)
    u_tilde = apply_field(q, broadcast.a[:2], mu_dot, mat)
    if hold is not None and np.any(hold):
        from skyherd.ground.avoidance import noncompressive_part

        held = apply_field(q, broadcast.a[:2], mu_dot, noncompressive_part(mat))
        u_tilde = np.where(np.asarray(hold, dtype=bool)[..., None], held, u_tilde)
    if u_hat is None:
        u_hat = np.zeros_like(u_tilde)
        u = u_tilde
    else:
        u = u_tilde + u_hat
    v, omega = reference_to_unicycle(u, heading, robot.offset)
    left, right = apply_motor_limits(*unicycle_to_wheels(v, omega, robot.wheel_base), robot)
    return GroundCommand(u_tilde=u_tilde, u_hat=u_hat, left=left, right=right)


@dataclass
class GroundRobot:
    """A single ground robot's controller, as it would run on board.

    >>> robot = GroundRobot()
    >>> left, right = robot.step(pose=(0.0, 0.0, 0.0), broadcast=msg)   # doctest: +SKIP
    """

    robot: DiffDrive = field(default_factory=lambda: SCARAB)
    law: LawForm = "lyapunov"

    def step(self, pose: ArrayLike, broadcast: Broadcast) -> tuple[float, float]:
        """Own pose (x, y, heading) of the axle centre and the latest broadcast -> (left, right) m/s."""
        x, y, th = (float(v) for v in pose)
        heading = np.array([np.cos(th), np.sin(th)])
        q = reference_point(np.array([x, y]), heading, self.robot.offset)
        cmd = ground_command(q, heading, broadcast, self.robot, self.law)
        return float(cmd.left), float(cmd.right)
