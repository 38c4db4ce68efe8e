"""The camera model, the marker renderer and detector, and the camera estimator's geometry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("cv2")

from skyherd.abstraction.ellipse import abstract_error
from skyherd.abstraction.phi import abstract_state
from skyherd.aerial.estimator import Observation
from skyherd.aerial.perception.camera import (
    CameraConfig,
    CameraError,
    back_project,
    camera_pose,
    in_image,
    project,
)
from skyherd.aerial.perception.estimators import CameraEstimator
from skyherd.aerial.perception.filter import FilterConfig
from skyherd.aerial.perception.markers import MarkerConfig, MarkerRenderer, SensorConfig, detect
from skyherd.aerial.perception.pose import PoseErrorConfig
from skyherd.errors import ScenarioError
from skyherd.sim.scenario import load_scenario, parse_scenario

L = 0.05


def cameras():
    return st.builds(
        CameraConfig,
        width=st.integers(64, 1280),
        height=st.integers(64, 960),
        fx=st.floats(80, 2000),
        fy=st.floats(80, 2000),
        mount_offset=st.tuples(*(st.floats(-0.3, 0.3),) * 3),
        mount_rpy=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-np.pi, np.pi)),
    )


@settings(max_examples=60, deadline=None)
@given(
    cam=cameras(),
    z=st.floats(1.0, 20.0),
    yaw=st.floats(-np.pi, np.pi),
    plane=st.floats(0.0, 0.5),
    xy=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
    seed=st.integers(0, 2**31),
)
def test_pixel_to_plane_and_back(cam, z, yaw, plane, xy, seed):
    """Pixels back-projected onto a plane and projected again land where they started."""
    pose = camera_pose(cam, (xy[0], xy[1], z + plane), yaw)
    rng = np.random.default_rng(seed)
    uv = np.vstack([cam.principal, rng.uniform([0, 0], [cam.width - 1, cam.height - 1], size=(50, 2))])
    pts, ok = back_project(cam, pose, uv, plane)
    assert ok[0]  # the optical axis (at most 60 degrees from straight down) always meets the plane
    # a tilted wide-angle camera sees the horizon: exactly the rays that do not point down miss the plane
    cx, cy = cam.principal
    rays = np.column_stack([(uv[:, 0] - cx) / cam.fx, (uv[:, 1] - cy) / cam.fy, np.ones(len(uv))]) @ pose.R.T
    np.testing.assert_array_equal(ok, rays[:, 2] < 0)
    uv, pts = uv[ok], pts[ok]
    uv2, front = project(cam, pose, np.column_stack([pts, np.full(len(pts), plane)]))
    assert front.all()
    np.testing.assert_allclose(uv2, uv, atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(z=st.floats(1.0, 15.0), yaw=st.floats(-np.pi, np.pi), seed=st.integers(0, 2**31))
def test_ground_to_pixel_and_back(z, yaw, seed):
    """Points on the ground projected into a straight-down camera and back-projected are recovered."""
    cam = CameraConfig(fx=250.0, fy=260.0, cx=300.0, cy=250.0, mount_offset=(0.05, -0.02, -0.1))
    pose = camera_pose(cam, (1.0, -2.0, z), yaw)
    rng = np.random.default_rng(seed)
    ground = pose.c[:2] + rng.uniform(-0.5 * z, 0.5 * z, size=(40, 2))
    uv, front = project(cam, pose, np.column_stack([ground, np.zeros(40)]))
    assert front.all()
    back, ok = back_project(cam, pose, uv, 0.0)
    assert ok.all()
    np.testing.assert_allclose(back, ground, atol=1e-9 * max(1.0, z))


def test_rays_that_miss_the_plane_are_reported():
    cam = CameraConfig()
    pose = camera_pose(cam, (0.0, 0.0, 2.0), 0.0)
    pts, ok = back_project(cam, pose, [[cam.width / 2, cam.height / 2]], plane_z=3.0)  # plane above camera
    assert not ok[0] and np.isnan(pts[0]).all()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"fx": 0.0}, "fx"),
        ({"fy": -3.0}, "fy"),
        ({"fx": float("nan")}, "fx"),
        ({"cx": 700.0}, "cx"),
        ({"cy": -5.0}, "cy"),
        ({"width": 8}, "too small"),
        ({"width": 640.5}, "whole pixels"),
        ({"mount_rpy": (np.radians(70), 0.0, 0.0)}, "tilts 70 degrees"),
    ],
)
def test_bad_camera_parameters_rejected(kwargs, words):
    with pytest.raises(CameraError, match=words):
        CameraConfig(**kwargs)


def test_bad_camera_parameters_in_a_scenario_name_the_field():
    data = load_scenario("waypoints").model_dump()
    data["perception"]["camera"]["cx"] = 1000.0
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, "bad.toml")
    msg = str(err.value)
    assert "bad.toml: perception.camera" in msg and "principal point outside the image" in msg
    data = load_scenario("waypoints").model_dump()
    data["perception"]["camera"]["fx"] = 0
    with pytest.raises(ScenarioError, match=r"perception\.camera\.fx"):
        parse_scenario(data, "bad.toml")
    data = load_scenario("waypoints").model_dump()
    data["perception"]["sensor"]["threshold"] = 250.0
    with pytest.raises(ScenarioError, match=r"perception\.sensor.*threshold"):
        parse_scenario(data, "bad.toml")


def _team(n: int, seed: int, spread: float = 1.5, aspect: float = 1.5):
    """A jittered grid, ``aspect`` times wider along x than along y (so theta is well defined)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    axle = (np.column_stack([idx % side, idx // side]) - (side - 1) / 2) * spread / side * 2
    axle *= [1.0, 1.0 / aspect]
    axle = axle + rng.uniform(-0.05, 0.05, axle.shape)
    th = rng.uniform(-np.pi, np.pi, n)
    heading = np.column_stack([np.cos(th), np.sin(th)])
    return axle + L * heading, heading


def test_detected_centroids_are_sub_pixel():
    cam, markers, sensor = CameraConfig(), MarkerConfig(), SensorConfig()
    renderer = MarkerRenderer(cam, markers, sensor, np.random.default_rng(0))
    q, heading = _team(16, 1)
    axle = q - L * heading
    pose = camera_pose(cam, (0.1, -0.2, 2.5), 0.4)
    frame = renderer.render(pose, axle, heading)
    blobs = detect(frame[0], sensor.level)
    truth, _ = project(cam, pose, np.column_stack([axle, np.full(16, markers.height)]))
    assert blobs.count == 16 and not blobs.cut.any()
    pair = np.linalg.norm(blobs.uv[:, None] - truth[None], axis=2).argmin(axis=1)
    err = blobs.uv - truth[pair]
    assert len(set(pair.tolist())) == 16
    # OpenCV anti-aliases polygon edges along x only, so y carries about 0.1 px of quantisation
    assert np.abs(err).max() < 0.4 and np.sqrt(np.mean(err**2)) < 0.15
    assert np.abs(err.mean(axis=0)).max() < 0.1


def _estimator(noise: bool = False, **cam) -> CameraEstimator:
    sensor = SensorConfig() if noise else SensorConfig(noise=0.0)
    pose_err = PoseErrorConfig() if noise else PoseErrorConfig(0, 0, 0, 0, 0)
    return CameraEstimator(
        CameraConfig(**cam),
        MarkerConfig(),
        sensor,
        pose_err,
        L,
        np.random.default_rng(3),
        FilterConfig(kind="none"),
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_estimate_is_invariant_to_the_aerial_robots_yaw(seed):
    """The abstract state is computed in the aerial robot's frame and moved to the world's: turning the
    aerial robot turns the image, not the estimate."""
    q, heading = _team(25, seed)
    truth = abstract_state(q)
    aerial = np.array([truth[0] + 0.2, truth[1] - 0.1, 3.6])
    out = []
    for yaw in (0.0, 0.7, 2.0, -2.6):
        est = _estimator().estimate(Observation(0.0, q, aerial, heading=heading, aerial_yaw=yaw))
        assert est.n_seen == 25
        out.append(est.a)
        err = abstract_error(est.a, truth)
        assert np.hypot(err[0], err[1]) < 0.003 and abs(err[2]) < 0.01 and np.abs(err[3:]).max() < 0.01
    for a in out[1:]:
        e = abstract_error(a, out[0])
        assert np.hypot(e[0], e[1]) < 0.003 and abs(e[2]) < 0.01 and np.abs(e[3:]).max() < 0.01


def test_the_offset_L_is_corrected_from_the_nose_marker():
    """All robots facing +x: without the nose the mean would sit L behind the reference points."""
    q, _ = _team(16, 4)
    heading = np.tile([1.0, 0.0], (16, 1))
    truth = abstract_state(q)
    est = _estimator().estimate(Observation(0.0, q, np.array([truth[0], truth[1], 3.0]), heading=heading))
    assert abs(est.a[0] - truth[0]) < 0.002 < 0.5 * L


def test_robots_out_of_view_are_reported():
    q, heading = _team(25, 2, spread=3.0)
    cam = CameraConfig()
    aerial = np.array([1.5, 0.0, 2.0])  # off to one side and low: part of the team is outside the view
    est = _estimator()
    e = est.estimate(Observation(0.0, q, aerial, heading=heading))
    pose = camera_pose(cam, aerial, 0.0)
    axle = q - L * heading
    uv, front = project(cam, pose, np.column_stack([axle, np.full(25, MarkerConfig().height)]))
    r_px = MarkerConfig().centre_radius * cam.fx / (aerial[2] - MarkerConfig().height)
    fully_in = (front & in_image(cam, uv, margin=r_px + 1.5)).sum()
    partly_in = (front & in_image(cam, uv, margin=-(r_px + 1.5))).sum()
    assert 3 <= e.n_seen < 25
    assert fully_in <= e.n_seen <= partly_in
    assert e.n_seen + est.n_cut <= partly_in  # a cut marker is dropped, never averaged in


def test_touching_markers_count_as_two_robots():
    q, heading = _team(9, 5, spread=1.2)
    r = MarkerConfig().centre_radius
    heading[1] = heading[0]
    q[1] = q[0] + [2 * r + 0.002, 0.0]  # centre discs 2 mm apart: one blob at this resolution
    est = _estimator()
    e = est.estimate(Observation(0.0, q, np.array([0.0, 0.0, 2.5]), heading=heading))
    rep = est.last
    assert rep.centres.count == 8
    assert e.n_seen == 9 and rep.points.n_merged == 2
    truth = abstract_state(q)
    # the merged pair is counted at its axle centroid: a bias of at most L on 2 of the 9 robots
    assert np.hypot(*(e.a[:2] - truth[:2])) < L * 2 / 9 + 0.002


def test_nothing_seen_gives_no_estimate():
    q, heading = _team(9, 6)
    est = _estimator()
    e = est.estimate(Observation(0.0, q, np.array([40.0, 40.0, 2.0]), heading=heading))
    assert e.n_seen == 0 and np.isnan(e.a).all()


def test_camera_needs_headings():
    from skyherd.errors import SkyherdError

    q, _ = _team(9, 6)
    with pytest.raises(SkyherdError, match="headings"):
        _estimator().estimate(Observation(0.0, q, np.array([0.0, 0.0, 2.0])))


def test_camera_bench_reports_rate_and_error():
    from skyherd.sim.bench import bench_camera

    r = bench_camera(min_time=0.0, min_frames=15)
    assert r["frames"] == 15 and r["fps"] > 0 and r["n_seen_min"] == 25
    assert r["rms"]["mu"] < 0.01 and r["rms"]["theta"] < 0.02 and max(r["rms"]["s1"], r["rms"]["s2"]) < 0.02


def test_table2_scenario_is_the_papers_experiment():
    from skyherd.sim.reproduce import matches_table2, table2_scenario

    sc = table2_scenario()
    assert sc.robots == 4 and sc.robot.v_min == 0.03 and sc.estimator == "camera"
    assert sc.aerial.z_des == 1.5 and sc.aerial.start[2] == 1.5 and sc.perception.altitude.mode == "fixed"
    assert [tuple(p) for p in sc.trajectory.points] == [
        (1.0, 1.0, 0.5, 1.0, 0.5),
        (1.0, -1.0, -0.5, 0.5, 1.0),
    ]
    paper = {"xy": 0.001, "theta": 0.008, "shape": 0.017}
    assert matches_table2({"mse": {"xy": 0.0014, "theta": 0.0, "shape": 0.0}, "paper": paper})
    assert not matches_table2({"mse": {"xy": 0.0016, "theta": 0.0, "shape": 0.0}, "paper": paper})
