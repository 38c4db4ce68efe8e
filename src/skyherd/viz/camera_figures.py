"""Figures of the aerial robot's perception: the camera's view with its detections and the estimated ellipse
(Figs. 4(d), 4(j)), and the estimate against the truth over time."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from skyherd.abstraction.ellipse import abstract_error, rotation
from skyherd.aerial.perception.camera import CameraConfig, project
from skyherd.aerial.perception.estimators import CameraEstimator
from skyherd.model.observation import Observation
from skyherd.viz.figures import RunLike


@dataclass(frozen=True)
class CameraReplay:
    """What re-renders the camera's frames from a recorded run: an unfiltered camera estimator seeded like
    the run's, the aerial robot's yaw over time, the camera and the markers' height (``skyherd.sim.compose
    .camera_replay`` builds it from the scenario)."""

    estimator: CameraEstimator
    camera: CameraConfig
    yaw: Callable[[float], float]
    marker_height: float


ELLIPSE_SIGMAS = 2.0


def ellipse_points(a: np.ndarray, sigmas: float = ELLIPSE_SIGMAS, count: int = 90) -> np.ndarray:
    """(count, 2) points on the ellipse of ``a`` at ``sigmas`` standard deviations, world frame."""
    ang = np.linspace(0, 2 * np.pi, count)
    body = np.column_stack([np.sqrt(max(a[3], 0.0)) * np.cos(ang), np.sqrt(max(a[4], 0.0)) * np.sin(ang)])
    return a[:2] + sigmas * body @ rotation(a[2]).T


def _view_indices(result: RunLike) -> list[int]:
    """The first fix, the first frame that shows the whole team, and the last frame."""
    seen = result.arrays["n_seen"]
    ok = np.flatnonzero(seen >= 3)
    if ok.size == 0:
        return [len(seen) - 1]
    full = np.flatnonzero(seen >= result.arrays["q"].shape[1])
    idx = [int(ok[0])] + ([int(full[0])] if full.size else []) + [len(seen) - 1]
    return sorted(set(idx))


def plot_camera_view(result: RunLike, path: Path, replay: CameraReplay) -> Path:
    """The camera's frames at the first fix, when the whole team is first in view, and at the end,
    re-rendered from the recorded state: centre markers green, nose markers red, detections ringed, the
    estimate's ellipse (yellow) and the truth's (cyan, dotted)."""
    cam = replay.estimator
    cam.keep_frames = True
    arr = result.arrays
    idx = _view_indices(result)
    fig, axes = plt.subplots(1, len(idx), figsize=(5.6 * len(idx), 4.9), squeeze=False)
    h_m = replay.marker_height
    for ax, i in zip(axes[0], idx, strict=True):
        t = float(arr["t"][i])
        heading = np.column_stack([np.cos(arr["pose"][i, :, 2]), np.sin(arr["pose"][i, :, 2])])
        obs = Observation(t, arr["q"][i], arr["aerial"][i], heading=heading, aerial_yaw=replay.yaw(t))
        _, rep = cam.measure(obs)
        frame = rep.frame
        rgb = np.zeros((*frame.shape[1:], 3), dtype=np.uint8)
        rgb[..., 1] = frame[0]
        rgb[..., 0] = frame[1]
        rgb[..., 2] = np.minimum(frame[0], frame[1])
        ax.imshow(rgb, interpolation="nearest")
        ax.scatter(
            *rep.centres.uv.T, s=60, facecolors="none", edgecolors="w", lw=0.8, label="centre detections"
        )
        ax.scatter(*rep.noses.uv.T, s=25, marker="+", color="orange", lw=0.8, label="nose detections")
        cut = rep.centres.cut
        if cut.any():
            ax.scatter(*rep.centres.uv[cut].T, s=90, marker="x", color="m", label="cut by the border")
        for a, style, label in (
            (arr["a_est"][i], {"color": "yellow", "lw": 1.5}, "estimate (broadcast)"),
            (arr["a"][i], {"color": "cyan", "lw": 1.0, "ls": ":"}, "truth"),
        ):
            pts = np.column_stack([ellipse_points(a), np.full(90, h_m)])
            uv, front = project(replay.camera, rep.pose_true, pts)
            ax.plot(*uv[front].T, **style, label=label)
        ax.set_xlim(-0.5, frame.shape[2] - 0.5)
        ax.set_ylim(frame.shape[1] - 0.5, -0.5)
        ax.set_title(
            f"t = {t:.1f} s, altitude {arr['aerial'][i, 2]:.2f} m, seen {rep.points.n_seen} "
            f"of {arr['q'].shape[1]}",
            fontsize=9,
        )
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    axes[0][0].legend(loc="lower left", fontsize=7, framealpha=0.6)
    fig.suptitle(
        f"{result.summary['scenario']}: the aerial robot's camera (ellipses at {ELLIPSE_SIGMAS:g} sigma)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_estimate(result: RunLike, path: Path) -> Path:
    """a_est and phi(q) over time (the truth re-described like the estimate), and the robots seen."""
    arr = result.arrays
    t, est = arr["t"], arr["a_est"]
    truth = est - abstract_error(est, arr["a"])
    labels = [r"$\mu_x$ (m)", r"$\mu_y$ (m)", r"$\theta$ (rad)", r"$s_1$", r"$s_2$"]
    fig, axes = plt.subplots(6, 1, figsize=(8, 10), sharex=True)
    for j, ax in enumerate(axes[:5]):
        ax.plot(t, truth[:, j], color="C0", lw=1.5, label=r"$\phi(q)$ (truth)")
        ax.plot(t, est[:, j], color="C3", lw=0.8, label=r"$a_{est}$ (broadcast)")
        ax.set_ylabel(labels[j], fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[5].step(t, arr["n_seen"], where="post", color="k", lw=1)
    axes[5].axhline(arr["q"].shape[1], color="0.6", ls="--", lw=0.8)
    axes[5].set_ylabel("robots seen", fontsize=9)
    axes[5].set_xlabel("t (s)")
    rms = result.summary.get("estimation", {}).get("rms", {})
    txt = ", ".join(f"{k} {v:.4f}" for k, v in rms.items() if v is not None)
    axes[0].set_title(
        f"estimate ({result.summary['estimator']}) against the truth; RMS in the windows: {txt}", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_estimation_figures(result: RunLike, out: Path, replay: CameraReplay | None = None) -> list[Path]:
    """estimate.png for any sensing estimator, and camera_view.png when the camera was in the loop."""
    paths = [plot_estimate(result, out / "estimate.png")]
    if replay is not None:
        paths.append(plot_camera_view(result, out / "camera_view.png", replay))
    return paths


__all__ = ["CameraReplay", "ellipse_points", "plot_camera_view", "plot_estimate", "write_estimation_figures"]
