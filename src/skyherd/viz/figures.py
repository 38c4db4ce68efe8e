"""The figures of a run: the team and its ellipse (Fig. 4), squared errors (Fig. 5(b)), the aerial
robot's 3-D path (Fig. 5(a)), and an animation."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.axes import Axes
from matplotlib.collections import PatchCollection
from matplotlib.patches import Circle, Ellipse
from numpy.typing import NDArray


class RunLike(Protocol):
    """What the figures read of a run (``skyherd.sim.record.RunLike`` is one): the recorded arrays of
    trajectory.npz, the summary, and the steady-state windows."""

    @property
    def arrays(self) -> Mapping[str, NDArray[np.float64]]: ...
    @property
    def summary(self) -> Mapping[str, Any]: ...
    @property
    def windows(self) -> Sequence[tuple[float, float]]: ...


ELLIPSE_SIGMAS = 2.0
"""Ellipses are drawn at two standard deviations: the boundary of a team spread evenly inside it."""


def ellipse_patch(a: np.ndarray, **kw: object) -> Ellipse:
    """The spanning ellipse of a, semi-axes 2 sqrt(s1), 2 sqrt(s2)."""
    w = 2 * ELLIPSE_SIGMAS * np.sqrt(max(a[3], 0.0))
    h = 2 * ELLIPSE_SIGMAS * np.sqrt(max(a[4], 0.0))
    return Ellipse((a[0], a[1]), w, h, angle=np.degrees(a[2]), fill=False, **kw)


def _draw_team(ax: Axes, q: np.ndarray, pose: np.ndarray, eps: float, color: str, alpha: float) -> None:
    discs = PatchCollection([Circle(p, eps) for p in q], facecolor=color, edgecolor="k", lw=0.3, alpha=alpha)
    ax.add_collection(discs)
    ax.plot(*np.stack([pose[:, :2], q], axis=1).transpose(2, 1, 0), color="k", lw=0.5, alpha=alpha)


def snapshot_indices(t: np.ndarray, windows: Sequence[tuple[float, float]], count: int) -> np.ndarray:
    """Instants to draw: evenly spaced for one continuous trajectory; for way-points, the start, a moment
    into each way-point's transient, and the end of each."""
    if len(windows) <= 1:
        return np.linspace(0, len(t) - 1, count).astype(int)
    seg_starts = [0.0] + [w[1] for w in windows[:-1]]
    times = [0.0]
    for t0, (_, t1) in zip(seg_starts, windows, strict=True):
        times += [t0 + 0.1 * (t1 - t0), t1]
    return np.unique(np.searchsorted(t, times).clip(0, len(t) - 1))


def plot_team(result: RunLike, path: Path, snapshots: int = 6) -> Path:
    arr, eps = result.arrays, result.summary["epsilon"]
    t = arr["t"]
    idx = snapshot_indices(t, result.windows, snapshots)
    snapshots = len(idx)
    span = np.ptp(arr["q"].reshape(-1, 2), axis=0) + 4 * ELLIPSE_SIGMAS * np.sqrt(arr["a"][:, 3:].max())
    fig, ax = plt.subplots(figsize=(10, float(np.clip(10 * span[1] / span[0], 3.0, 9.0)) + 1.0))
    colors = plt.cm.viridis(np.linspace(0, 0.9, snapshots))
    ax.plot(arr["a_des"][:, 0], arr["a_des"][:, 1], "--", color="0.5", lw=1, label=r"$\mu^{des}$")
    ax.plot(arr["a"][:, 0], arr["a"][:, 1], color="C0", lw=1, label=r"team mean $\mu$")
    ax.plot(arr["aerial"][:, 0], arr["aerial"][:, 1], color="C3", lw=1, label="aerial robot (x, y)")
    for c, i in zip(colors, idx, strict=True):
        _draw_team(ax, arr["q"][i], arr["pose"][i], eps, c, 0.8)
        ax.add_patch(ellipse_patch(arr["a"][i], color=c, lw=1.5))
        ax.add_patch(ellipse_patch(arr["a_des"][i], color=c, lw=1, ls=":"))
        ax.annotate(
            f"t={t[i]:.0f} s",
            (arr["a"][i, 0], arr["a"][i, 1]),
            xytext=(0, -2.6 * ELLIPSE_SIGMAS),
            textcoords="offset fontsize",
            ha="center",
            fontsize=8,
            color=c,
        )
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{result.summary['scenario']}: {result.summary['N']} robots; solid ellipse: team, dotted: desired"
    )
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_errors(result: RunLike, path: Path) -> Path:
    arr = result.arrays
    from skyherd.abstraction.ellipse import abstract_error

    err = abstract_error(arr["a"], arr["a_des"])
    sq = {
        r"$|\mu-\mu^{des}|^2$ (m$^2$)": err[:, 0] ** 2 + err[:, 1] ** 2,
        r"$\theta$ error$^2$ (rad$^2$)": err[:, 2] ** 2,
        r"$s_1$ error$^2$": err[:, 3] ** 2,
        r"$s_2$ error$^2$": err[:, 4] ** 2,
    }
    fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True)
    for ax, (label, y) in zip(axes, sq.items(), strict=True):
        ax.semilogy(arr["t"], np.maximum(y, 1e-16), lw=1)
        for t0, t1 in result.windows:
            ax.axvspan(t0, t1, color="C2", alpha=0.1)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, which="major", alpha=0.3)
    axes[0].set_title("squared error of the abstract state (shaded: MSE windows)")
    axes[-1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_aerial_3d(result: RunLike, path: Path) -> Path:
    arr = result.arrays
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    p = arr["aerial"]
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="C3", label="aerial robot")
    ax.plot(arr["a"][:, 0], arr["a"][:, 1], 0 * arr["t"], color="C0", label=r"team mean $\mu$ (ground)")
    ax.plot(arr["a_des"][:, 0], arr["a_des"][:, 1], 0 * arr["t"], "--", color="0.5", label=r"$\mu^{des}$")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=8)
    ax.set_title("aerial robot and team mean")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def animate(result: RunLike, path: Path, frames: int = 80, fps: int = 10) -> Path:
    arr, eps = result.arrays, result.summary["epsilon"]
    idx = np.linspace(0, len(arr["t"]) - 1, min(frames, len(arr["t"]))).astype(int)
    q = arr["q"]
    lo = np.minimum(q.min(axis=(0, 1)), arr["a_des"][:, :2].min(axis=0)) - 0.5
    hi = np.maximum(q.max(axis=(0, 1)), arr["a_des"][:, :2].max(axis=0)) + 0.5
    aspect = float(np.clip((hi[1] - lo[1]) / (hi[0] - lo[0]), 0.3, 1.5))
    fig, ax = plt.subplots(figsize=(8, 8 * aspect + 0.6))

    def draw(i: int) -> None:
        ax.clear()
        ax.plot(arr["a_des"][:, 0], arr["a_des"][:, 1], "--", color="0.6", lw=1)
        ax.plot(arr["aerial"][: i + 1, 0], arr["aerial"][: i + 1, 1], color="C3", lw=1)
        _draw_team(ax, q[i], arr["pose"][i], eps, "C0", 0.8)
        ax.add_patch(ellipse_patch(arr["a"][i], color="C0", lw=1.5))
        ax.add_patch(ellipse_patch(arr["a_des"][i], color="C1", lw=1.2, ls=":"))
        ax.plot(*arr["aerial"][i, :2], marker="x", color="C3", ms=10)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"t = {arr['t'][i]:.1f} s   (blue: team, orange dotted: desired, x: aerial robot)")

    anim = FuncAnimation(fig, lambda j: draw(int(idx[j])), frames=len(idx))
    anim.save(path, writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
    return path


def write_figures(result: RunLike, out: Path, animation: bool = True) -> list[Path]:
    paths = [
        plot_team(result, out / "team.png"),
        plot_errors(result, out / "squared_error.png"),
        plot_aerial_3d(result, out / "aerial_3d.png"),
    ]
    if animation:
        paths.append(animate(result, out / "animation.gif"))
    return paths


__all__ = ["animate", "ellipse_patch", "plot_aerial_3d", "plot_errors", "plot_team", "write_figures"]
