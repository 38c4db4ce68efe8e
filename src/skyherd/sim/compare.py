"""Side-by-side comparisons of design choices on the same seeded runs.

``compare_forms``: the abstract controller in a-coordinates (Eq. 20) against its covariance form, from a
near-circular start (a square grid has s1 = s2) to random way-points, and on the sinusoid.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from skyherd.abstraction import to_covariance
from skyherd.sim.scenario import load_scenario, parse_scenario
from skyherd.sim.simulator import RunResult, Simulation

FORMS = ("abstract", "covariance")


def convergence_time(result: RunResult, tol: float = 0.01) -> float:
    """Last time at which |mu - mu_des| + ||Sigma - Sigma_des||_F exceeded ``tol`` (0 if never)."""
    a, d, t = result.arrays["a"], result.arrays["a_des"], result.arrays["t"]
    err = np.array(
        [
            np.linalg.norm(x[:2] - y[:2]) + np.linalg.norm(to_covariance(x)[1] - to_covariance(y)[1])
            for x, y in zip(a, d, strict=True)
        ]
    )
    late = np.flatnonzero(err > tol)
    return float(t[late[-1]]) if late.size else 0.0


def random_target(rng: np.random.Generator) -> list[float]:
    return [
        float(rng.uniform(-1, 1)),
        float(rng.uniform(-1, 1)),
        float(rng.uniform(-1.5, 1.5)),
        float(rng.uniform(0.4, 2.0)),
        float(rng.uniform(0.4, 2.0)),
    ]


def compare_forms(
    trials: int = 12, robots: int = 25, seed: int = 7, progress: Callable[[int], None] | None = None
) -> dict[str, dict[str, Any]]:
    """Per form: mean and worst convergence time and whole-run MSE over random way-points, and the
    sinusoid's whole-run MSE (the start is a grid, so every run begins at s1 = s2)."""
    rng = np.random.default_rng(seed)
    targets = [random_target(rng) for _ in range(trials)]
    out: dict[str, dict[str, Any]] = {}
    for form in FORMS:
        times, mses = [], []
        for k, target in enumerate(targets):
            sc = parse_scenario(
                {
                    "name": "forms",
                    "robots": robots,
                    "duration": 40.0,
                    "seed": k,
                    "start": {"kind": "grid", "spacing": 1.0},
                    "controller": {"form": form},
                    "trajectory": {"kind": "waypoints", "points": [target], "hold": 40.0},
                    "metrics": {"settle": 0.0},
                }
            )
            res = Simulation(sc).run()
            times.append(convergence_time(res))
            mses.append(res.summary["mse_whole_run"])
            if progress is not None:
                progress(1)
        sin_res = Simulation(load_scenario("sinusoid").override({"controller.form": form})).run()
        if progress is not None:
            progress(1)
        out[form] = {
            "convergence_time_mean": float(np.mean(times)),
            "convergence_time_max": float(np.max(times)),
            "waypoint_mse_whole_run": {
                k: float(np.mean([m[k] for m in mses])) for k in ("xy", "theta", "shape")
            },
            "sinusoid_mse_whole_run": sin_res.summary["mse_whole_run"],
            "sinusoid_mse": sin_res.summary["mse"],
        }
    return out
