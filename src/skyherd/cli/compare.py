"""``skyherd compare``: design choices side by side on the same seeded runs."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from skyherd.cli import cli
from skyherd.cli.common import (
    FiniteFloat,
    WritablePath,
    campaign_options,
    console,
    fmt,
    progress_bar,
    team_sizes,
)
from skyherd.sim.artifacts import write_json
from skyherd.sim.compare import FORMS, compare_forms
from skyherd.sim.planning_compare import METHODS, SCENARIOS


@cli.group()
def compare() -> None:
    """Compare design choices on the same seeded runs."""


@compare.command("forms")
@click.option(
    "--trials",
    type=click.IntRange(min=1),
    default=12,
    show_default=True,
    help="Random way-points, each from a seeded grid start.",
)
@click.option(
    "--json", "json_path", type=WritablePath(), default=None, help="Also write the results as JSON."
)
def forms(trials: int, json_path: Path | None) -> None:
    """The abstract controller's two forms: Eq. 20 in a-coordinates against its covariance form."""
    with progress_bar("forms", (trials + 1) * len(FORMS)) as advance:
        res = compare_forms(trials, progress=advance)
    table = Table(
        title=f"controller forms: {trials} random way-points from a grid (s1 = s2 at the start), "
        "and the sinusoid; whole-run MSE"
    )
    for col in (
        "form",
        "time to 1% (mean / max, s)",
        "way-points xy",
        "way-points theta",
        "way-points shape",
        "sinusoid xy",
        "sinusoid theta",
        "sinusoid shape",
    ):
        table.add_column(col)
    for form, r in res.items():
        w, s = r["waypoint_mse_whole_run"], r["sinusoid_mse_whole_run"]
        table.add_row(
            form,
            f"{r['convergence_time_mean']:.2f} / {r['convergence_time_max']:.2f}",
            *(fmt(w[k]) for k in ("xy", "theta", "shape")),
            *(fmt(s[k]) for k in ("xy", "theta", "shape")),
        )
    console.print(table)
    if json_path:
        write_json(json_path, res)


@compare.command("planning")
@click.option(
    "--scenarios",
    default=",".join(SCENARIOS),
    show_default=True,
    help='Planning scenarios ([trajectory] kind = "plan"), comma-separated: built-in names or TOML files.',
)
@click.option("--robots", default="25,100", show_default=True, help="Team sizes, comma-separated.")
@click.option(
    "--trials",
    type=click.IntRange(min=1),
    default=100,
    show_default=True,
    help="Seeds per scenario and team size (each seed its own map, start and random streams).",
)
@click.option(
    "--methods",
    default=",".join(METHODS),
    show_default=True,
    help="abstraction (the planner in the abstract space), rigid (the same planner, shape fixed: a rigid "
    "virtual structure), per-robot (each robot to its own goal slot with local avoidance).",
)
@click.option(
    "--duration",
    type=FiniteFloat(min=0, min_open=True),
    default=None,
    help="Longest run, s (overrides the scenarios; a run stops once the goal is held metrics.settle s).",
)
@click.option(
    "--time-limit",
    type=FiniteFloat(min=0, min_open=True),
    default=None,
    help="Each plan attempt's budget, s, for every method (overrides trajectory.time_limit).",
)
@click.option(
    "--plan-only",
    is_flag=True,
    help="Only time each trial's plan before the run (the planner and its independent check, every "
    "attempt), one plan at a time in this process; no runs (abstraction and rigid; --jobs, --scheduler "
    "and --checkpoint are not used).",
)
@campaign_options
@click.option("--json", "json_path", type=WritablePath(), default=None, help="Write trials and rows as JSON.")
@click.option(
    "--figure",
    "figure_path",
    type=WritablePath(),
    default=None,
    help="Draw the success rates, times and contacts as a PNG [default: beside --json].",
)
def planning(
    scenarios: str,
    robots: str,
    trials: int,
    methods: str,
    duration: float | None,
    time_limit: float | None,
    first_seed: int,
    jobs: int,
    scheduler: str | None,
    checkpoint: Path | None,
    json_path: Path | None,
    figure_path: Path | None = None,
    plan_only: bool = False,
) -> None:
    """Planning in the abstract space against a rigid formation and per-robot navigation, on the same seeded
    maps and starts: success, time to goal, contacts, path lengths, plan times and replans."""
    from skyherd.sim.budget import check_budget
    from skyherd.sim.planning_compare import aggregate_planning, method_scenario, run_planning_campaign

    names = tuple(s for s in scenarios.split(",") if s)
    if not names:
        raise click.BadParameter("no scenario given", param_hint="--scenarios")
    method_list = tuple(m for m in methods.split(",") if m)
    bad = [m for m in method_list if m not in METHODS]
    if bad or not method_list:
        raise click.BadParameter(
            f"unknown method(s) {', '.join(bad)}; choose from {', '.join(METHODS)}", param_hint="--methods"
        )
    sizes = team_sizes(robots)
    if plan_only:
        if "per-robot" in method_list:
            raise click.BadParameter(
                "per-robot navigation makes no plan: with --plan-only choose abstraction and/or rigid",
                param_hint="--methods",
            )
        _plan_timing(names, sizes, trials, method_list, first_seed, time_limit, json_path)
        return
    for name in names:  # every scenario a planning scenario, every size within the budget, before any runs
        for n in sizes:
            sc = method_scenario(name, n, first_seed, method_list[0], duration, time_limit)
            check_budget(sc, record_every=max(1, sc.steps), animation=False, what=f"{name} with {n} robots")
    if checkpoint is None and json_path is not None:
        checkpoint = json_path.with_suffix(".trials.jsonl")
    if checkpoint is not None:
        console.print(f"finished trials are kept in {checkpoint} (rerun the same command to resume)")
    total = len(names) * len(sizes) * trials * len(method_list)
    with progress_bar("planning trials", total) as advance:
        results = run_planning_campaign(
            names,
            sizes,
            trials,
            method_list,
            duration,
            advance,
            jobs,
            checkpoint,
            scheduler,
            first_seed,
            time_limit,
        )
    rows = aggregate_planning(results)
    table = Table(
        title=f"planning: {trials} seed(s) from {first_seed}, same maps and starts for every method"
    )
    for col in (
        "scenario",
        "N",
        "method",
        "success",
        "with contacts",
        "collisions",
        "obstacle contacts",
        "time to goal (median / max, s)",
        "path (robots / mean, m)",
        "plan time (median / max, s)",
        "replans",
    ):
        table.add_column(col)
    for r in rows:
        rate = (
            "-"
            if r["success_rate"] is None
            else f"{r['successes']}/{r['trials']} ({100 * r['success_rate']:.0f}%)"
        )
        table.add_row(
            Path(r["scenario"]).stem if r["scenario"].endswith(".toml") else r["scenario"],
            str(r["N"]),
            r["method"],
            rate + (f", {r['no_map']} no map" if r["no_map"] else ""),
            str(r["trials_with_contacts"]),
            str(r["collisions"]),
            str(r["obstacle_contacts"]),
            f"{fmt(r['time_to_goal_median'], 1)} / {fmt(r['time_to_goal_max'], 1)}",
            f"{fmt(r['path_length_mean'], 1)} / {fmt(r['team_path_length_mean'], 1)}",
            f"{fmt(r['plan_time_median'], 2)} / {fmt(r['plan_time_max'], 2)}",
            str(r["replans"]),
        )
    console.print(table)
    for r in rows:
        for why, count in r["failures"].items():
            console.print(f"  {r['scenario']} N={r['N']} {r['method']}: {count} x {why}")
    if json_path:
        write_json(json_path, {"trials": results, "rows": rows})
        console.print(f"wrote {json_path}")
    if figure_path is None and json_path is not None:
        figure_path = json_path.with_suffix(".png")
    if figure_path is not None:
        from skyherd.viz.compare_figures import plot_planning_compare

        plot_planning_compare(rows, figure_path)
        console.print(f"wrote {figure_path}")


def _plan_timing(
    names: tuple[str, ...],
    sizes: tuple[int, ...],
    trials: int,
    methods: tuple[str, ...],
    first_seed: int,
    time_limit: float | None,
    json_path: Path | None,
) -> None:
    """``compare planning --plan-only``: the time of every trial's plan before the run, in a table."""
    from skyherd.sim.planning_compare import aggregate_plan_timing, method_scenario, run_plan_timing

    for name in names:  # every scenario a planning scenario, before any plan
        method_scenario(name, sizes[0], first_seed, methods[0], None, time_limit)
    total = len(names) * len(sizes) * trials * len(methods)
    with progress_bar("plans", total) as advance:
        results = run_plan_timing(names, sizes, trials, methods, advance, first_seed, time_limit)
    rows = aggregate_plan_timing(results)
    table = Table(title=f"plan before the run: {trials} seed(s) from {first_seed}, one plan at a time")
    for col in (
        "scenario",
        "N",
        "method",
        "planned",
        "wall (median / max, s)",
        "CPU (median / max, s)",
        "attempts (max)",
        "slowest seed",
    ):
        table.add_column(col)
    for r in rows:
        table.add_row(
            Path(r["scenario"]).stem if r["scenario"].endswith(".toml") else r["scenario"],
            str(r["N"]),
            r["method"],
            f"{r['planned']}/{r['seeds']}" + (f", {r['no_map']} no map" if r["no_map"] else ""),
            f"{fmt(r['wall_median'], 3)} / {fmt(r['wall_max'], 3)}",
            f"{fmt(r['cpu_median'], 3)} / {fmt(r['cpu_max'], 3)}",
            "-" if r["attempts_max"] is None else str(r["attempts_max"]),
            str(r["slowest_seed"]),
        )
    console.print(table)
    if json_path:
        write_json(json_path, {"trials": results, "rows": rows})
        console.print(f"wrote {json_path}")
