"""``skyherd reproduce table1``: the paper's Table I beside ours."""

from __future__ import annotations

import json
from pathlib import Path

import click
from rich.table import Table

from skyherd.cli import cli
from skyherd.cli.common import console, fmt, progress_bar
from skyherd.sim.reproduce import matches_paper, run_rows, table1_rows


@cli.group()
def reproduce() -> None:
    """Reproduce the paper's tables."""


@reproduce.command("table1")
@click.option("--trials", type=click.IntRange(min=1), default=10, show_default=True,
              help="Seeded random starts per row (the paper averaged ten).")
@click.option("--robots", type=click.IntRange(min=3), default=25, show_default=True)
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the results as JSON.")
def table1(trials: int, robots: int, json_path: Path | None) -> None:
    """Table I: MSE of the abstract state, constant and time-varying a_des, with and without v_min."""
    rows = table1_rows(robots)
    with progress_bar("Table I", trials * len(rows)) as advance:
        results = run_rows(rows, trials, advance)
    table = Table(title=f"Table I: average MSE over {trials} trials, {robots} robots (paper's figure in brackets)")
    for col in ("a_des, v_min", "XY MSE (m^2)", "theta MSE (rad^2)", "s1, s2 MSE", "collisions",
                "min sep / 2eps", "matches"):
        table.add_column(col)
    for r in results:
        cells = [f"{fmt(r['mse'][k])} [{r['paper'][k]:.4f}]" for k in ("xy", "theta", "shape")]
        ok = matches_paper(r) and r["collisions"] == 0
        table.add_row(r["row"], *cells, str(r["collisions"]), f"{r['min_separation'] / (2 * r['epsilon']):.2f}",
                      "[green]yes[/]" if ok else "[red]no[/]")
    console.print(table)
    console.print("MSE over the steady-state windows: each way-point, or the trajectory, after its first "
                  f"{rows[0].scenario.metrics.settle:g} s.")
    if json_path:
        json_path.write_text(json.dumps({"table": "I", "trials": trials, "rows": results}, indent=2) + "\n")
        console.print(f"wrote {json_path}")
