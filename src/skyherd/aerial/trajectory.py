"""Desired abstract trajectories a_des(t) with their feed-forward a_dot_des(t), as given by an operator."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyherd.errors import ShapeCommandError


def check_shape_command(a: NDArray[np.float64], what: str) -> None:
    """Reject a commanded abstract state that no team can take: non-finite, or s1, s2 not > 0."""
    if a.shape != (5,):
        raise ShapeCommandError(
            f"{what}: an abstract state has 5 numbers (mu_x, mu_y, theta, s1, s2), got {a.size}"
        )
    if not np.all(np.isfinite(a)):
        raise ShapeCommandError(f"{what}: abstract state {a.tolist()} is not finite")
    if a[3] <= 0 or a[4] <= 0:
        raise ShapeCommandError(
            f"{what}: shape variances must be positive, got s1 = {a[3]:g}, s2 = {a[4]:g} "
            "(a variance of zero or less is a team on a line or at a point)"
        )


class Trajectory(Protocol):
    """a_des(t) and a_dot_des(t)."""

    def __call__(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...

    def segments(self, duration: float) -> list[tuple[float, float]]:
        """Intervals over which a_des is one constant way-point or one continuous curve."""
        ...


@dataclass(frozen=True)
class Waypoints:
    """Constant a_des held for ``hold`` seconds each, in turn; a_dot_des = 0 (Section IV-D, IV-E)."""

    points: tuple[tuple[float, float, float, float, float], ...]
    hold: float

    def __post_init__(self) -> None:
        if len(self.points) == 0:
            raise ShapeCommandError("way-points: at least one way-point is needed")
        if not self.hold > 0:
            raise ShapeCommandError(f"way-points: hold time must be positive, got {self.hold}")
        for i, p in enumerate(self.points):
            check_shape_command(np.asarray(p, dtype=float), f"way-point {i}")

    def __call__(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        i = min(int(max(t, 0.0) // self.hold), len(self.points) - 1)
        return np.array(self.points[i], dtype=float), np.zeros(5)

    def segments(self, duration: float) -> list[tuple[float, float]]:
        out = []
        for i in range(len(self.points)):
            t0 = i * self.hold
            t1 = duration if i == len(self.points) - 1 else min((i + 1) * self.hold, duration)
            if t0 < duration:
                out.append((t0, t1))
        return out


@dataclass(frozen=True)
class Sinusoid:
    """The paper's time-varying trajectory (Section IV-D):

    mu_x = x0 + speed t, mu_y = amplitude sin(2 pi mu_x / wavelength),
    theta = arctan(cos(2 pi mu_x / wavelength)), s1 and s2 constant, with the analytic a_dot_des.
    """

    speed: float = 0.1
    wavelength: float = 10.0
    amplitude: float = 1.0
    s1: float = 1.5
    s2: float = 1.0
    x0: float = 0.0

    def __post_init__(self) -> None:
        check_shape_command(np.array([0, 0, 0, self.s1, self.s2], dtype=float), "sinusoid")
        if not self.wavelength > 0:
            raise ShapeCommandError(f"sinusoid: wavelength must be positive, got {self.wavelength}")

    def __call__(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        k = 2 * np.pi / self.wavelength
        x = self.x0 + self.speed * t
        ck, sk = np.cos(k * x), np.sin(k * x)
        a = np.array([x, self.amplitude * sk, np.arctan(ck), self.s1, self.s2])
        a_dot = np.array(
            [self.speed, self.amplitude * k * ck * self.speed, -k * sk * self.speed / (1 + ck**2), 0.0, 0.0]
        )
        return a, a_dot

    def segments(self, duration: float) -> list[tuple[float, float]]:
        return [(0.0, duration)]


def sample(traj: Trajectory, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """a_des and a_dot_des at every time in ``t`` ((T, 5) each)."""
    pairs = [traj(float(ti)) for ti in np.atleast_1d(t)]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
