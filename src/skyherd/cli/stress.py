"""``skyherd stress``: collision avoidance under stress, against no avoidance and plain repulsion, and the
separation rule with the aerial robot's compensation."""

from __future__ import annotations

import math
from pathlib import Path

import click
from rich.measure import Measurement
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
from skyherd.sim.budget import check_budget
from skyherd.sim.compose import build_agent
from skyherd.sim.scenario import load_scenario
from skyherd.sim.stress import MODES, aggregate, mse_ratio, ratio_reason, run_stress, trial_scenario


@cli.command()
@click.option(
    "--trials",
    type=click.IntRange(min=1),
    default=100,
    show_default=True,
    help="Seeded trials per scenario and team size.",
)
@click.option(
    "--robots", "robots", default="25,100,1000", show_default=True, help="Team sizes, comma-separated."
)
@click.option(
    "--scenarios",
    "scenarios",
    default="crowd,sinusoid",
    show_default=True,
    help="Scenarios, comma-separated (built-in names or TOML files).",
)
@click.option(
    "--modes",
    "modes",
    default=",".join(MODES),
    show_default=True,
    help="triads (avoidance), none (--no-avoidance), repulsion (baseline not in the null space), "
    "separation+comp (the separation rule with the aerial robot's compensation; skyherd jam).",
)
@click.option(
    "--duration",
    type=FiniteFloat(min=0, min_open=True),
    default=None,
    help="Seconds per run (overrides the scenarios).",
)
@click.option(
    "--min-shape",
    type=FiniteFloat(min=0, max=1e6),
    default=2.0,
    show_default=True,
    help="Scale a sinusoid's shape up to this many times the admissible minimum of the team's N "
    "(0: keep it as written, and the packing bound raises it to the minimum).",
)
@click.option("--json", "json_path", type=WritablePath(), default=None)
@click.option(
    "--backend",
    type=click.Choice(["kinematic", "mujoco"]),
    default=None,
    help="World of the runs (overrides the scenarios): ideal kinematics, or SCARAB rigid bodies in "
    "MuJoCo, which also counts the bodies' contacts.",
)
@campaign_options
def stress(
    trials: int,
    robots: str,
    scenarios: str,
    modes: str,
    duration: float | None,
    json_path: Path | None,
    backend: str | None = None,
    min_shape: float = 2.0,
    jobs: int = 1,
    checkpoint: Path | None = None,
    scheduler: str | None = None,
    first_seed: int = 0,
) -> None:
    """Seeded trials with avoidance, without it, with plain repulsion and with the separation rule and the
    aerial robot's compensation: collisions, the smallest separation (units of 2 epsilon), the
    abstract-state MSE, max |d phi u_hat|, how often avoidance acted, the final over the commanded shape
    and what avoidance left in the team's motion (the measures of skyherd jam)."""
    sizes = team_sizes(robots)
    names = tuple(s for s in scenarios.split(",") if s)
    if not names:
        raise click.BadParameter("no scenario given", param_hint="--scenarios")
    mode_list = tuple(m for m in modes.split(",") if m)
    bad = [m for m in mode_list if m not in MODES]
    if bad or not mode_list:
        raise click.BadParameter(f"unknown mode(s) {', '.join(bad)}; choose from {', '.join(MODES)}")
    for name in names:  # every scenario valid, and every trial within the machine's budget, before any runs
        load_scenario(name)
        for n in sizes:
            sc, _ = trial_scenario(name, n, first_seed, mode_list[0], duration, backend, min_shape or None)
            check_budget(sc, record_every=max(1, sc.steps), animation=False, what=f"{name} with {n} robots")
        for mode in mode_list:  # every mode's aerial robot can be built (compensation refuses the camera)
            build_agent(
                trial_scenario(name, sizes[0], first_seed, mode, duration, backend, min_shape or None)[0]
            )
    if checkpoint is None and json_path is not None:
        checkpoint = json_path.with_suffix(".trials.jsonl")
    if checkpoint is not None:
        console.print(f"finished trials are kept in {checkpoint} (rerun the same command to resume)")
    total = len(names) * len(sizes) * trials * len(mode_list)
    where = scheduler or (f"{jobs} local worker processes" if jobs > 1 else "one worker in this process")
    console.print(f"{total} trials on Dask ({where})")
    with progress_bar("stress", total) as advance:
        results = run_stress(
            names,
            sizes,
            trials,
            mode_list,
            duration,
            advance,
            backend=backend,
            min_shape=min_shape or None,
            jobs=jobs,
            checkpoint=checkpoint,
            scheduler=scheduler,
            first_seed=first_seed,
        )
    rows = aggregate(results)
    table = Table(title=f"stress: {trials} trial(s) per row, seeds {first_seed}..{first_seed + trials - 1}")
    for col in (
        "scenario",
        "N",
        "shape x",
        "mode",
        "collisions",
        "trials w/ coll.",
        "min sep / 2eps",
        "xy MSE",
        "theta MSE",
        "shape MSE",
        "max |dphi u^|",
        "left / |u^|",
        "final / cmd s",
        "acted",
        "shape raised",
        "wall",
    ):
        table.add_column(col, justify="right")
    for r in rows:
        coll = f"[green]{r['collisions']}[/]" if r["collisions"] == 0 else f"[red]{r['collisions']}[/]"
        table.add_row(
            r["scenario"],
            str(r["N"]),
            f"{r['shape_scale']:.2f}",
            r["mode"],
            coll,
            str(r["trials_with_collisions"]),
            f"{r['min_separation_2eps']:.3f}",
            fmt(r["mse"]["xy"]),
            fmt(r["mse"]["theta"]),
            fmt(r["mse"]["shape"]),
            f"{r['null_residual_max']:.1e}",
            f"{r['max_residual_over_u_hat']:.1e}",
            _ratio(r["shape_ratio_max"]),
            f"{100 * r['acted_fraction']:.2f}%",
            str(r["shape_raised_steps"]),
            f"{r['wall_time']:.0f} s",
        )
    _print_whole(table)
    if any(r.get("contacts") is not None for r in rows):
        console.print(
            "robot-robot contacts in the physics ((control period, pair) touching): "
            + ", ".join(
                f"{r['scenario']}/{r['N']}/{r['mode']} {r['contacts']}"
                for r in rows
                if r.get("contacts") is not None
            )
        )
    if any(not math.isfinite(r["mse"][k]) for r in rows for k in r["mse"]):
        console.print(
            "MSE '-': no steady-state window, the runs end before metrics.settle is over "
            "(a longer --duration gives one)"
        )
    ratios = {}
    reasons = {}
    for name in names:
        for n in sizes:
            ratio = mse_ratio(rows, name, n)
            if ratio is None:
                continue
            ratios[f"{name}/{n}"] = ratio
            reason = ratio_reason(rows, name, n)
            if reason is not None:
                reasons[f"{name}/{n}"] = reason
                console.print(f"{name}, N = {n}: MSE with avoidance / without: not computed ({reason})")
                continue
            within = all(v is not None and v <= 1.10 for v in ratio.values())
            console.print(
                f"{name}, N = {n}: MSE with avoidance / without: xy {fmt(ratio['xy'], 3)}, "
                f"theta {fmt(ratio['theta'], 3)}, shape {fmt(ratio['shape'], 3)} "
                + ("[green](within 10%)[/]" if within else "[yellow](not within 10%)[/]")
            )
    console.print(
        "collisions: robot-steps with a neighbour closer than 2 epsilon; |dphi u^|: "
        "|(mu_dot, Sigma_dot)| of u_hat alone; left / |u^|: the largest norm of what u_hat leaves in the "
        "(mu, Sigma) rates of the team's motion after the aerial robot's compensation (all of it without), "
        "over |u_hat| (the triads': about 1e-17); final / cmd s: sqrt(s1 s2) over the commanded at the end "
        "of the commanded shape's last hold (the crowd: 200 s; else the run's end), the worst trial "
        "([green]<= 1.1[/]); shape x: the sinusoid's shape scale (--min-shape); "
        "shape raised: steps in which the commanded shape was "
        "below the packing bound and was raised"
    )
    if json_path:
        doc = {"trials": trials, "rows": rows, "mse_ratio": ratios, "runs": results}
        if reasons:
            doc["mse_ratio_reason"] = reasons
        write_json(json_path, doc)
        console.print(f"wrote {json_path}")


def _ratio(value: float) -> str:
    """A final / commanded shape, green within 10% of the command."""
    if not math.isfinite(value):
        return "-"
    return f"[green]{value:.4f}[/]" if value <= 1.1 else f"[yellow]{value:.4f}[/]"


def _print_whole(table: Table) -> None:
    """Print ``table``; into a file or a pipe as wide as its columns need (140 would cut the numbers), on a
    terminal at the terminal's width."""
    width = console.width
    if not console.is_terminal:
        console.width = max(
            width, Measurement.get(console, console.options.update_width(1000), table).maximum
        )
    try:
        console.print(table)
    finally:
        console.width = width
