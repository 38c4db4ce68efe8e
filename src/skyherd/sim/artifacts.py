"""Writing a run to its folder: trajectory.npz, the figures, and summary.json, for every front end."""

from __future__ import annotations

from pathlib import Path

from skyherd.sim.compose import camera_replay
from skyherd.sim.record import RunResult, write_npz, write_summary


def write_run(result: RunResult, out: Path, figures: bool = True, animation: bool = True) -> list[Path]:
    """Write every artifact of a run into ``out``; returns the paths written.

    Figures (``skyherd.viz``): team.png, squared_error.png, aerial_3d.png, animation.gif, and with a sensing
    estimator estimate.png (and camera_view.png with the camera). summary.json is written last.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_npz(result.arrays, out / "trajectory.npz")]
    if figures:
        from skyherd.viz import figures as fig

        paths += fig.write_figures(result, out, animation=animation)
        if result.scenario.estimator != "truth":
            from skyherd.viz.camera_figures import write_estimation_figures

            replay = camera_replay(result.scenario) if result.scenario.estimator == "camera" else None
            paths += write_estimation_figures(result, out, replay)
    paths.append(write_summary(result.summary, out / "summary.json"))
    return paths
