"""Shape admissibility: the smallest ellipse that N robots can fill without contact (Section III-B).

The paper notes that avoidance fails "when the volume of the ellipsoid becomes small relative to the
number and size of robots". N discs of radius rho = epsilon + delta / 2 cover at least N pi rho^2 / eta,
eta = pi / (2 sqrt 3) the density of the densest packing; robots spread over an ellipse of variances
s1, s2 fill pi 4 sqrt(s1 s2) (MATH.md section 6). So a shape is admissible when

    sqrt(s1 s2) >= s_min = N rho^2 / (4 eta).

The aerial robot knows N only as its camera count; a commanded shape below the bound is raised to it,
keeping its aspect ratio s1 / s2, with the feed-forward of the raised shape.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from skyherd.abstraction.ellipse import S1, S2

PACKING_DENSITY: float = np.pi / (2 * np.sqrt(3))
"""eta: the fraction of the plane covered by the hexagonal packing of equal discs."""


def admissible_min(n: int, rho: float) -> float:
    """s_min: the smallest sqrt(s1 s2) for n discs of radius rho."""
    return n * rho**2 / (4 * PACKING_DENSITY)


def admissible_command(
    a_des: NDArray[np.float64], a_dot_des: NDArray[np.float64], n: int, rho: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """(a_des, a_dot_des, raised): the command itself, or raised to sqrt(s1 s2) = s_min.

    Raised, s1' = s_min sqrt(s1 / s2) and s2' = s_min sqrt(s2 / s1), so
    s1'_dot = s1' (s1_dot / s1 - s2_dot / s2) / 2 and s2'_dot = -s2' (s1_dot / s1 - s2_dot / s2) / 2.
    """
    s1, s2 = float(a_des[S1]), float(a_des[S2])
    floor = admissible_min(n, rho)
    if n < 1 or s1 <= 0 or s2 <= 0 or np.sqrt(s1 * s2) >= floor:
        return a_des, a_dot_des, False
    a = np.array(a_des, dtype=float)
    a_dot = np.array(a_dot_des, dtype=float)
    ratio = np.sqrt(s1 / s2)
    a[S1], a[S2] = floor * ratio, floor / ratio
    rel = 0.5 * (a_dot_des[S1] / s1 - a_dot_des[S2] / s2)
    a_dot[S1], a_dot[S2] = a[S1] * rel, -a[S2] * rel
    return a, a_dot, True
