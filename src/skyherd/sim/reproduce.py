"""The paper's Table I, reproduced: each row averaged over seeded trials.

Rows (Section IV-D, 25 robots as in the paper's simulations):

* ``Constant, 0``: the way-points {1, 1, 0.5, 1, 0.5} then {1, -1, -0.5, 0.5, 1}, ideal motors;
* ``Constant, 0.03``: the same with the stepper minimum speed v_min = 0.03 m/s;
* ``Time-varying, 0.03``: the sinusoid, v_min = 0.03 m/s.

Trial k uses seed k: a new jittered start and new headings. ``backend`` picks the world: ``kinematic``
(ideal differential drive) or ``mujoco`` (SCARAB rigid bodies, docs/physics.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from skyherd.sim.scenario import Scenario, load_scenario
from skyherd.sim.simulator import Simulation

PAPER_TABLE1 = {
    "Constant, 0": {"xy": 0.0000, "theta": 0.0000, "shape": 0.0000},
    "Constant, 0.03": {"xy": 0.0002, "theta": 0.0001, "shape": 0.0001},
    "Time-varying, 0.03": {"xy": 0.0023, "theta": 0.0894, "shape": 0.0980},
}


@dataclass(frozen=True)
class Row:
    label: str
    scenario: Scenario


def _variant(name: str, robots: int, v_min: float, backend: str = "kinematic", **start: Any) -> Scenario:
    changes = {"robots": robots, "backend": backend, "robot.v_min": v_min, "aerial.z_des": 3.0}
    changes |= {f"start.{key}": value for key, value in start.items()}
    return load_scenario(name).override(changes, f"table1 {name}")


def table1_rows(robots: int = 25, backend: str = "kinematic") -> list[Row]:
    """The three rows of Table I as scenarios, on the world ``backend``."""
    return [
        Row("Constant, 0", _variant("waypoints", robots, 0.0, backend, spacing=1.0, jitter=0.05)),
        Row("Constant, 0.03", _variant("waypoints", robots, 0.03, backend, spacing=1.0, jitter=0.05)),
        Row("Time-varying, 0.03", _variant("sinusoid", robots, 0.03, backend)),
    ]


def run_rows(
    rows: list[Row], trials: int, progress: Callable[[int], None] | None = None
) -> list[dict[str, Any]]:
    """Run every row ``trials`` times (seeds 0 .. trials-1) and average its MSE."""
    results = []
    for row in rows:
        summaries = []
        for seed in range(trials):
            sc = row.scenario.with_overrides(seed=seed)
            summaries.append(Simulation(sc).run().summary)
            if progress is not None:
                progress(1)
        mse = {k: float(np.mean([s["mse"][k] for s in summaries])) for k in ("xy", "theta", "shape")}
        results.append(
            {
                "row": row.label,
                "scenario": row.scenario.name,
                "robots": row.scenario.robots,
                "v_min": row.scenario.robot.v_min,
                "trials": trials,
                "mse": mse,
                "mse_worst_trial": {k: float(np.max([s["mse"][k] for s in summaries])) for k in mse},
                "paper": PAPER_TABLE1.get(row.label.split(", profile ")[0]),
                "collisions": int(sum(s["collisions"] for s in summaries)),
                "backend": row.scenario.backend,
                "contacts": (
                    None
                    if any(s.get("contacts") is None for s in summaries)
                    else int(sum(s["contacts"] for s in summaries))
                ),
                "min_separation": float(min(s["min_separation"] for s in summaries)),
                "epsilon": summaries[0]["epsilon"],
                "window": summaries[0]["windows"],
            }
        )
    return results


def matches_paper(result: dict[str, Any]) -> bool:
    """Every averaged MSE at or below the paper's figure, as printed to four decimals."""
    paper = result["paper"]
    return all(round(result["mse"][k], 4) <= paper[k] for k in ("xy", "theta", "shape"))


# --- Table II: the hardware experiment (Section IV-E), in simulation with the camera in the loop ---

PAPER_TABLE2 = {"Constant, 0.03": {"xy": 0.001, "theta": 0.008, "shape": 0.017}}
"""Table II: average MSE over twenty trials on four SCARABs, printed to three decimals."""


def table2_scenario(estimator: str = "camera") -> Scenario:
    """The ``waypoints`` built-in as the paper flew it: 4 robots, v_min = 0.03 m/s, the way-points
    {1, 1, 0.5, 1, 0.5} then {1, -1, -0.5, 0.5, 1}, the aerial robot held at 1.5 m (it starts there, above
    the team) and the abstract state estimated by ``estimator`` (the camera)."""
    base = load_scenario("waypoints")
    cx, cy = base.start.center
    changes = {
        "robots": 4,
        "robot.v_min": 0.03,
        "estimator": estimator,
        "aerial.z_des": 1.5,
        "aerial.start": (float(cx), float(cy), 1.5),
        "perception.altitude.mode": "fixed",
        "trajectory.points": [(1.0, 1.0, 0.5, 1.0, 0.5), (1.0, -1.0, -0.5, 0.5, 1.0)],
    }
    return base.override(changes, "table2 waypoints")


def run_table2(
    trials: int = 20,
    estimator: str = "camera",
    progress: Callable[[int], None] | None = None,
    profile: str | None = None,
) -> dict[str, Any]:
    """Table II's row averaged over ``trials`` seeded trials (seed k: a new jittered start, new headings,
    new sensor noise), with the estimator's own accuracy beside it; ``profile`` adds a named set of
    disturbances (``sim.profiles``)."""
    from skyherd.sim.profiles import with_profile

    base = with_profile(table2_scenario(estimator), profile)
    summaries = []
    for seed in range(trials):
        summaries.append(Simulation(base.with_overrides(seed=seed)).run().summary)
        if progress is not None:
            progress(1)
    keys = ("xy", "theta", "shape")
    est_keys = ("mu", "theta", "s1", "s2")

    def mean_rms(k: str) -> float | None:
        vals = [s["estimation"]["rms"][k] for s in summaries if s["estimation"]["rms"][k] is not None]
        return float(np.sqrt(np.mean(np.square(vals)))) if vals else None

    return {
        "row": "Constant, 0.03",
        "scenario": base.name,
        "robots": base.robots,
        "v_min": base.robot.v_min,
        "aerial_z": base.aerial.z_des,
        "estimator": estimator,
        "trials": trials,
        "mse": {k: float(np.mean([s["mse"][k] for s in summaries])) for k in keys},
        "mse_worst_trial": {k: float(np.max([s["mse"][k] for s in summaries])) for k in keys},
        "paper": PAPER_TABLE2["Constant, 0.03"],
        "estimation_rms": {k: mean_rms(k) for k in est_keys},
        "n_seen_min": int(min(s["estimation"]["n_seen_min"] for s in summaries)),
        "collisions": int(sum(s["collisions"] for s in summaries)),
        "min_separation": float(min(s["min_separation"] for s in summaries)),
        "epsilon": summaries[0]["epsilon"],
        "windows": summaries[0]["windows"],
    }


def matches_table2(result: dict[str, Any]) -> bool:
    """Every averaged MSE at or below Table II's figure, as printed to three decimals."""
    return all(round(result["mse"][k], 3) <= result["paper"][k] for k in ("xy", "theta", "shape"))
