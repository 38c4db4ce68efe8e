"""The runtime's figure (transport.png) of a ``skyherd launch``, drawn from transport.npz: the world's wall
time per step, the robots in the world / with a live controller / moving / stopped, the age of the newest
broadcast, and (with the wall clock) the aerial-publish-to-wheel-command latency. No paper figure: it shows
that the processes and the middleware kept up.

``plot_transport`` saves the Figure that ``figure_transport`` builds, so tests can read the axes."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from skyherd.viz import style
from skyherd.viz.figures import RunLike

_COUNTS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    # key, label, style: a wide band, markers, dashes on top: equal counts stay distinguishable
    ("present", "in the world", {"color": style.GREY, "lw": 4.5, "alpha": 0.45, "zorder": 1}),
    ("alive", "controller alive", {"color": style.BLUE, "lw": 2.0, "ls": (0, (6, 4)), "zorder": 3}),
    (
        "moving",
        "moving",
        {"color": style.GREEN, "lw": 1.2, "marker": "o", "ms": 4.5, "mfc": "white", "zorder": 2},
    ),
    (
        "stopped",
        "stopped (no fresh broadcast / no controller)",
        {"color": style.VERMILLION, "lw": 1.6, "zorder": 4},
    ),
)


def _step_times(result: RunLike, n: int) -> NDArray[np.float64]:
    """The time of each of the n world steps of transport.npz (every step, even when trajectory.npz kept
    only every k-th)."""
    t = np.asarray(result.arrays["t"], dtype=float)
    if len(t) == n:
        return t
    dt = float(result.summary.get("dt", (t[1] - t[0]) if len(t) > 1 else 1.0))
    return np.asarray(t[0] + dt * np.arange(n), dtype=float)


@style.styled
def figure_transport(result: RunLike, net: Mapping[str, NDArray[Any]]) -> Figure:
    """Transport figure: the world step's wall time (ms) against the control period; the robots in the
    world, with a live controller, moving and stopped (counts, each its own line style so equal counts
    stay apart); the age of the newest broadcast (s, on [0, max(dt, largest age)]); and, only when the
    latency was measured (``--clock wall``), its histogram with the median and the 99th percentile."""
    wall = np.asarray(net["step_wall"], dtype=float)
    t = _step_times(result, len(wall))
    dt = float(result.summary.get("dt", np.median(np.diff(t)) if len(t) > 1 else 0.0))
    lat = np.asarray(net.get("latency", np.empty(0)), dtype=float)
    lat = lat[np.isfinite(lat)]
    if lat.size:
        fig = style.new_figure(13.0, 8.0)
        grid = fig.add_gridspec(3, 2, width_ratios=[1.6, 1.0])
        ax_wall = fig.add_subplot(grid[0, 0])
        ax_team = fig.add_subplot(grid[1, 0], sharex=ax_wall)
        ax_age = fig.add_subplot(grid[2, 0], sharex=ax_wall)
        ax_lat = fig.add_subplot(grid[:, 1])
        for ax in (ax_wall, ax_team):  # one time axis for the column, labelled at its foot
            ax.tick_params(labelbottom=False)
    else:
        fig = style.new_figure(8.5, 8.0)
        ax_wall, ax_team, ax_age = fig.subplots(3, 1, sharex=True)
        ax_lat = None

    ms = wall * 1e3
    ax_wall.plot(t, ms, color=style.BLUE, lw=0.7)
    ax_wall.axhline(np.median(ms), color=style.BLACK, ls="--", lw=1.0)
    top = float(np.nanmax(ms)) if ms.size else 1.0
    if dt > 0:
        ax_wall.axhline(
            dt * 1e3, color=style.VERMILLION, ls=":", lw=1.3, label=f"control period {dt * 1e3:g} ms"
        )
        top = max(top, dt * 1e3)
    ax_wall.set_ylim(0, 1.08 * top)
    ax_wall.set_ylabel(style.label("wall time per step", style.MS))
    ax_wall.set_title(f"world step, wall time: median {np.median(ms):.1f} ms (dashed)")
    ax_wall.grid(True)

    n = 1
    for key, name, kw in _COUNTS:
        y = np.asarray(net[key], dtype=float)
        n = max(n, int(np.nanmax(y)) if y.size and np.isfinite(y).any() else 0)
        marks: dict[str, Any] = {"markevery": max(1, len(t) // 30)} if "marker" in kw else {}
        ax_team.step(t, y, where="post", label=name, gid=key, **kw, **marks)
    ax_team.set_ylim(-0.08 * n - 0.2, 1.08 * n + 0.2)
    ax_team.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax_team.set_ylabel(style.label("robots", style.COUNT))
    ax_team.set_title("the team")
    ax_team.grid(True)

    age = np.asarray(net["bcast_age"], dtype=float)
    age = np.where(np.isfinite(age), age, np.nan)
    age_top = max(dt, float(np.nanmax(age)) if np.isfinite(age).any() else 0.0, 1e-6)
    ax_age.step(t, age, where="post", color=style.PURPLE, lw=1.2)
    if dt > 0:
        ax_age.axhline(dt, color=style.VERMILLION, ls=":", lw=1.3)
    ax_age.set_ylim(-0.04 * age_top, 1.1 * age_top)
    ax_age.set_ylabel(style.label("broadcast age", style.S))
    ax_age.set_title("age of the newest broadcast the robots hold")
    ax_age.set_xlabel(style.label("t", style.S))
    ax_age.set_xlim(t[0], t[-1])
    ax_age.grid(True)

    handles = [Line2D([], [], label=name, **kw) for _, name, kw in _COUNTS]
    handles.append(Line2D([], [], color=style.BLACK, ls="--", lw=1.0, label="median wall time per step"))
    handles.append(Line2D([], [], color=style.PURPLE, lw=1.2, label="age of the newest broadcast"))
    if dt > 0:
        handles.append(
            Line2D([], [], color=style.VERMILLION, ls=":", lw=1.3, label=f"control period dt = {dt:g} s")
        )
    fig.legend(handles=handles, loc="outside lower center", ncols=3, frameon=False)

    if ax_lat is not None:
        lat_ms = lat * 1e3
        p50, p99 = np.percentile(lat_ms, 50), np.percentile(lat_ms, 99)
        counts, _, _ = ax_lat.hist(lat_ms, bins=60, color=style.SKY_BLUE, edgecolor=style.BLUE, lw=0.5)
        ax_lat.axvline(p50, color=style.BLACK, ls="--", lw=1.0)
        ax_lat.axvline(p99, color=style.VERMILLION, ls="-.", lw=1.3)
        ax_lat.set_ylim(0, 1.08 * float(np.max(counts)))
        ax_lat.set_xlabel(style.label("aerial publish to wheel command", style.MS))
        ax_lat.set_ylabel(style.label("commands", style.COUNT))
        ax_lat.set_title(
            f"latency of {lat.size} commands:\np50 {p50:.2f} ms (dashed), p99 {p99:.2f} ms (dash-dot)"
        )
        ax_lat.grid(True)
    clock = "wall clock" if lat.size else "simulated clock (no latency measured: use --clock wall)"
    fig.suptitle(f"{result.summary['scenario']}: the runtime's transport, {clock}")
    return fig


def plot_transport(result: RunLike, net: Mapping[str, NDArray[Any]], path: Path) -> Path:
    """Write transport.png (``figure_transport``)."""
    return style.save(figure_transport(result, net), path, dpi=110)


__all__ = ["figure_transport", "plot_transport"]
