"""The altitude policy of Section IV-C: the whole ellipse, with a margin, in view."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")

from skyherd.aerial.perception.altitude import AltitudeConfig, AltitudePolicy, fit_altitude
from skyherd.aerial.perception.camera import CameraConfig, camera_pose, in_image, project
from skyherd.errors import SkyherdError
from skyherd.sim.scenario import load_scenario, parse_scenario
from skyherd.sim.simulator import Simulation
from skyherd.viz.camera_figures import ellipse_points

H = 0.222


@pytest.mark.parametrize(
    "a, yaw",
    [
        (np.array([0.0, 0.0, 0.0, 1.5, 1.0]), 0.0),
        (np.array([2.0, -1.0, 0.7, 4.0, 0.5]), 0.3),
        (np.array([-1.0, 3.0, -1.2, 0.3, 2.0]), -2.0),
    ],
)
def test_fitted_altitude_just_holds_the_ellipse(a, yaw):
    cam = CameraConfig(fx=220.0, fy=200.0)
    cfg = AltitudeConfig(margin=0.0, border=0)
    cam_xy = a[:2] + np.array([0.3, -0.2])  # the aerial robot lags the team
    z = fit_altitude(a, cam, cfg, H, cam_xy, yaw)
    ring = ellipse_points(a, cfg.extent_sigmas, 720)
    pts = np.column_stack([ring, np.full(len(ring), H)])
    uv, _ = project(cam, camera_pose(cam, (*cam_xy, z), yaw), pts)
    assert in_image(cam, uv, margin=-1e-6).all()  # all of it in view ...
    uv_low, _ = project(cam, camera_pose(cam, (*cam_xy, H + 0.97 * (z - H)), yaw), pts)
    assert not in_image(cam, uv_low).all()  # ... and not from any lower


def test_policy_climbs_when_markers_are_cut_or_nothing_is_seen():
    cam = CameraConfig()
    pol = AltitudePolicy(cam, AltitudeConfig(), H)
    a = np.array([0.0, 0.0, 0.0, 0.2, 0.1])
    z_fit = pol.z_des(a, 25, 0, (0.0, 0.0, 5.0), 0.0)
    assert z_fit < 5.0
    assert pol.z_des(a, 25, 2, (0.0, 0.0, 5.0), 0.0) == pytest.approx(5.0 * 1.3)
    assert pol.z_des(np.full(5, np.nan), 0, 0, (0.0, 0.0, 0.5), 0.0) == AltitudeConfig().z_max


def test_bad_altitude_config():
    with pytest.raises(SkyherdError, match="z_min < z_max"):
        AltitudeConfig(z_min=5.0, z_max=2.0)


def test_team_wider_than_the_view_is_brought_into_view():
    """The team spans about 6.4 m; from 2 m the camera sees about 5.7 x 4.3 m. The policy climbs until every
    robot is in view, and the estimate converges on the truth."""
    data = load_scenario("waypoints").model_dump()
    data.update(robots=25, duration=10.0, estimator="camera", seed=1)
    data["start"].update(kind="grid", spacing=1.6, jitter=0.05, center=(0.0, 0.0))
    data["trajectory"] = {"kind": "waypoints", "points": [(0.0, 0.0, 0.0, 5.5, 5.0)], "hold": 10.0}
    data["aerial"].update(start=(0.0, 0.0, 2.0), z_des=2.0)
    data["metrics"]["settle"] = 7.0
    sc = parse_scenario(data, "wide team")
    assert sc.perception.altitude.mode == "auto"
    res = Simulation(sc).run()
    seen, z = res.arrays["n_seen"], res.arrays["aerial"][:, 2]
    assert seen[1] < 25  # at the start part of the team is out of view
    t = res.arrays["t"]
    late = t >= 7.0
    assert (seen[late] == 25).all()
    assert z[late].min() > 4.0 and z[0] == pytest.approx(2.0)
    rms = res.summary["estimation"]["rms"]
    assert rms["mu"] < 0.01 and rms["s1"] < 0.05 and rms["s2"] < 0.05
