"""The paper's Table I, reproduced: each row averaged over seeded trials.

Rows (Section IV-D, 25 robots as in the paper's simulations):

* ``Constant, 0``: the way-points {1, 1, 0.5, 1, 0.5} then {1, -1, -0.5, 0.5, 1}, ideal motors;
* ``Constant, 0.03``: the same with the stepper minimum speed v_min = 0.03 m/s;
* ``Time-varying, 0.03``: the sinusoid, v_min = 0.03 m/s.

Trial k uses seed k: a new jittered start and new headings.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from skyherd.sim.scenario import Scenario, load_scenario, parse_scenario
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


def _variant(name: str, robots: int, v_min: float, **start: Any) -> Scenario:
    data = load_scenario(name).model_dump()
    data["robots"] = robots
    data["robot"]["v_min"] = v_min
    data["start"].update(start)
    data["aerial"]["z_des"] = 3.0
    return parse_scenario(data, f"table1 {name}")


def table1_rows(robots: int = 25) -> list[Row]:
    """The three rows of Table I as scenarios."""
    return [
        Row("Constant, 0", _variant("waypoints", robots, 0.0, spacing=1.0, jitter=0.05)),
        Row("Constant, 0.03", _variant("waypoints", robots, 0.03, spacing=1.0, jitter=0.05)),
        Row("Time-varying, 0.03", _variant("sinusoid", robots, 0.03)),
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
        results.append({
            "row": row.label,
            "scenario": row.scenario.name,
            "robots": row.scenario.robots,
            "v_min": row.scenario.robot.v_min,
            "trials": trials,
            "mse": mse,
            "mse_worst_trial": {k: float(np.max([s["mse"][k] for s in summaries])) for k in mse},
            "paper": PAPER_TABLE1.get(row.label),
            "collisions": int(sum(s["collisions"] for s in summaries)),
            "min_separation": float(min(s["min_separation"] for s in summaries)),
            "epsilon": summaries[0]["epsilon"],
            "window": summaries[0]["windows"],
        })
    return results


def matches_paper(result: dict[str, Any]) -> bool:
    """Every averaged MSE at or below the paper's figure, as printed to four decimals."""
    paper = result["paper"]
    return all(round(result["mse"][k], 4) <= paper[k] for k in ("xy", "theta", "shape"))
