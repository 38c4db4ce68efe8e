"""Pieces shared by the commands: progress bars, tables, and the options every command applies."""

from __future__ import annotations

import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click
from rich.console import Console, Group
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table
from rich.text import Text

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
    """A number for a table; "-" for a metric that has no value (None, NaN or infinite)."""
    if x is None or not math.isfinite(x):
        return "-"
    if x != 0 and abs(x) < 10 ** (-digits):
        return f"{x:.1e}"
    return f"{x:.{digits}f}"


def team_sizes(text: str, limit: int | None = None, why: str = "") -> tuple[int, ...]:
    """A comma-separated list of team sizes (``1e6`` accepted), each a whole number of at least 3 (and at
    most ``limit``, if given; ``why`` says where the limit comes from)."""
    sizes = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            raise click.BadParameter(f"expected a comma-separated list of team sizes, got {text!r}") from None
        if not math.isfinite(value) or value != int(value):
            raise click.BadParameter(f"team size {part.strip()!r} is not a whole number")
        sizes.append(int(value))
    if not sizes or min(sizes) < 3:
        raise click.BadParameter("every team needs at least 3 robots")
    if limit is not None and max(sizes) > limit:
        raise click.BadParameter(
            f"team size {max(sizes):g} is above the largest accepted here ({limit:.3g}{why})"
        )
    return tuple(sizes)


class FiniteFloat(click.FloatRange):
    """A float option that must be finite (click's FloatRange lets NaN through every bound) and within
    the given range."""

    name = "number"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


def _probe_directory(folder: Path) -> str | None:
    """Why files cannot be created in ``folder`` (None if they can): a file is created there and removed."""
    try:
        fd, name = tempfile.mkstemp(prefix=".skyherd-probe-", dir=folder)
    except OSError as err:
        return err.strerror or str(err)
    os.close(fd)
    os.unlink(name)
    return None


class WritablePath(click.ParamType):  # type: ignore[type-arg]
    """A path to write, checked when the option is read, before any run: a file (``directory=False``) that
    is not a folder itself, or a folder; either way the nearest existing folder on the way must take new
    entries (nothing is created here: the writer makes the missing folders)."""

    name = "path"

    def __init__(self, directory: bool = False) -> None:
        self.directory = directory

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Path:
        path = Path(value)
        if not str(value).strip():
            self.fail("is empty", param, ctx)
        if self.directory:
            if path.exists() and not path.is_dir():
                self.fail(f"{path} exists and is not a folder", param, ctx)
            folder = path.absolute()
            while not folder.exists():  # the folder is made by the run; its nearest existing parent
                folder = folder.parent  # must take new entries
            if not folder.is_dir():
                self.fail(f"cannot create the folder {path}: {folder} is not a folder", param, ctx)
        else:
            if path.is_dir():
                self.fail(f"{path} is a folder, not a file", param, ctx)
            folder = path.absolute().parent
            while not folder.exists():  # missing folders are made by the writer; the nearest existing
                folder = folder.parent  # parent must take new entries
            if not folder.is_dir():
                self.fail(f"cannot create the folder of {path}: {folder} is not a folder", param, ctx)
            if path.exists() and not os.access(path, os.W_OK):
                self.fail(f"{path} is not writable", param, ctx)
        why = _probe_directory(folder)
        if why is not None:
            self.fail(f"cannot write in {folder} ({why})", param, ctx)
        return path


def mse_table(summary: Mapping[str, Any], title: str) -> Table | Group:
    """The steady-state and whole-run MSE of a run's summary, as one table."""
    table = Table(title=title)
    for col in ("MSE", "xy (m^2)", "theta (rad^2)", "shape"):
        table.add_column(col)
    windows = ", ".join(f"[{a:g}, {b:g})" for a, b in summary["windows"])
    table.add_row(f"steady state {windows}", *(fmt(summary["mse"][k]) for k in ("xy", "theta", "shape")))
    table.add_row("whole run", *(fmt(summary["mse_whole_run"][k]) for k in ("xy", "theta", "shape")))
    reason = summary.get("mse_reason") if isinstance(summary, Mapping) else None
    if reason is None and not summary["windows"]:
        reason = "no steady-state window (the run ends before metrics.settle is over)"
    if reason:
        return Group(table, Text(f"steady state '-': {reason}", style="yellow"))
    return table


def safe_name(name: str) -> str:
    """A scenario's name as one folder name: letters, digits, '.', '-' and '_' kept, anything else
    (a '/', '..', spaces, control characters) made '_', no leading dot; "custom" if nothing is left."""
    cleaned = "".join(c if (c.isascii() and (c.isalnum() or c in "._-")) else "_" for c in name)
    cleaned = cleaned.lstrip(".")[:100]
    return cleaned if cleaned.strip("_") else "custom"


def run_folder(name: str, suffix: str = "") -> Path:
    """The default folder of a run: runs/<safe name><suffix>, always inside runs/."""
    return Path("runs") / (safe_name(name) + suffix)


def start_warning(scenario: Scenario) -> int:
    """Warn (one line) when robots start in contact: a nearest neighbour closer than 2 epsilon. Returns
    how many; the summary counts their collisions apart (``start_contacts``, ``collisions_from_start``)."""
    import numpy as np

    from skyherd.sim.compose import initial_poses
    from skyherd.sim.metrics import nearest_neighbour_distances

    poses = initial_poses(scenario)
    r = scenario.robot
    q = poses[:, :2] + r.offset * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    close = int(np.count_nonzero(nearest_neighbour_distances(q) < 2 * r.epsilon))
    if close:
        console.print(
            f"[yellow]warning: {close} of {scenario.robots} robots start in contact (a neighbour closer "
            f"than 2 epsilon = {2 * r.epsilon:.2f} m); their collisions until the team is first clear "
            "are counted apart (collisions_from_start), the rest as collisions_caused[/]"
        )
    return close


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


SCHEDULER_SCHEMES = ("tcp://", "tls://", "inproc://", "ws://")


def _scheduler_address(_ctx: click.Context, _param: click.Parameter, value: str | None) -> str | None:
    if value is not None and not value.startswith(SCHEDULER_SCHEMES):
        raise click.BadParameter(f"expected tcp://HOST:PORT, got {value!r}")
    return value


def campaign_options(command: Callable[..., Any]) -> Callable[..., Any]:
    """The options of a campaign of seeded trials on Dask (``sim.campaign``: ``skyherd stress``, ``skyherd
    compare planning``): --checkpoint, --jobs, --scheduler and --first-seed."""
    for option in reversed(
        (
            click.option(
                "--checkpoint",
                type=WritablePath(),
                default=None,
                help="Append each finished trial to this JSON-lines file and skip the trials already in it, "
                "so an interrupted run resumes [default: FILE.trials.jsonl beside --json].",
            ),
            click.option(
                "--jobs",
                type=click.IntRange(min=1),
                default=1,
                show_default=True,
                help="Dask workers of the cluster started here (1: one in this process; more: worker "
                "processes); the trials are seeded, so the results do not depend on it.",
            ),
            click.option(
                "--scheduler",
                default=None,
                metavar="tcp://HOST:PORT",
                callback=_scheduler_address,
                help="Run the trials on the Dask cluster of this scheduler instead of one started here "
                "(--jobs is then the cluster's business).",
            ),
            click.option(
                "--first-seed",
                type=click.IntRange(min=0),
                default=0,
                show_default=True,
                help="Seeds are FIRST-SEED .. FIRST-SEED + TRIALS - 1.",
            ),
        )
    ):
        command = option(command)
    return command
