"""Stress trials of collision avoidance: the same seeded runs with the triad rule, without avoidance, and
with plain pairwise repulsion (the baseline that is not in the null space of d phi).

A trial is one run of a scenario at one team size and seed. Per trial: collisions (robot-steps in which a
reference point is closer than 2 epsilon to another), the smallest separation in units of 2 epsilon, the
abstract-state MSE, the largest |(mu_dot, Sigma_dot)| of u_hat, and the fraction of robot-steps in which
avoidance acted.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.aerial.admissible import admissible_min
from skyherd.errors import ScenarioError, ShapeRaisedWarning
from skyherd.sim.scenario import Scenario, SinusoidSection, load_scenario
from skyherd.sim.simulator import Simulation

MODES = ("triads", "none", "repulsion")
"""Avoidance by the null-space triads, no avoidance, and the plain repulsion baseline."""


def trial_scenario(
    scenario: str,
    n: int,
    seed: int,
    mode: str,
    duration: float | None = None,
    backend: str | None = None,
    min_shape: float | None = 2.0,
) -> tuple[Scenario, float]:
    """The scenario of one stress trial and the sinusoid's shape scale (``stress_trial``)."""
    if mode not in MODES:
        raise ScenarioError(f"mode must be one of {MODES}, got {mode!r}")
    base = load_scenario(scenario)
    changes: dict[str, Any] = {
        "robots": n,
        "seed": seed,
        "duration": duration,
        "backend": backend,
        "avoidance.enabled": mode != "none",
        "avoidance.method": "repulsion" if mode == "repulsion" else None,
    }
    scale = 1.0
    tr = base.trajectory
    if min_shape is not None and isinstance(tr, SinusoidSection):
        rho = base.packing_radius()
        scale = max(1.0, min_shape * admissible_min(n, rho) / float(np.sqrt(tr.s1 * tr.s2)))
        changes["trajectory.s1"], changes["trajectory.s2"] = tr.s1 * scale, tr.s2 * scale
        if scale > 1.0 and base.start.kind == "grid":
            changes["start.spacing"] = base.start.spacing * float(np.sqrt(scale * base.robots / n))
    return base.override(changes, f"{scenario} stress trial"), scale


def stress_trial(
    scenario: str,
    n: int,
    seed: int,
    mode: str,
    duration: float | None = None,
    backend: str | None = None,
    min_shape: float | None = 2.0,
) -> dict[str, Any]:
    """One seeded run of ``scenario`` with n robots in one of ``MODES`` (on ``backend``, if given, else the
    scenario's world).

    ``min_shape``: a sinusoid whose constant shape is below ``min_shape`` times the admissible minimum of n
    robots is scaled up to it (same aspect), so that the runs with and without avoidance compare two
    physical runs; None keeps the shape as written (the packing bound then raises it to s_min). A scaled
    sinusoid's start grid is spaced by sqrt(scale n0 / n) (n0 the scenario's own team size), so the team
    starts as much wider than its command as the scenario as written does.
    """
    sc, scale = trial_scenario(scenario, n, seed, mode, duration, backend, min_shape)
    sim = Simulation(sc, record_every=max(1, sc.steps))
    with warnings.catch_warnings():  # counted in shape_raised_steps instead
        warnings.simplefilter("ignore", ShapeRaisedWarning)
        s = sim.run().summary
    return {
        "scenario": scenario,
        "N": n,
        "seed": seed,
        "mode": mode,
        "shape_scale": scale,
        "collisions": s["collisions"],
        "min_separation_2eps": s["min_separation"] / (2 * s["epsilon"]),
        "mse": s["mse"],
        "null_residual_max": s["avoidance"]["null_residual_max"],
        "null_residual_rel_max": s["avoidance"]["null_residual_rel_max"],
        "acted_fraction": s["avoidance"]["acted_fraction"],
        "shape_raised_steps": s["shape_raised_steps"],
        "wall_time": s["wall_time"],
        "backend": sc.backend,
        "contacts": s.get("contacts"),
    }


def aggregate(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, N, mode): totals, worst cases and mean MSE over the trials."""
    groups: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for t in trials:
        groups.setdefault((t["scenario"], t["N"], t["mode"]), []).append(t)
    rows = []
    for (scenario, n, mode), ts in groups.items():
        rows.append(
            {
                "scenario": scenario,
                "N": n,
                "mode": mode,
                "trials": len(ts),
                "collisions": int(sum(t["collisions"] for t in ts)),
                "trials_with_collisions": int(sum(t["collisions"] > 0 for t in ts)),
                "min_separation_2eps": float(min(t["min_separation_2eps"] for t in ts)),
                "mse": {k: float(np.mean([t["mse"][k] for t in ts])) for k in ("xy", "theta", "shape")},
                "null_residual_max": float(max(t["null_residual_max"] for t in ts)),
                "null_residual_rel_max": float(max(t["null_residual_rel_max"] for t in ts)),
                "acted_fraction": float(np.mean([t["acted_fraction"] for t in ts])),
                "shape_raised_steps": int(sum(t["shape_raised_steps"] for t in ts)),
                "wall_time": float(sum(t["wall_time"] for t in ts)),
                "shape_scale": float(ts[0].get("shape_scale", 1.0)),
                "contacts": (
                    None
                    if any(t.get("contacts") is None for t in ts)
                    else int(sum(t["contacts"] for t in ts))
                ),
            }
        )
    return rows


def mse_ratio(rows: list[dict[str, Any]], scenario: str, n: int) -> dict[str, float] | None:
    """MSE with the triads over MSE without avoidance, per component (None if either is missing)."""
    by = {r["mode"]: r for r in rows if r["scenario"] == scenario and r["N"] == n}
    if "triads" not in by or "none" not in by:
        return None
    out = {}
    for k in ("xy", "theta", "shape"):
        a, b = by["triads"]["mse"][k], by["none"]["mse"][k]
        out[k] = float(a / b) if b > 0 else (1.0 if a == b else float("inf"))
    return out


def _trial_key(args: tuple[Any, ...]) -> str:
    """The identity of one planned trial, as stored in a checkpoint file."""
    return json.dumps(list(args))


def _load_checkpoint(path: Path) -> dict[str, dict[str, Any]]:
    """Finished trials of an earlier, interrupted run: key -> result (a torn last line is ignored)."""
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            done[rec["key"]] = rec["result"]
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


def run_stress(
    scenarios: tuple[str, ...],
    sizes: tuple[int, ...],
    trials: int,
    modes: tuple[str, ...] = MODES,
    duration: float | None = None,
    progress: Callable[[int], None] | None = None,
    backend: str | None = None,
    min_shape: float | None = 2.0,
    jobs: int = 1,
    checkpoint: Path | None = None,
) -> list[dict[str, Any]]:
    """Every (scenario, N, seed, mode) trial; seeds 0 .. trials - 1, run seed by seed.

    With ``jobs`` > 1 the trials run in that many worker processes; each trial is seeded, so the results
    (returned in the same order) are those of ``jobs = 1``. With ``checkpoint``, every finished trial is
    appended to that file (one JSON line), and trials already in it are not run again: an interrupted run
    resumes where it stopped.
    """
    # seed by seed, so that an interrupted run holds the same seeds for every scenario, size and mode
    plan = [
        (scenario, n, seed, mode, duration, backend, min_shape)
        for seed in range(trials)
        for scenario in scenarios
        for n in sizes
        for mode in modes
    ]
    done = _load_checkpoint(checkpoint) if checkpoint is not None else {}
    results: list[dict[str, Any] | None] = [done.get(_trial_key(args)) for args in plan]
    todo = [i for i, r in enumerate(results) if r is None]
    if progress is not None and len(todo) < len(plan):
        progress(len(plan) - len(todo))
    sink = checkpoint.open("a") if checkpoint is not None else None

    def finish(i: int, result: dict[str, Any]) -> None:
        results[i] = result
        if sink is not None:
            sink.write(json.dumps({"key": _trial_key(plan[i]), "result": result}) + "\n")
            sink.flush()
        if progress is not None:
            progress(1)

    try:
        if jobs <= 1:
            for i in todo:
                finish(i, stress_trial(*plan[i]))
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(stress_trial, *plan[i]): i for i in todo}
                for fut in as_completed(futures):
                    finish(futures[fut], fut.result())
    finally:
        if sink is not None:
            sink.close()
    return [r for r in results if r is not None]
