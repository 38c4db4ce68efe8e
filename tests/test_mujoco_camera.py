"""The aerial camera's frames drawn by MuJoCo's offscreen renderer (docs/physics.md, "Camera images")."""

from __future__ import annotations

import numpy as np
import pytest

import skyherd.world.physics  # noqa: F401  (chooses MUJOCO_GL before MuJoCo is imported)

try:
    import mujoco  # noqa: F401
except Exception as err:  # noqa: BLE001  ImportError, or an OpenGL backend named by MUJOCO_GL that is missing
    pytest.skip(
        f"MuJoCo is not importable here: {err!r} (the mujoco backend needs skyherd[physics])",
        allow_module_level=True,
    )
pytest.importorskip("cv2", reason="the camera estimator needs OpenCV (skyherd[camera])")

from skyherd.aerial.perception.camera import CameraConfig, camera_pose
from skyherd.aerial.perception.markers import MarkerConfig, MarkerRenderer, SensorConfig, detect
from skyherd.errors import ScenarioError
from skyherd.model.diffdrive import SCARAB
from skyherd.sim.scenario import load_scenario, parse_scenario
from skyherd.world.physics import MujocoWorld
from skyherd.world.physics.camera import (
    MujocoMarkerRenderer,
    RenderError,
    attach_renderer,
    offscreen_available,
)

_OK, _WHY = offscreen_available()
needs_gl = pytest.mark.skipif(
    not _OK,
    reason=f"{_WHY}; install Debian's libegl1 libegl-mesa0 libgl1-mesa-dri (EGL) or libosmesa6 (OSMesa)",
)


def _team(n_side: int = 4, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * 0.8 - 0.4 * (n_side - 1)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + rng.uniform(-0.1, 0.1, (n_side * n_side, 2))
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(xy))])


def _match(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For each point of a, the distance to the nearest point of b."""
    return np.linalg.norm(a[:, None] - b[None], axis=2).min(axis=1)


@needs_gl
@pytest.mark.parametrize(
    "cx,cy,yaw,tilt", [(None, None, 0.0, (0.0, 0.0)), (300.0, 250.0, 0.7, (0.05, -0.03))]
)
def test_rendered_markers_land_where_the_pinhole_model_puts_them(cx, cy, yaw, tilt) -> None:
    world = MujocoWorld(_team(), SCARAB)
    cam = CameraConfig(cx=cx, cy=cy)
    markers, sensor = MarkerConfig(), SensorConfig()
    mj = MujocoMarkerRenderer(world, cam, markers, sensor, np.random.default_rng(1))
    synthetic = MarkerRenderer(cam, markers, sensor, np.random.default_rng(1))
    pose = camera_pose(cam, (0.2, -0.1, 3.0), yaw, tilt=tilt)
    frame = mj.render(pose).copy()
    assert frame.shape == (2, cam.height, cam.width) and frame.dtype == np.uint8
    reference = synthetic.render(pose, world.poses()[:, :2], world.heading)
    for plane in (0, 1):
        got, want = detect(frame[plane], sensor.level), detect(reference[plane], sensor.level)
        assert got.count == want.count == world.n
        assert _match(got.uv, want.uv).max() < 0.5  # pixels
    # the floor and the chassis are neither red nor green: the planes are background plus noise there
    assert abs(np.median(frame[0]) - sensor.background) <= 1
    mj.close()


@needs_gl
def test_camera_estimator_runs_on_rendered_frames() -> None:
    sc = load_scenario("waypoints").model_dump()
    sc.update(backend="mujoco", estimator="camera", duration=0.1)
    sc["physics"]["render_camera"] = True
    from skyherd.sim.simulator import Simulation

    sim = Simulation(parse_scenario(sc, "test"))
    assert isinstance(sim.estimator.renderer, MujocoMarkerRenderer)
    result = sim.run()
    assert result.arrays["n_seen"].max() == 4
    est, truth = result.arrays["a_est"][-1], result.arrays["a"][-1]
    assert np.all(np.isfinite(est))
    assert np.linalg.norm(est[:2] - truth[:2]) < 0.05


def test_render_camera_needs_the_mujoco_backend_and_the_camera() -> None:
    data = load_scenario("waypoints").model_dump()
    data["physics"]["render_camera"] = True
    with pytest.raises(ScenarioError, match="render_camera"):
        parse_scenario(data, "test")
    data["backend"] = "mujoco"
    with pytest.raises(ScenarioError, match='estimator = "camera"'):
        parse_scenario(data, "test")


def test_attach_renderer_refuses_an_estimator_without_frames() -> None:
    from skyherd.aerial.estimator import TruthEstimator

    world = MujocoWorld(_team(2), SCARAB)
    with pytest.raises(RenderError, match="camera estimator"):
        attach_renderer(TruthEstimator(), world)
