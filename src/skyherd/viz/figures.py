"""The figures of a run, drawn from its recorded arrays only (a figure never changes a run's numbers):

* team.png (Fig. 4(a)-(e)): the team at a few instants, one panel each, to one scale: every robot as a
  disc of radius epsilon with its heading, the team's ellipse and the desired one at two standard
  deviations;
* squared_error.png (Fig. 5(b)): the squared error of each component of the abstract state over time;
* aerial_3d.png (Fig. 5(a)): the aerial robot's path against the team mean and its desired path, as a
  plan view to scale and the altitude over time;
* the animation (animation.mp4), by ``skyherd.viz.animation.write_animation``.

Each ``plot_*`` saves the Figure that a ``figure_*`` function builds, so tests can read the axes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch
from numpy.typing import NDArray

from skyherd.viz import style
from skyherd.viz.style import ELLIPSE_SIGMAS

Array = NDArray[np.float64]


class RunLike(Protocol):
    """What the figures read of a run (``skyherd.sim.record.RunLike`` is one): the recorded arrays of
    trajectory.npz, the summary, and the steady-state windows."""

    @property
    def arrays(self) -> Mapping[str, NDArray[np.float64]]: ...
    @property
    def summary(self) -> Mapping[str, Any]: ...
    @property
    def windows(self) -> Sequence[tuple[float, float]]: ...


def ellipse_patch(a: np.ndarray, **kw: object) -> Ellipse:
    """The spanning ellipse of a, semi-axes 2 sqrt(s1), 2 sqrt(s2)."""
    w = 2 * ELLIPSE_SIGMAS * np.sqrt(max(a[3], 0.0))
    h = 2 * ELLIPSE_SIGMAS * np.sqrt(max(a[4], 0.0))
    return Ellipse((a[0], a[1]), w, h, angle=np.degrees(a[2]), fill=False, **kw)


def ellipse_half_extent(a: np.ndarray, sigmas: float = ELLIPSE_SIGMAS) -> Array:
    """(..., 2) half-width and half-height of the axis-aligned box around the ellipse of ``a`` (..., 5)."""
    a = np.asarray(a, dtype=float)
    major2 = sigmas**2 * np.maximum(a[..., 3], 0.0)
    minor2 = sigmas**2 * np.maximum(a[..., 4], 0.0)
    c2, s2 = np.cos(a[..., 2]) ** 2, np.sin(a[..., 2]) ** 2
    return np.stack([np.sqrt(major2 * c2 + minor2 * s2), np.sqrt(major2 * s2 + minor2 * c2)], axis=-1)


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


def pursued_shapes(result: RunLike, idx: np.ndarray) -> tuple[Array, NDArray[np.bool_]]:
    """The desired abstract state the controller pursued at the steps ``idx``, and where it differs from
    a_des: with the packing bound on (summary ``shape_raised_steps`` > 0), a commanded shape with
    sqrt(s1 s2) below the admissible minimum for the robots counted was raised to it, keeping s1 / s2
    (``skyherd.aerial.admissible``). Re-derived from a_des, n_seen and the summary's ``admissible_min``
    (which is for all N robots and grows linearly with the count)."""
    arr, summ = result.arrays, result.summary
    a_des = np.array(arr["a_des"][idx], dtype=float)
    raised = np.zeros(len(idx), dtype=bool)
    if not (summ.get("shape_raised_steps") or 0) or "admissible_min" not in summ:
        return a_des, raised
    from skyherd.aerial.admissible import PACKING_DENSITY, admissible_command

    n = int(arr["q"].shape[1])
    rho = float(np.sqrt(float(summ["admissible_min"]) * 4 * PACKING_DENSITY / n))
    seen = arr["n_seen"][idx] if "n_seen" in arr else np.full(len(idx), n)
    for j in range(len(idx)):
        a_des[j], _, raised[j] = admissible_command(a_des[j], np.zeros(5), int(seen[j]), rho)
    return a_des, raised


def _clip_to(xy: Array, lo: Array, hi: Array) -> Array:
    """xy (T, 2) with the points outside the box [lo, hi] set to NaN (a path drawn only inside a panel)."""
    inside = np.all((xy >= lo) & (xy <= hi), axis=1)
    return np.where(inside[:, None], xy, np.nan)


def _team_boxes(
    q: Array, a: Array, target: Array, aerial: Array, eps: float, extra: Array | None = None
) -> tuple[Array, Array]:
    """(S, 2) lower and upper corners of what one snapshot panel must hold: the drawn discs, both ellipses
    and the aerial robot's ground position (q is (S, n, 2), the rest (S, 5) or (S, 3))."""
    shapes = [a, target] if extra is None else [a, target, extra]
    lo = np.nanmin(q, axis=1) - eps
    hi = np.nanmax(q, axis=1) + eps
    for s in shapes:
        half = ellipse_half_extent(s)
        lo, hi = np.minimum(lo, s[:, :2] - half), np.maximum(hi, s[:, :2] + half)
    return np.minimum(lo, aerial[:, :2]), np.maximum(hi, aerial[:, :2])


def _panel_limits(lo: Array, hi: Array) -> tuple[Array, Array]:
    """One box per panel, all of the same size (so the panels share a scale): the box around every
    panel's content when that is not much larger than the largest panel's content (the team stays in
    place), else the largest content's size centred on each panel's content (the team travels)."""
    span = (hi - lo).max(axis=0)
    span = np.maximum(span, 0.05 * span.max() + 1e-9)
    pad = 0.06 * span.max()
    union_lo, union_hi = lo.min(axis=0), hi.max(axis=0)
    if np.all(union_hi - union_lo <= 1.5 * span):
        centre = np.broadcast_to(0.5 * (union_lo + union_hi), lo.shape)
        span = union_hi - union_lo
    else:
        centre = 0.5 * (lo + hi)
    half = 0.5 * span + pad
    return centre - half, centre + half


@style.styled
def figure_team(result: RunLike, snapshots: int = 6) -> Figure:
    """Fig. 4(a)-(e): the team at ``snapshots`` instants (``snapshot_indices``), one panel per instant,
    every panel to the same scale with equal x-y aspect.

    Each panel shows every robot (a sample of teams above ``style.MAX_ROBOTS_DRAWN``, said in the title)
    as a disc of radius epsilon on its reference point with a tick from the centre to the rim along its
    heading, the team's ellipse phi(q) (solid) and the desired one (dashed; when the packing bound raised
    the commanded shape, the raised shape the controller pursued, with the commanded one dotted), both at
    ``ELLIPSE_SIGMAS`` standard deviations, the team mean's path so far, the desired path of mu over the
    run, and the aerial robot's ground position. The legend is below the panels.
    """
    arr, summ = result.arrays, result.summary
    eps = float(summ["epsilon"])
    t, q, pose, a = arr["t"], arr["q"], arr["pose"], arr["a"]
    idx = snapshot_indices(t, result.windows, snapshots)
    n_robots = int(q.shape[1])
    sel, sample_note = style.robot_sample(n_robots)
    target, raised = pursued_shapes(result, idx)
    commanded = np.asarray(arr["a_des"][idx], dtype=float)
    qs = np.asarray(q[idx][:, sel], dtype=float)
    lo, hi = _team_boxes(qs, a[idx], target, arr["aerial"][idx], eps, commanded if raised.any() else None)
    lo, hi = _panel_limits(lo, hi)
    span = hi[0] - lo[0]
    ratio = float((span[1]) / span[0])
    ncols = min(len(idx), 3 if ratio >= 0.55 else 2 if ratio >= 0.28 else 1)
    nrows = int(np.ceil(len(idx) / ncols))
    panel_w = min(12.6 / ncols, 5.0)  # inches, with its tick labels; the data box is about 0.8 in narrower
    legend_rows = 4 if ncols > 1 else 7
    height = nrows * ((panel_w - 0.8) * ratio + 0.95) + 0.25 * legend_rows + 0.9
    fig = style.new_figure(ncols * panel_w + 0.3, height)
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    face = to_rgba(style.SKY_BLUE, 0.55)
    tick = eps * np.ones(1)
    for j, (ax, i) in enumerate(zip(axes, idx, strict=False)):
        box_lo, box_hi = lo[j], hi[j]
        ax.plot(*_clip_to(arr["a_des"][:, :2], box_lo, box_hi).T, ":", color=style.DESIRED, lw=0.9, zorder=1)
        ax.plot(*_clip_to(a[: i + 1, :2], box_lo, box_hi).T, color=style.TEAM, lw=0.9, zorder=1)
        ax.add_collection(
            EllipseCollection(
                2 * eps,
                2 * eps,
                0.0,
                units="xy",
                offsets=qs[j],
                offset_transform=ax.transData,
                facecolors=[face],
                edgecolors=style.BLUE,
                linewidths=0.6,
                zorder=2,
                gid="robots",
            ),
            autolim=False,
        )
        heading = pose[i, sel, 2]
        tips = qs[j] + tick * np.column_stack([np.cos(heading), np.sin(heading)])
        ax.add_collection(
            LineCollection(
                list(np.stack([qs[j], tips], axis=1)),
                colors=style.BLACK,
                linewidths=1.1,
                zorder=3,
                gid="headings",
            ),
            autolim=False,
        )
        ax.add_patch(ellipse_patch(a[i], color=style.TEAM, lw=1.8, zorder=4, gid="team_ellipse"))
        if raised[j]:
            ax.add_patch(
                ellipse_patch(
                    commanded[j], color=style.GREY, lw=1.1, ls=":", zorder=4, gid="commanded_ellipse"
                )
            )
        ax.add_patch(
            ellipse_patch(target[j], color=style.DESIRED, lw=1.6, ls="--", zorder=5, gid="desired_ellipse")
        )
        ax.plot(*arr["aerial"][i, :2], "P", color=style.AERIAL, mec="white", mew=0.6, ms=9, zorder=6)
        style.set_equal_limits(ax, box_lo, box_hi)
        ax.set_title(f"({chr(ord('a') + j)})  t = {t[i]:.1f} s")
        ax.set_xlabel(style.label("x", style.M))
        ax.set_ylabel(style.label("y", style.M))
        ax.grid(True)
    for ax in axes[len(idx) :]:
        ax.remove()
    desired = "desired ellipse $a^{des}$"
    handles = [
        Line2D(
            [],
            [],
            marker="o",
            ls="none",
            mfc=face,
            mec=style.BLUE,
            ms=10,
            label=rf"robot: disc of radius $\epsilon$ = {eps:g} m, tick along its heading",
        ),
        Line2D([], [], color=style.TEAM, lw=1.8, label=r"team ellipse $\phi(q)$"),
        Line2D([], [], color=style.DESIRED, lw=1.6, ls="--", label=desired),
        Line2D([], [], color=style.TEAM, lw=0.9, label=r"team mean $\mu$, path so far"),
        Line2D([], [], color=style.DESIRED, lw=0.9, ls=":", label=r"$\mu^{des}$, path of the run"),
        Line2D(
            [], [], marker="P", ls="none", color=style.AERIAL, mec="white", ms=9, label="aerial robot (x, y)"
        ),
    ]
    if raised.any():
        handles[2].set_label("desired ellipse the controller pursued (raised to the packing bound)")
        handles.insert(
            3,
            Line2D(
                [],
                [],
                color=style.GREY,
                lw=1.1,
                ls=":",
                label="$a^{des}$ as commanded (before the packing bound raised it)",
            ),
        )
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=2 if ncols > 1 else 1,
        title=f"ellipses: {ELLIPSE_SIGMAS:g} sigma",
        frameon=False,
    )
    title = f"{summ['scenario']}: the team of {n_robots} robots at {len(idx)} instants"
    if sample_note:
        title = f"{summ['scenario']}: the team at {len(idx)} instants, {sample_note}"
    steps = summ.get("shape_raised_steps") or 0
    if steps and not raised.any():
        title += f"\nthe packing bound raised the commanded shape in {steps} steps, none of those drawn"
    fig.suptitle(title)
    return fig


def plot_team(result: RunLike, path: Path, snapshots: int = 6) -> Path:
    """Write team.png (``figure_team``, Fig. 4(a)-(e))."""
    return style.save(figure_team(result, snapshots), path)


DIP_FRACTION = 1e-3
DIP_WINDOW = 0.5
"""squared_error.png leaves out a value that is below ``DIP_FRACTION`` times the largest value within
``DIP_WINDOW`` seconds of it (and exact zeros): the bottoms of the sampled zero crossings of a signed error,
which a log axis would draw as spikes of arbitrary depth. Small errors that persist (a plateau) are drawn."""


@style.styled
def figure_errors(result: RunLike) -> Figure:
    """Fig. 5(b): the squared error of the abstract state over time on log axes, a - a_des measured on the
    ellipse (``skyherd.abstraction.ellipse.abstract_error``): |mu - mu_des|^2 (m^2), the orientation's
    (rad^2), and the two shape variances' (s1, s2 are m^2, so m^4). Shaded: the steady-state windows the
    MSE of the summary is measured over. The bottoms of zero crossings (``DIP_FRACTION``,
    ``DIP_WINDOW``) are left out rather than clipped to an arbitrary floor."""
    from skyherd.abstraction.ellipse import abstract_error

    arr, summ = result.arrays, result.summary
    t = np.asarray(arr["t"], dtype=float)
    err = abstract_error(arr["a"], arr["a_des"])
    rows = [
        (r"$\|\mu-\mu^{des}\|^2$", style.M2, err[:, 0] ** 2 + err[:, 1] ** 2),
        (r"$(\theta-\theta^{des})^2$", style.RAD2, err[:, 2] ** 2),
        (r"$(s_1-s_1^{des})^2$", style.M4, err[:, 3] ** 2),
        (r"$(s_2-s_2^{des})^2$", style.M4, err[:, 4] ** 2),
    ]
    windows = [(max(t0, t[0]), min(t1, t[-1])) for t0, t1 in result.windows if t1 > t[0] and t0 < t[-1]]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    half = max(1, round(DIP_WINDOW / dt))
    fig = style.new_figure(8.5, 8.6)
    axes = fig.subplots(4, 1, sharex=True)
    for ax, (name, unit, y) in zip(axes, rows, strict=True):
        shown = style.mask_dips(y, half, DIP_FRACTION)
        for t0, t1 in windows:
            ax.axvspan(t0, t1, color=style.WINDOW, alpha=0.25, lw=0, zorder=0)
        ax.semilogy(t, shown, color=style.TEAM, lw=1.1, zorder=2, gid="squared_error")
        ax.set_ylim(*style.log_limits(shown))
        ax.set_ylabel(style.label(name, unit))
        ax.grid(True, which="major")
    axes[-1].set_xlim(t[0], t[-1])
    axes[-1].set_xlabel(style.label("t", style.S))
    fig.suptitle(
        f"{summ['scenario']}: squared error of the abstract state ({summ['N']} robots)\n"
        f"not drawn: the bottoms of zero crossings, values {1 / DIP_FRACTION:g} times below the largest "
        f"within {DIP_WINDOW:g} s",
    )
    handles = [
        Line2D([], [], color=style.TEAM, lw=1.1, label=r"squared error, $a - a^{des}$ on the ellipse"),
        Patch(color=style.WINDOW, alpha=0.25, label="steady-state windows (the summary's MSE)"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False)
    return fig


def plot_errors(result: RunLike, path: Path) -> Path:
    """Write squared_error.png (``figure_errors``, Fig. 5(b))."""
    return style.save(figure_errors(result), path)


HOLD_TOLERANCE = 1e-3
"""aerial_3d.png says from when the altitude stays within this many metres of its last value."""


@style.styled
def figure_aerial(result: RunLike) -> Figure:
    """Fig. 5(a): the aerial robot's 3-D path against the team, as two honest views: the ground plane to
    scale (equal x-y aspect) with the team mean mu, the desired mu_des (dashed, on top) and the aerial
    robot's ground track; and the aerial robot's altitude z over time on an axis from 0, with the time
    from which it holds its last altitude."""
    arr, summ = result.arrays, result.summary
    t = np.asarray(arr["t"], dtype=float)
    p, mu, mu_des = arr["aerial"], arr["a"][:, :2], arr["a_des"][:, :2]
    pts = np.concatenate([p[:, :2], mu, mu_des])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    span = np.maximum(hi - lo, 1e-3)
    pad = 0.04 * span.max()
    ratio = float((span[1] + 2 * pad) / (span[0] + 2 * pad))
    if ratio < 0.6:  # a long path: plan view above the altitude, both the figure's width
        plan_h = float(np.clip(8.6 * ratio, 1.3, 5.0))
        fig = style.new_figure(9.5, plan_h + 3.9)
        ax_xy, ax_z = fig.subplots(2, 1, height_ratios=[plan_h, 2.1])
    else:  # a compact path: plan view beside the altitude, as wide as its aspect needs
        plan_w = float(np.clip(4.0 / ratio, 1.5, 5.0))
        fig = style.new_figure(plan_w + 7.8, 5.4)
        ax_xy, ax_z = fig.subplots(1, 2, width_ratios=[plan_w + 0.8, 6.0])
    ax_xy.plot(*mu.T, color=style.TEAM, lw=3.0, solid_capstyle="butt", zorder=2, gid="mu")
    ax_xy.plot(*p[:, :2].T, color=style.AERIAL, lw=1.1, zorder=3, gid="aerial_xy")
    ax_xy.plot(*mu_des.T, "--", color=style.DESIRED, lw=1.5, dashes=(4, 3), zorder=4, gid="mu_des")
    held = np.unique(mu_des[np.all(np.isfinite(mu_des), axis=1)], axis=0)
    if len(held) <= 10:  # way-points (a_des jumps between a few held states): mark them
        ax_xy.plot(*held.T, "X", ls="none", color=style.DESIRED, mec="white", ms=9, zorder=6, gid="held")
    ax_xy.plot(*p[0, :2], "o", mfc="white", mec=style.AERIAL, mew=1.5, ms=7, zorder=5)
    ax_xy.plot(*mu[0], "o", mfc="white", mec=style.TEAM, mew=1.5, ms=7, zorder=5)
    style.set_equal_limits(ax_xy, lo, hi, pad)
    ax_xy.set_xlabel(style.label("x", style.M))
    ax_xy.set_ylabel(style.label("y", style.M))
    ax_xy.set_title("ground plane (x, y),\nto scale" if ratio >= 0.6 else "ground plane (x, y), to scale")
    ax_xy.grid(True)

    z = np.asarray(p[:, 2], dtype=float)
    z_top = max(float(np.nanmax(z)), 1e-3)
    z_bottom = min(float(np.nanmin(z)), 0.0)
    ax_z.plot(t, z, color=style.AERIAL, lw=1.5, gid="aerial_z")
    ax_z.set_ylim(z_bottom - 0.04 * (z_top - z_bottom), z_top + 0.08 * (z_top - z_bottom))
    ax_z.set_xlim(t[0], t[-1])
    ax_z.set_xlabel(style.label("t", style.S))
    ax_z.set_ylabel(style.label("altitude z", style.M))
    off = np.flatnonzero(np.abs(z - z[-1]) > HOLD_TOLERANCE)
    settled = 0 if off.size == 0 else int(off[-1]) + 1
    note = ""
    if settled < 0.8 * (len(t) - 1):
        note = f"\nz = {z[-1]:.3f} m (within {HOLD_TOLERANCE * 1e3:g} mm) from t = {t[settled]:.1f} s on"
    ax_z.set_title("aerial robot's altitude" + note)
    ax_z.grid(True)
    handles = [
        Line2D([], [], color=style.TEAM, lw=3.0, label=r"team mean $\mu$"),
        Line2D(
            [],
            [],
            color=style.DESIRED,
            lw=1.5,
            ls="--",
            dashes=(4, 3),
            marker="X" if len(held) <= 10 else "",
            mec="white",
            ms=9,
            label=r"desired $\mu^{des}$" + (" (X: held)" if len(held) <= 10 else ""),
        ),
        Line2D([], [], color=style.AERIAL, lw=1.1, label="aerial robot (x, y; z below)"),
        Line2D([], [], marker="o", ls="none", mfc="white", mec=style.GREY, mew=1.5, ms=7, label="start"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, frameon=False)
    fig.suptitle(f"{summ['scenario']}: the aerial robot and the team mean ({summ['N']} robots)")
    return fig


def plot_aerial_3d(result: RunLike, path: Path) -> Path:
    """Write aerial_3d.png (``figure_aerial``, Fig. 5(a))."""
    return style.save(figure_aerial(result), path)


def write_figures(result: RunLike, out: Path, animation: bool = True) -> list[Path]:
    """team.png, squared_error.png, aerial_3d.png and (``animation``) the animation of a run, into ``out``."""
    paths = [
        plot_team(result, out / "team.png"),
        plot_errors(result, out / "squared_error.png"),
        plot_aerial_3d(result, out / "aerial_3d.png"),
    ]
    if animation:
        from skyherd.viz.animation import write_animation

        paths.append(write_animation(result, out))
    return paths


__all__ = [
    "DIP_FRACTION",
    "DIP_WINDOW",
    "ELLIPSE_SIGMAS",
    "RunLike",
    "ellipse_half_extent",
    "ellipse_patch",
    "figure_aerial",
    "figure_errors",
    "figure_team",
    "plot_aerial_3d",
    "plot_errors",
    "plot_team",
    "pursued_shapes",
    "snapshot_indices",
    "write_figures",
]
