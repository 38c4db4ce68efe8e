"""The runtime's figure: wall time per step, the team and the broadcast's age, and the publish-to-command
latency of a ``skyherd launch``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from skyherd.viz.figures import RunLike


def plot_transport(result: RunLike, net: Mapping[str, NDArray[Any]], path: Path) -> Path:
    """Transport figure: wall time per step, robots live / moving / stopped with the broadcast's age, and
    (clock wall) the publish-to-command latency."""
    t = result.arrays["t"]
    lat = net.get("latency", np.empty(0))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    axes[0].plot(t, net["step_wall"] * 1e3, lw=0.6)
    axes[0].set(xlabel="t (s)", ylabel="wall time per step (ms)", title="world step, wall time")
    axes[1].plot(t, net["present"], label="in the world")
    axes[1].plot(t, net["alive"], label="controller alive")
    axes[1].plot(t, net["moving"], label="moving")
    axes[1].plot(t, net["stopped"], label="stopped (no fresh broadcast / no controller)")
    ax2 = axes[1].twinx()
    age = np.where(np.isfinite(net["bcast_age"]), net["bcast_age"], np.nan)
    ax2.plot(t, age, color="0.5", lw=0.8, ls="--")
    ax2.set_ylabel("age of the newest broadcast (s, dashed)")
    axes[1].set(xlabel="t (s)", ylabel="robots", title="team and broadcast")
    axes[1].legend(fontsize=7, loc="lower left")
    if lat.size:
        axes[2].hist(lat * 1e3, bins=60)
        axes[2].set(
            xlabel="ms",
            ylabel="commands",
            title=f"aerial publish -> wheel command\np50 {np.percentile(lat, 50) * 1e3:.2f} ms, "
            f"p99 {np.percentile(lat, 99) * 1e3:.2f} ms",
        )
    else:
        axes[2].text(
            0.5, 0.5, "latency is measured with --clock wall", ha="center", transform=axes[2].transAxes
        )
        axes[2].set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
