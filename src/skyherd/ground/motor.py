"""From the reference point's velocity to the wheels and back (Eq. 3), with the motors' limits.

All functions take one robot's values or stacked arrays of many robots, each treated alone; vectors have
shape (..., 2) and the heading is passed as its unit vector (cos theta_i, sin theta_i).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from skyherd.model.diffdrive import DiffDrive, unicycle_to_wheels, wheels_to_unicycle

Array = NDArray[np.float64]

__all__ = [
    "apply_motor_limits",
    "pair",
    "reference_point",
    "reference_to_unicycle",
    "stepper",
    "unicycle_to_reference",
    "unicycle_to_wheels",
    "wheels_to_unicycle",
]


def pair(x: Array, y: Array) -> Array:
    """Stack two components into (..., 2), each component contiguous in memory."""
    return np.moveaxis(np.stack((x, y)), 0, -1)


def reference_point(xy: Array, heading: Array, offset: float) -> Array:
    """P_i = axle centre + L (cos theta_i, sin theta_i) (Fig. 1(a))."""
    return xy + offset * heading


def unicycle_to_reference(v: Array, omega: Array, heading: Array, offset: float) -> Array:
    """Eq. 3: (x_dot, y_dot) = [[c, -L s], [s, L c]] (v, omega)."""
    c, s = heading[..., 0], heading[..., 1]
    lat = offset * omega
    return pair(c * v - s * lat, s * v + c * lat)


def reference_to_unicycle(u: Array, heading: Array, offset: float) -> tuple[Array, Array]:
    """Eq. 3 inverted (MATH.md section 5): v = c ux + s uy, omega = (-s ux + c uy) / L."""
    c, s = heading[..., 0], heading[..., 1]
    ux, uy = u[..., 0], u[..., 1]
    v = c * ux
    v += s * uy
    omega = c * uy
    omega -= s * ux
    omega /= offset
    return v, omega


def apply_motor_limits(left: Array, right: Array, robot: DiffDrive) -> tuple[Array, Array]:
    """The wheel speeds the motors actually run at.

    1. Saturation: if either wheel exceeds ``wheel_speed_max``, both are scaled by the same factor, which
       keeps the path's curvature (the robot slows down along the same arc).
    2. Stepper minimum (Section IV-D): a wheel cannot run steadily below ``v_min``; it runs at the nearest
       speed it can hold, 0 below v_min / 2 and v_min (same sign) from there up to v_min.
    """
    top = np.maximum(np.abs(left), np.abs(right))
    if (top > robot.wheel_speed_max).any():
        scale = robot.wheel_speed_max / np.maximum(top, robot.wheel_speed_max)
        left, right = left * scale, right * scale
    if robot.v_min > 0:
        left, right = stepper(left, robot.v_min), stepper(right, robot.v_min)
    return left, right


def stepper(w: Array, v_min: float) -> Array:
    """The nearest speed a stepper can hold: 0, or at least v_min in magnitude (same sign)."""
    mag = np.abs(w)
    held = np.maximum(mag, v_min)
    held *= mag >= 0.5 * v_min
    return np.copysign(held, w)
