"""``skyherd bench``: the cost of a full control step from 25 to a million robots."""

from __future__ import annotations

import json
import platform
from pathlib import Path

import click
import numpy as np
from rich.table import Table

from skyherd.cli import cli
from skyherd.cli.common import console, progress_bar
from skyherd.sim.bench import DEFAULT_SIZES, run_bench


def _sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(float(s)) for s in text.split(","))
    except ValueError:
        raise click.BadParameter(f"expected a comma-separated list of team sizes, got {text!r}") from None
    if min(sizes) < 3:
        raise click.BadParameter("every team needs at least 3 robots")
    return sizes


@cli.command()
@click.option("--sizes", default=",".join(str(n) for n in DEFAULT_SIZES), show_default=True,
              help="Team sizes, comma-separated (1e6 is accepted).")
@click.option("--min-time", type=float, default=1.0, show_default=True, help="Seconds of timing per size.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
def bench(sizes: str, min_time: float, json_path: Path | None) -> None:
    """Time one full control step (abstraction, controller, broadcast, every robot's law, motor mapping,
    integration), in one process."""
    ns = _sizes(sizes)
    with progress_bar("bench", len(ns)) as advance:
        rows = run_bench(ns, min_time=min_time, progress=advance)
    table = Table(title="one full control step (median), one process")
    for col in ("N", "step", "per robot-step", "peak memory", "memory / robot"):
        table.add_column(col, justify="right")
    for r in rows:
        step = r["step_s"]
        table.add_row(f"{r['N']:,}", f"{step * 1e3:.3f} ms", f"{r['ns_per_robot_step'] / 1e3:.4f} us",
                      f"{r['peak_bytes'] / 2**20:.1f} MiB", f"{r['peak_bytes_per_robot']:.0f} B")
    console.print(table)
    big = [r for r in rows if r["N"] >= 10_000]
    if len(big) >= 2:
        n = np.array([r["N"] for r in big], dtype=float)
        m = np.array([r["peak_bytes"] for r in big], dtype=float)
        slope, icpt = np.polyfit(n, m, 1)
        console.print(f"memory ~ {slope:.0f} B x N + {icpt / 2**20:.1f} MiB (least squares over N >= 1e4)")
    if json_path:
        meta = {"python": platform.python_version(), "numpy": np.__version__, "machine": platform.machine(),
                "processor": platform.processor()}
        json_path.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
        console.print(f"wrote {json_path}")
