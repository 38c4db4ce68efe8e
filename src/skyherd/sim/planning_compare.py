"""Planning in the abstract space against its two baselines, on the same maps, starts and seeds.

The methods (``METHODS``):

- ``abstraction``: the aerial robot plans a(t) in the abstract space (``aerial.planning``) and the team
  follows it by Eq. 11, with avoidance, as ``skyherd run`` runs a ``kind = "plan"`` scenario;
- ``rigid``: the same planner and the same run with the shape fixed to the start's (``trajectory.rigid``):
  a rigid virtual structure, only its position and orientation planned, the approach the paper argues
  against (Section I);
- ``per-robot``: no abstraction and no aerial robot: each robot drives to its own goal slot with local
  avoidance (``sim.navigation``).

One trial is one (scenario, team size, seed, method). A run stops once the team has held the goal for the
scenario's ``metrics.settle`` seconds (every method alike), when the planner has stopped the team, or at the
scenario's duration. Success: the goal reached (the team's mean within the tolerance, its shape within the
relative tolerance; a rigid formation's mean only) with no robot-robot collision and no obstacle contact in
the whole run. The trials run on Dask with a checkpoint (``sim.campaign.run_trials``), like ``skyherd
stress``.
"""

from __future__ import annotations

import re
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from skyherd.aerial.planning import PlanningError, goal_reached
from skyherd.errors import ScenarioError, ShapeRaisedWarning
from skyherd.sim.campaign import checkpoint_key, package_version, run_trials, trial_base
from skyherd.sim.compose import goal_state
from skyherd.sim.scenario import PlanSection, Scenario
from skyherd.sim.simulator import Simulation

METHODS = ("abstraction", "rigid", "per-robot")
"""The planner in the abstract space, the rigid virtual structure, per-robot navigation."""

SCENARIOS = ("corridor", "forest", "doors")
"""The built-in planning scenarios (docs/planning.md)."""

RESULT_FIELDS = 1
"""Version of a trial's result fields, part of a checkpoint's key."""


def method_scenario(
    scenario: str,
    n: int,
    seed: int,
    method: str,
    duration: float | None = None,
    time_limit: float | None = None,
) -> Scenario:
    """The scenario of one trial: ``scenario`` with n robots and ``seed`` (its map, start and every random
    stream), for ``method`` (``rigid`` sets ``trajectory.rigid``); ``time_limit`` (s), if given, is every
    plan attempt's budget (``trajectory.time_limit``) whatever the method."""
    if method not in METHODS:
        raise ScenarioError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    base = trial_base(scenario)
    if not isinstance(base.trajectory, PlanSection):
        raise ScenarioError(
            f'{scenario}: compare planning needs a scenario with [trajectory] kind = "plan" (a goal '
            f"abstract state), got kind = {base.trajectory.kind!r}"
        )
    changes: dict[str, Any] = {
        "robots": n,
        "seed": seed,
        "duration": duration,
        "trajectory.rigid": method == "rigid",
        "trajectory.time_limit": time_limit,
    }
    return base.override(changes, f"{scenario} planning trial ({method})")


def _failed(reason: str, wall: float, status: str) -> dict[str, Any]:
    """The row of a trial that never ran (no plan, no map): nothing moved, nothing touched."""
    return {
        "success": False,
        "reached": False,
        "time_to_goal": None,
        "collisions": 0,
        "obstacle_contacts": 0,
        "min_obstacle_clearance": None,
        "min_separation": None,
        "path_length": 0.0,
        "team_path_length": 0.0,
        "plans": None,
        "replans": None,
        "plan_time_median": None,
        "plan_time_max": None,
        "status": status,
        "reason": reason,
        "sim_time": 0.0,
        "wall_time": wall,
    }


def abstract_trial(sc: Scenario, progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """One run of a ``kind = "plan"`` scenario (the abstraction, or the rigid baseline with
    ``trajectory.rigid``), stopped early once the goal is held for ``metrics.settle`` s, measured: goal and
    time to it, contacts, the robots' and the mean's path lengths, the planner's times and replans."""
    assert isinstance(sc.trajectory, PlanSection)
    wall0 = time.perf_counter()
    try:
        sim = Simulation(sc, record_every=max(1, sc.steps))
    except PlanningError as err:  # no plan before the run: the team never moves
        return _failed(str(err), time.perf_counter() - wall0, "no plan")
    except ScenarioError as err:  # this seed's map cannot be made (e.g. random discs that do not fit)
        return _failed(str(err), time.perf_counter() - wall0, "no map")
    goal = goal_state(sc)
    assert goal is not None
    tol, rigid = sc.trajectory.tolerance, bool(sc.trajectory.rigid)
    q_prev = sim.world.q.copy()
    travelled = np.zeros(sim.world.n)
    mean_path = 0.0
    since: float | None = None
    t = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ShapeRaisedWarning)
        for _ in range(sc.steps):
            rec = sim.step()
            assert rec is not None
            sim.recorder.add(rec)
            q = sim.world.q
            step = np.hypot(*(q - q_prev).T)
            travelled += np.where(np.isfinite(step), step, 0.0)
            mean_path += float(np.hypot(*(np.nanmean(q, axis=0) - np.nanmean(q_prev, axis=0))))
            q_prev = q.copy()
            t = rec.t
            ok, _ = goal_reached(np.array([t]), rec.a[None, :], goal, tol, rigid)
            since = (since if since is not None else t) if ok else None
            if progress is not None:
                progress(1)
            if since is not None and t - since >= sc.metrics.settle:
                break
            if sim.agent.trajectory.report.status == "stopped":  # type: ignore[attr-defined]
                break
    s = sim.result(time.perf_counter() - wall0).summary
    plan = s["planning"] or {}
    reached = since is not None
    contacts = int(s.get("obstacle_contacts") or 0)
    return {
        "success": reached and s["collisions"] == 0 and contacts == 0,
        "reached": reached,
        "time_to_goal": since,
        "collisions": int(s["collisions"]),
        "obstacle_contacts": contacts,
        "min_obstacle_clearance": s.get("min_obstacle_clearance"),
        "min_separation": s["min_separation"],
        "path_length": float(travelled.mean()),
        "team_path_length": mean_path,
        "plans": plan.get("plans"),
        "replans": plan.get("replans"),
        "plan_time_median": plan.get("plan_time_median"),
        "plan_time_max": plan.get("plan_time_max"),
        "status": "reached" if reached else str(plan.get("status", "")),
        "reason": str(plan.get("reason", "")) if not reached else "",
        "sim_time": t,
        "wall_time": time.perf_counter() - wall0,
    }


def planning_trial(
    scenario: str,
    n: int,
    seed: int,
    method: str,
    duration: float | None = None,
    time_limit: float | None = None,
) -> dict[str, Any]:
    """One seeded trial of ``method`` on ``scenario`` with n robots (its result row)."""
    wall0 = time.perf_counter()
    head = {"scenario": scenario, "N": n, "seed": seed, "method": method}
    try:
        sc = method_scenario(scenario, n, seed, method, duration, time_limit)
    except ScenarioError as err:  # e.g. this seed's random map does not fit the region
        return head | _failed(str(err), time.perf_counter() - wall0, "no map")
    if method == "per-robot":
        from skyherd.sim.navigation import run_navigation

        r = run_navigation(sc).as_dict()
        row = {key: r.get(key) for key in _failed("", 0.0, "")}  # the same fields as every row
        row["status"] = "reached" if r["reached"] else "not reached"
        row["sim_time"] = r["steps"] * sc.dt
        return head | row
    return head | abstract_trial(sc)


def _trial_key(args: tuple[Any, ...]) -> str:
    """A trial's identity in a checkpoint: its arguments, a hash of its resolved scenario, the package's
    version and ``RESULT_FIELDS`` (never reused for a changed scenario file or another version)."""
    try:
        resolved = method_scenario(*args).model_dump_json()
    except ScenarioError as err:
        resolved = str(err)
    return checkpoint_key(args, resolved, package_version(), RESULT_FIELDS)


def run_planning_campaign(
    scenarios: tuple[str, ...],
    sizes: tuple[int, ...],
    trials: int,
    methods: tuple[str, ...] = METHODS,
    duration: float | None = None,
    progress: Callable[[int], None] | None = None,
    jobs: int = 1,
    checkpoint: Path | None = None,
    scheduler: str | None = None,
    first_seed: int = 0,
    time_limit: float | None = None,
) -> list[dict[str, Any]]:
    """Every (seed, scenario, N, method) trial, seed by seed (an interrupted campaign holds the same seeds
    for every scenario, size and method), on Dask; results in that order."""
    plan = [
        (scenario, n, seed, method, duration, time_limit)
        for seed in range(first_seed, first_seed + trials)
        for scenario in scenarios
        for n in sizes
        for method in methods
    ]
    keys = [_trial_key(args) for args in plan]
    return run_trials(
        planning_trial,
        plan,
        keys,
        prefix="planning",
        progress=progress,
        jobs=jobs,
        checkpoint=checkpoint,
        scheduler=scheduler,
    )


def plan_timing_trial(
    scenario: str, n: int, seed: int, method: str, time_limit: float | None = None
) -> dict[str, Any]:
    """The plan before the run of one trial, made alone (``build_plan``: the planner and its independent
    check, every attempt): its wall and CPU time (s, all attempts together), the attempts, and whether a
    plan was found. Only ``abstraction`` and ``rigid`` plan."""
    from skyherd.sim.compose import build_plan

    if method == "per-robot":
        raise ScenarioError("per-robot navigation makes no plan: time the abstraction or rigid")
    head: dict[str, Any] = {"scenario": scenario, "N": n, "seed": seed, "method": method}
    try:
        sc = method_scenario(scenario, n, seed, method, None, time_limit)
    except ScenarioError as err:
        return head | {"status": "no map", "reason": str(err), "wall": None, "cpu": None, "attempts": None}
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        report = build_plan(sc).report
    except PlanningError as err:
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        return head | {"status": "no plan", "reason": str(err), "wall": wall, "cpu": cpu, "attempts": None}
    return head | {
        "status": "planned",
        "reason": "",
        "wall": float(sum(report.plan_times)),
        "cpu": float(sum(report.plan_cpu_times)),
        "attempts": len(report.plan_times),
    }


def run_plan_timing(
    scenarios: tuple[str, ...],
    sizes: tuple[int, ...],
    trials: int,
    methods: tuple[str, ...] = ("abstraction",),
    progress: Callable[[int], None] | None = None,
    first_seed: int = 0,
    time_limit: float | None = None,
) -> list[dict[str, Any]]:
    """``plan_timing_trial`` of every (scenario, N, seed, method), one after the other in this process (a
    plan's time is its own, not shared with other trials)."""
    out = []
    for scenario in scenarios:
        for n in sizes:
            for method in methods:
                for seed in range(first_seed, first_seed + trials):
                    out.append(plan_timing_trial(scenario, n, seed, method, time_limit))
                    if progress is not None:
                        progress(1)
    return out


def aggregate_plan_timing(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, N, method) of ``run_plan_timing``: seeds planned, wall and CPU time per plan
    (median, max; every attempt of a seed together), the most attempts, and the slowest seed."""
    rows = []
    for (scenario, n, method), rs in _by_case(trials).items():
        timed = [r for r in rs if r["wall"] is not None]
        slowest = max(timed, key=lambda r: r["wall"]) if timed else None
        rows.append(
            {
                "scenario": scenario,
                "N": n,
                "method": method,
                "seeds": len(rs),
                "planned": sum(r["status"] == "planned" for r in rs),
                "no_plan": sum(r["status"] == "no plan" for r in rs),
                "no_map": sum(r["status"] == "no map" for r in rs),
                "wall_median": _stat([r["wall"] for r in timed], np.median),
                "wall_max": _stat([r["wall"] for r in timed], np.max),
                "cpu_median": _stat([r["cpu"] for r in timed], np.median),
                "cpu_max": _stat([r["cpu"] for r in timed], np.max),
                "attempts_max": max((r["attempts"] for r in rs if r["attempts"]), default=None),
                "slowest_seed": None if slowest is None else slowest["seed"],
            }
        )
    return rows


def _by_case(trials: list[dict[str, Any]]) -> dict[tuple[str, int, str], list[dict[str, Any]]]:
    """The trials grouped by (scenario, N, method), in order of first appearance."""
    groups: dict[tuple[str, int, str], list[dict[str, Any]]] = {}
    for r in trials:
        groups.setdefault((r["scenario"], r["N"], r["method"]), []).append(r)
    return groups


def _stat(values: list[float], how: Callable[[Any], Any]) -> float | None:
    return float(how(values)) if values else None


def failure_kind(reason: str) -> str:
    """A failure's reason with its numbers replaced by #, so that the same failure on different seeds (other
    goals, times, counts) is counted as one kind (at most 120 characters)."""
    return re.sub(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", reason)[:120]


def aggregate_planning(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, N, method): successes and rate (over the trials whose map could be made),
    trials with any contact, total contacts, time to goal (median, max), path lengths (mean), plan times
    (median of the trials' medians, max) and replans, and the most common kinds of failure
    (``failure_kind``)."""
    rows = []
    for (scenario, n, method), rs in _by_case(trials).items():
        valid = [r for r in rs if r["status"] != "no map"]
        reached = [r for r in valid if r["reached"]]
        reasons: dict[str, int] = {}
        for r in valid:
            if not r["success"]:
                why = r["reason"] or (
                    "collisions or obstacle contacts" if r["reached"] else "goal not reached in time"
                )
                kind = failure_kind(why)
                reasons[kind] = reasons.get(kind, 0) + 1
        medians = [r["plan_time_median"] for r in valid if r["plan_time_median"] is not None]
        maxima = [r["plan_time_max"] for r in valid if r["plan_time_max"] is not None]
        rows.append(
            {
                "scenario": scenario,
                "N": n,
                "method": method,
                "trials": len(valid),
                "no_map": len(rs) - len(valid),
                "successes": sum(bool(r["success"]) for r in valid),
                "success_rate": (sum(bool(r["success"]) for r in valid) / len(valid)) if valid else None,
                "reached": len(reached),
                "trials_with_contacts": sum(
                    (r["collisions"] or 0) + (r["obstacle_contacts"] or 0) > 0 for r in valid
                ),
                "collisions": sum(r["collisions"] or 0 for r in valid),
                "obstacle_contacts": sum(r["obstacle_contacts"] or 0 for r in valid),
                "time_to_goal_median": _stat([r["time_to_goal"] for r in reached], np.median),
                "time_to_goal_max": _stat([r["time_to_goal"] for r in reached], np.max),
                "path_length_mean": _stat([r["path_length"] for r in reached], np.mean),
                "team_path_length_mean": _stat([r["team_path_length"] for r in reached], np.mean),
                "plan_time_median": _stat(medians, np.median),
                "plan_time_max": _stat(maxima, np.max),
                "replans": sum(r["replans"] or 0 for r in valid),
                "wall_time_mean": _stat([r["wall_time"] for r in rs], np.mean),
                "failures": dict(sorted(reasons.items(), key=lambda kv: -kv[1])[:3]),
            }
        )
    return rows
