"""The figure of ``skyherd compare planning`` (planning_compare.png): for every scenario and team size, each
method's success rate as a bar, with its median time to goal and its contacts written on it. No paper
figure: it shows at a glance where the abstraction passes and the baselines do not.

``plot_planning_compare`` saves the Figure that ``figure_planning_compare`` builds, so tests can read it."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib.figure import Figure

from skyherd.viz import style

METHOD_COLOURS = {"abstraction": style.BLUE, "rigid": style.VERMILLION, "per-robot": style.GREEN}


@style.styled
def figure_planning_compare(rows: Sequence[dict[str, Any]]) -> Figure:
    """One panel per (team size, scenario): per method a bar of its success rate (%), labelled with the
    trials, the median time to goal and the trials with any contact."""
    if not rows:
        raise ValueError("no rows to draw")
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    sizes = sorted({int(r["N"]) for r in rows})
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by = {(r["scenario"], int(r["N"]), r["method"]): r for r in rows}
    fig = style.new_figure(3.6 * len(scenarios) + 0.8, 3.3 * len(sizes) + 0.6)
    axes = np.atleast_2d(np.asarray(fig.subplots(len(sizes), len(scenarios), squeeze=False)))
    x = np.arange(len(methods))
    for i, n in enumerate(sizes):
        for j, sc in enumerate(scenarios):
            ax = axes[i, j]
            for k, m in enumerate(methods):
                r = by.get((sc, n, m))
                if r is None or r["success_rate"] is None:
                    ax.text(x[k], 2, "not run", ha="center", va="bottom", fontsize=8, color=style.GREY)
                    continue
                rate = 100.0 * float(r["success_rate"])
                ax.bar(x[k], rate, color=METHOD_COLOURS.get(m, style.GREY), width=0.7)
                t = r["time_to_goal_median"]
                note = f"{r['successes']}/{r['trials']}\n" + (f"{t:.0f} s" if t is not None else "no goal")
                if r["trials_with_contacts"]:
                    note += f"\n{r['trials_with_contacts']} with contacts"
                ax.text(x[k], min(rate, 100.0) + 2, note, ha="center", va="bottom", fontsize=8)
            ax.set_xticks(x, methods, fontsize=8)
            ax.set_ylim(0, 140)
            ax.set_yticks([0, 25, 50, 75, 100])
            ax.set_title(f"{Path(sc).stem}, {n} robots", fontsize=10)
            if j == 0:
                ax.set_ylabel("success (%)")
    fig.suptitle("planning: success, median time to goal and trials with contacts, same seeded maps")
    return fig


def plot_planning_compare(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Save ``figure_planning_compare`` as ``path``."""
    return style.save(figure_planning_compare(rows), path)
