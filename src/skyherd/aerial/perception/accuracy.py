"""How well the aerial robot knew the team: the broadcast estimate a_est against phi of the true q.

Errors are measured on the ellipse (``abstract_error``: the truth is re-described nearest the estimate's
theta, and the theta error wrapped on the pi/2 symmetry). The theta error is left out where the team is
nearly circular, |s1 - s2| / (s1 + s2) < ``ROUND``, because there theta is undefined and its error says
nothing about the ellipse (the error of the ellipse itself is then carried by s1 and s2).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyherd.abstraction.ellipse import abstract_error

ROUND = 0.1


def estimation_errors(a: NDArray[np.float64], a_est: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 4): |mu error|, theta error (NaN near a circle), s1 error, s2 error of a_est against a."""
    err = abstract_error(np.atleast_2d(a_est), np.atleast_2d(a))
    a = np.atleast_2d(a)
    round_ = np.abs(a[:, 3] - a[:, 4]) < ROUND * (a[:, 3] + a[:, 4])
    theta = np.where(round_, np.nan, err[:, 2])
    return np.column_stack([np.hypot(err[:, 0], err[:, 1]), theta, err[:, 3], err[:, 4]])


def _rms(e: NDArray[np.float64], mask: NDArray[np.bool_]) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for j, key in enumerate(("mu", "theta", "s1", "s2")):
        col = e[mask, j]
        col = col[np.isfinite(col)]
        out[key] = float(np.sqrt(np.mean(col**2))) if col.size else None
    return out


def estimation_summary(
    t: NDArray[np.float64],
    a: NDArray[np.float64],
    a_est: NDArray[np.float64],
    n_seen: NDArray[np.float64],
    windows: list[tuple[float, float]],
) -> dict[str, Any]:
    """RMS errors of the estimate in the MSE windows and from the first fix (>= 3 robots seen) on."""
    e = estimation_errors(a, a_est)
    fixed = np.flatnonzero(n_seen >= 3)
    first = int(fixed[0]) if fixed.size else len(t)
    after = np.arange(len(t)) >= first
    in_win = np.zeros(len(t), dtype=bool)
    for t0, t1 in windows:
        in_win |= (t >= t0 - 1e-9) & (t < t1 - 1e-9)
    return {
        "rms": _rms(e, in_win & after),
        "rms_from_first_fix": _rms(e, after),
        "first_fix": float(t[first]) if first < len(t) else None,
        "n_seen_min": int(n_seen[after].min()) if after.any() else 0,
        "n_seen_mean": float(n_seen[after].mean()) if after.any() else 0.0,
        "theta_excluded_below": ROUND,
    }
