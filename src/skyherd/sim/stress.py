"""Stress trials of collision avoidance: the same seeded runs with the triad rule, without avoidance, with
plain pairwise repulsion (the baseline that is not in the null space of d phi), and with the separation rule
and the aerial robot's compensation (``sim.jam``).

A trial is one run of a scenario at one team size and seed. Per trial: collisions (robot-steps in which a
reference point is closer than 2 epsilon to another), the smallest separation in units of 2 epsilon, the
abstract-state MSE, the largest |(mu_dot, Sigma_dot)| of u_hat, the fraction of robot-steps in which
avoidance acted, and the jam's measures (``sim.jam.JamMeter``): the final over the commanded shape at the end
of the commanded shape's last hold, and what avoidance left in the team's motion after the compensation.

The trials run on Dask distributed (``run_stress``): a cluster in this process (one worker) or on this
machine (``jobs`` worker processes) by default, or the cluster of a running scheduler (``scheduler =
"tcp://HOST:PORT"``). Every trial is seeded and independent, so the results do not depend on where or in
which order they ran.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.aerial.admissible import admissible_min
from skyherd.errors import ScenarioError, ShapeRaisedWarning
from skyherd.sim import jam
from skyherd.sim.campaign import checkpoint_key, package_version, run_trials, trial_base
from skyherd.sim.scenario import Scenario, SinusoidSection
from skyherd.sim.simulator import Simulation

MODES = ("triads", "none", "repulsion", "separation+comp")
"""Avoidance by the null-space triads, no avoidance, the plain repulsion baseline, and the separation rule
with the aerial robot's compensation (``sim.jam.MODES``)."""

RESULT_FIELDS = 2
"""Version of a trial's result fields, part of a checkpoint's key: a stored trial of another version (the
jam's measures were added in 2) is run again rather than read without them."""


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
    base = trial_base(scenario)
    changes: dict[str, Any] = {
        "robots": n,
        "seed": seed,
        "duration": duration,
        "backend": backend,
        "avoidance.enabled": mode != "none",
        "avoidance.method": "repulsion" if mode == "repulsion" else None,
        "avoidance.compensate": False if mode == "none" else None,  # nothing to compensate
    }
    if mode == "separation+comp":
        changes |= jam.MODES[mode]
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
    scenario's world), measured by ``sim.jam.measured_run`` (its ``JamMeter``'s measures are in the result).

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
        result, meter = jam.measured_run(sim)
    s = result.summary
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
        **meter.as_dict(),
        "shape_raised_steps": s["shape_raised_steps"],
        "wall_time": s["wall_time"],
        "backend": sc.backend,
        "contacts": s.get("contacts"),
    }


def aggregate(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, N, mode): totals, worst cases and mean MSE over the trials, and the jam's
    measures over them (``sim.jam.effect_summary``)."""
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
                **jam.effect_summary(ts),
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


def mse_ratio(rows: list[dict[str, Any]], scenario: str, n: int) -> dict[str, float | None] | None:
    """MSE with the triads over MSE without avoidance, per component (None if either row is missing).

    A component is None when the ratio cannot be computed (``ratio_reason`` says why): an MSE that is not
    a number (the runs end inside the settling window) or a zero MSE without avoidance under a non-zero
    one with it."""
    by = {r["mode"]: r for r in rows if r["scenario"] == scenario and r["N"] == n}
    if "triads" not in by or "none" not in by:
        return None
    out: dict[str, float | None] = {}
    for k in ("xy", "theta", "shape"):
        a, b = by["triads"]["mse"][k], by["none"]["mse"][k]
        if a is None or b is None or not (np.isfinite(a) and np.isfinite(b)):
            out[k] = None
        elif b > 0:
            out[k] = float(a / b)
        else:
            out[k] = 1.0 if a == b else None
    return out


def ratio_reason(rows: list[dict[str, Any]], scenario: str, n: int) -> str | None:
    """Why ``mse_ratio`` has no number for some component, in words (None if it has every one)."""
    ratio = mse_ratio(rows, scenario, n)
    if ratio is None or all(v is not None for v in ratio.values()):
        return None
    by = {r["mode"]: r for r in rows if r["scenario"] == scenario and r["N"] == n}
    mse = [by[m]["mse"][k] for m in ("triads", "none") for k in ratio]
    if any(v is None or not np.isfinite(v) for v in mse):
        return (
            "no steady-state MSE: the runs end before the settling window (metrics.settle) is over; "
            "use a longer --duration"
        )
    return "the MSE without avoidance is 0 and the one with it is not: no finite ratio"


def _version() -> str:
    return package_version()


def _trial_key(args: tuple[Any, ...]) -> str:
    """The identity of one planned trial, as stored in a checkpoint file: the trial's arguments, a hash of
    its resolved scenario (every field, after the trial's changes), the package's version and
    ``RESULT_FIELDS``, so that a checkpoint is never reused for a scenario file that changed, nor by another
    version of the code or of the result's fields."""
    scenario, n, seed, mode, duration, backend, min_shape = args
    resolved, _ = trial_scenario(scenario, n, seed, mode, duration, backend, min_shape)
    return checkpoint_key(args, resolved.model_dump_json(), _version(), RESULT_FIELDS)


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
    scheduler: str | None = None,
    first_seed: int = 0,
) -> list[dict[str, Any]]:
    """Every (scenario, N, seed, mode) trial; seeds ``first_seed`` .. ``first_seed + trials - 1``, planned
    seed by seed, run on Dask (``sim.campaign.run_trials``).

    Each trial is seeded, so the results (returned in the plan's order) are the same for any number of
    workers and any cluster. With ``checkpoint``, every finished trial is appended to that file (one JSON
    line, keyed by ``_trial_key``), and trials already in it are not run again: an interrupted run
    resumes where it stopped. A KeyboardInterrupt cancels the trials still queued and closes the cluster
    (no worker is left behind) before it propagates.
    """
    # seed by seed, so that an interrupted run holds the same seeds for every scenario, size and mode
    plan = [
        (scenario, n, seed, mode, duration, backend, min_shape)
        for seed in range(first_seed, first_seed + trials)
        for scenario in scenarios
        for n in sizes
        for mode in modes
    ]
    keys = [_trial_key(args) for args in plan]
    return run_trials(
        stress_trial,
        plan,
        keys,
        prefix="stress",
        progress=progress,
        jobs=jobs,
        checkpoint=checkpoint,
        scheduler=scheduler,
    )
