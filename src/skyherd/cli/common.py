"""Pieces shared by the commands: progress bars, tables, and the options every command applies."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

if TYPE_CHECKING:
    from skyherd.sim.scenario import Scenario

console = Console(width=None if sys.stdout.isatty() else 140)
"""Tables and results go to stdout; when it is not a terminal, tables are laid out 140 columns wide."""


@contextmanager
def progress_bar(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress bar (on stderr, hidden when not a terminal) and a function that advances it."""
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=False,
    ) as bar:
        task = bar.add_task(description, total=total)

        def advance(k: int = 1) -> None:
            bar.advance(task, k)

        yield advance


def fmt(x: float | None, digits: int = 4) -> str:
    if x is None:
        return "-"
    if x != 0 and abs(x) < 10 ** (-digits):
        return f"{x:.1e}"
    return f"{x:.{digits}f}"


def team_sizes(text: str) -> tuple[int, ...]:
    """A comma-separated list of team sizes (``1e6`` accepted), each at least 3."""
    import click

    try:
        sizes = tuple(int(float(s)) for s in text.split(","))
    except ValueError:
        raise click.BadParameter(f"expected a comma-separated list of team sizes, got {text!r}") from None
    if min(sizes) < 3:
        raise click.BadParameter("every team needs at least 3 robots")
    return sizes


def mse_table(summary: Mapping[str, Any], title: str) -> Table:
    """The steady-state and whole-run MSE of a run's summary, as one table."""
    table = Table(title=title)
    for col in ("MSE", "xy (m^2)", "theta (rad^2)", "shape"):
        table.add_column(col)
    windows = ", ".join(f"[{a:g}, {b:g})" for a, b in summary["windows"])
    table.add_row(f"steady state {windows}", *(fmt(summary["mse"][k]) for k in ("xy", "theta", "shape")))
    table.add_row("whole run", *(fmt(summary["mse_whole_run"][k]) for k in ("xy", "theta", "shape")))
    return table


def with_command_line(
    scenario: Scenario,
    source: str,
    *,
    seed: int | None = None,
    robots: int | None = None,
    duration: float | None = None,
    controller: str | None = None,
    law: str | None = None,
    v_min: float | None = None,
    backend: str | None = None,
    estimator: str | None = None,
    dt: float | None = None,
) -> Scenario:
    """A scenario with the options every command shares applied (None: left as the scenario has it)."""
    changes = {"seed": seed, "robots": robots, "duration": duration, "controller.form": controller}
    changes |= {"controller.law": law, "robot.v_min": v_min, "backend": backend, "estimator": estimator}
    return scenario.override({**changes, "dt": dt}, source)
