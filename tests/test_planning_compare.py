"""``skyherd compare planning``: the planner in the abstract space against the rigid formation (and per-robot
navigation) on the same seeded maps and starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from skyherd.cli import cli, compare  # noqa: F401  (importing it registers the command)
from skyherd.errors import ScenarioError
from skyherd.sim.planning_compare import (
    aggregate_planning,
    failure_kind,
    method_scenario,
    planning_trial,
    run_planning_campaign,
)

GAP = """
name = "gap"
robots = 9
duration = 150.0
dt = 0.1
seed = 0

[start]
kind = "grid"
spacing = 1.0
jitter = 0.05
center = [0.0, 0.0]

[trajectory]
kind = "plan"
goal = [9.0, 0.0, 0.0, 0.6, 0.6]
tolerance = [0.1, 0.1]
time_limit = 1.0
margin = 0.1
speed = 0.8

[[obstacles]]
kind = "box"
min = [-8.0, -8.0]
max = [16.0, 8.0]

[[obstacles]]
kind = "wall"
start = [4.0, -8.0]
end = [4.0, 8.0]
thickness = 0.3
gaps = [[8.0, WIDTH]]

[metrics]
settle = 5.0
"""


def _gap(tmp_path: Path, width: float) -> str:
    path = tmp_path / f"gap{width:g}.toml"
    path.write_text(GAP.replace("WIDTH", repr(width)))
    return str(path)


def test_the_team_passes_a_gap_the_rigid_formation_cannot_and_the_campaign_resumes(tmp_path: Path) -> None:
    """A 3 x 3 grid 2 m across (2.6 m with its robots' discs and margins) and a 2 m gap: the abstraction
    shears the team through; the rigid formation has no plan. A second run reads the checkpoint."""
    gap = _gap(tmp_path, 2.0)
    ckpt = tmp_path / "trials.jsonl"
    done: list[int] = []
    first = run_planning_campaign(
        (gap,), (9,), 1, ("abstraction", "rigid"), checkpoint=ckpt, progress=done.append
    )
    assert sum(done) == 2
    ours, rigid = first
    assert ours["method"] == "abstraction" and ours["success"] and ours["reached"]
    assert ours["collisions"] == 0 and ours["obstacle_contacts"] == 0
    assert ours["min_obstacle_clearance"] > 0
    # the mean went from about (0, 0) to (9, 0) around nothing but through the gap: at least 9 m
    assert 9.0 - 0.2 <= ours["team_path_length"] <= 12.0
    assert ours["path_length"] >= 8.0 and ours["time_to_goal"] < ours["sim_time"]
    assert ours["plans"] >= 1 and ours["plan_time_max"] >= ours["plan_time_median"] > 0
    assert rigid["method"] == "rigid" and not rigid["success"] and rigid["status"] == "no plan"
    assert rigid["path_length"] == 0.0 and "no valid plan" in rigid["reason"]
    assert len(ckpt.read_text().splitlines()) == 2
    again: list[int] = []
    second = run_planning_campaign(
        (gap,), (9,), 1, ("abstraction", "rigid"), checkpoint=ckpt, progress=again.append
    )
    assert second == first and again == [2]  # read back, nothing run again
    rows = {r["method"]: r for r in aggregate_planning(first)}
    assert rows["abstraction"]["success_rate"] == 1.0 and rows["rigid"]["success_rate"] == 0.0
    assert rows["rigid"]["failures"] == {failure_kind(rigid["reason"]): 1}
    assert failure_kind("stalled at t = 187.0 s: 12 robots, 1e-3") == "stalled at t = # s: # robots, #"


def test_a_rigid_formation_passes_a_gap_wide_enough_for_it(tmp_path: Path) -> None:
    """The rigid baseline is the same planner, not a formation made to fail: through a 4.5 m gap it plans and
    reaches the goal (its mean; its shape stays the start's)."""
    r = planning_trial(_gap(tmp_path, 4.5), 9, 0, "rigid")
    assert r["reached"] and r["success"], r["reason"]
    assert r["collisions"] == 0 and r["obstacle_contacts"] == 0


def _row(method: str, **kw: object) -> dict[str, object]:
    base: dict[str, object] = {
        "scenario": "m",
        "N": 9,
        "seed": 0,
        "method": method,
        "success": True,
        "reached": True,
        "time_to_goal": 10.0,
        "collisions": 0,
        "obstacle_contacts": 0,
        "path_length": 5.0,
        "team_path_length": 4.0,
        "plan_time_median": 0.5,
        "plan_time_max": 0.7,
        "replans": 0,
        "status": "reached",
        "reason": "",
        "wall_time": 1.0,
    }
    return base | kw


def test_aggregate_counts_successes_contacts_and_leaves_out_maps_that_could_not_be_made() -> None:
    trials = [
        _row("abstraction", seed=0),
        _row("abstraction", seed=1, time_to_goal=30.0, plan_time_max=1.9, replans=2),
        _row("abstraction", seed=2, success=False, collisions=3),  # reached, but with contacts
        _row("abstraction", seed=3, success=False, reached=False, status="no map", reason="discs"),
        _row("per-robot", success=False, reached=False, obstacle_contacts=7, status="not reached"),
    ]
    rows = {r["method"]: r for r in aggregate_planning(trials)}
    a = rows["abstraction"]
    assert (a["trials"], a["no_map"], a["successes"], a["reached"]) == (3, 1, 2, 3)
    assert a["success_rate"] == pytest.approx(2 / 3)
    assert a["trials_with_contacts"] == 1 and a["collisions"] == 3 and a["replans"] == 2
    assert a["time_to_goal_median"] == 10.0 and a["time_to_goal_max"] == 30.0
    assert a["plan_time_max"] == 1.9 and a["failures"] == {"collisions or obstacle contacts": 1}
    p = rows["per-robot"]
    assert p["success_rate"] == 0.0 and p["obstacle_contacts"] == 7 and p["time_to_goal_median"] is None
    assert p["failures"] == {"goal not reached in time": 1}


def test_only_planning_scenarios_and_known_methods_are_compared(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match='kind = "plan"'):
        method_scenario("sinusoid", 25, 0, "abstraction")
    with pytest.raises(ScenarioError, match="method must be one of abstraction, rigid, per-robot"):
        method_scenario(_gap(tmp_path, 2.0), 9, 0, "teleport")
    sc = method_scenario(_gap(tmp_path, 2.0), 12, 3, "rigid", 50.0, 1.5)
    tr = sc.trajectory
    assert (sc.robots, sc.seed, sc.duration, tr.rigid, tr.time_limit) == (12, 3, 50.0, True, 1.5)  # type: ignore[union-attr]
    assert method_scenario(_gap(tmp_path, 2.0), 12, 3, "abstraction").trajectory.time_limit == 1.0  # type: ignore[union-attr]
    runner = CliRunner()
    out = runner.invoke(cli, ["compare", "planning", "--scenarios", "sinusoid", "--trials", "1"])
    assert out.exit_code == 2 and 'kind = "plan"' in out.output
    out = runner.invoke(cli, ["compare", "planning", "--methods", "abstraction,teleport"])
    assert out.exit_code == 2 and "unknown method(s) teleport" in out.output
    out = runner.invoke(cli, ["compare", "planning", "--scheduler", "localhost:8786"])
    assert out.exit_code == 2 and "expected tcp://HOST:PORT, got 'localhost:8786'" in out.output


def test_the_command_prints_the_table_and_writes_the_json(tmp_path: Path) -> None:
    out_json = tmp_path / "cmp.json"
    res = CliRunner().invoke(
        cli,
        [
            "compare",
            "planning",
            "--scenarios",
            _gap(tmp_path, 2.0),
            "--robots",
            "9",
            "--trials",
            "1",
            "--methods",
            "abstraction",
            "--json",
            str(out_json),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "1/1 (100%)" in res.output
    data = json.loads(out_json.read_text())
    assert data["rows"][0]["successes"] == 1 and data["trials"][0]["seed"] == 0
    png = out_json.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_figure_draws_one_panel_per_scenario_and_size_and_a_bar_per_method() -> None:
    from skyherd.viz.compare_figures import figure_planning_compare

    trials = [
        _row("abstraction", scenario="corridor"),
        _row("rigid", scenario="corridor", success=False, reached=False),
        _row("abstraction", scenario="forest", N=100, success=False, collisions=2),
        _row("abstraction", scenario="forest", N=100, seed=1),
    ]
    fig = figure_planning_compare(aggregate_planning(trials))
    axes = fig.axes
    assert len(axes) == 4  # 2 sizes x 2 scenarios
    heights = {ax.get_title(): sorted(p.get_height() for p in ax.patches) for ax in axes}
    assert heights["corridor, 9 robots"] == [0.0, 100.0]
    assert heights["forest, 100 robots"] == [50.0]
    assert heights["corridor, 100 robots"] == [] and heights["forest, 9 robots"] == []
    texts = " ".join(t.get_text() for ax in axes for t in ax.texts)
    assert "1 with contacts" in texts and "not run" in texts


def test_the_per_robot_baseline_runs_on_the_same_map_and_start_and_reports_the_same_fields(
    tmp_path: Path,
) -> None:
    gap = _gap(tmp_path, 2.0)
    theirs = planning_trial(gap, 9, 0, "per-robot")
    ours = planning_trial(gap, 9, 0, "abstraction")
    assert theirs.keys() == ours.keys()
    assert theirs["method"] == "per-robot" and theirs["plans"] is None  # no aerial robot, no plan
    assert theirs["reached"] and theirs["status"] == "reached"
    assert theirs["collisions"] == 0 and theirs["obstacle_contacts"] == 0
    # the same start and goal: the team's mean travels at least the straight 9 m, both ways
    assert theirs["team_path_length"] >= 8.8 and ours["team_path_length"] >= 8.8


def test_plan_only_times_each_plan_alone_and_reads_the_same_plan(tmp_path: Path) -> None:
    """``--plan-only``: no runs, one row per (scenario, N, method) with the plan's wall and CPU time; the
    abstraction plans the 2 m gap, the rigid formation does not (every attempt used, its time reported);
    per-robot navigation is refused, as it makes no plan."""
    from skyherd.sim.compose import build_plan

    out_json = tmp_path / "plans.json"
    gap = _gap(tmp_path, 2.0)
    args = ["compare", "planning", "--plan-only", "--scenarios", gap, "--robots", "9", "--trials", "2"]
    res = CliRunner().invoke(cli, [*args, "--methods", "abstraction,rigid", "--json", str(out_json)])
    assert res.exit_code == 0, res.output
    data = json.loads(out_json.read_text())
    trials = {(t["method"], t["seed"]): t for t in data["trials"]}
    assert set(trials) == {(m, s) for m in ("abstraction", "rigid") for s in (0, 1)}
    for seed in (0, 1):
        ours, rigid = trials["abstraction", seed], trials["rigid", seed]
        assert ours["status"] == "planned" and ours["attempts"] >= 1 and 0 < ours["cpu"]
        assert rigid["status"] == "no plan" and "no valid plan" in rigid["reason"]
        assert rigid["wall"] >= 4 * 1.0  # four attempts of the scenario's 1 s budget
    rows = {r["method"]: r for r in data["rows"]}
    assert rows["abstraction"]["planned"] == 2 and rows["rigid"]["planned"] == 0
    assert rows["abstraction"]["wall_max"] >= rows["abstraction"]["wall_median"] > 0
    assert rows["rigid"]["attempts_max"] is None
    # the plan it timed is the plan a run flies (the same seed, the same plan)
    report = build_plan(method_scenario(gap, 9, 1, "abstraction")).report
    assert len(report.plan_times) == trials["abstraction", 1]["attempts"]
    res = CliRunner().invoke(cli, [*args, "--methods", "per-robot"])
    assert res.exit_code == 2 and "makes no plan" in res.output
