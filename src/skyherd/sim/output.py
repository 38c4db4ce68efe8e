"""Writing a run to disk: ``trajectory.npz`` and ``summary.json``.

trajectory.npz (T recorded steps, N robots; state before each step and the commands computed from it):

=============  =========  ===================================================================
key            shape      meaning
=============  =========  ===================================================================
t              (T,)       time, s
q              (T, N, 2)  reference points, world frame
pose           (T, N, 3)  axle centre (x, y) and heading
a              (T, 5)     true abstract state of q (theta tracked continuously)
a_des          (T, 5)     desired abstract state
a_est          (T, 5)     the abstract state the aerial robot broadcast
a_dot_cmd      (T, 5)     the abstract velocity it broadcast
u_tilde        (T, N, 2)  abstract term of each robot's velocity (Eq. 11 on the broadcast)
u_hat          (T, N, 2)  avoidance term (Eq. 14)
aerial         (T, 3)     aerial robot's position
wheels         (T, N, 2)  left and right wheel speeds the motors ran at, m/s
n_seen         (T,)       robots the aerial robot counted
=============  =========  ===================================================================
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.sim.simulator import RunResult


def write_npz(result: RunResult, path: Path) -> Path:
    np.savez_compressed(path, **result.arrays)
    return path


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if np.isfinite(value) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def write_summary(summary: dict[str, Any], path: Path) -> Path:
    path.write_text(json.dumps(_jsonable(summary), indent=2) + "\n")
    return path


def write_run(result: RunResult, out: Path, figures: bool = True, animation: bool = True) -> list[Path]:
    """Write every artifact of a run into ``out``; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_npz(result, out / "trajectory.npz")]
    if figures:
        from skyherd.viz import figures as fig

        paths += fig.write_figures(result, out, animation=animation)
    paths.append(write_summary(result.summary, out / "summary.json"))
    return paths
