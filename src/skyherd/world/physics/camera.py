"""The aerial robot's camera image rendered by MuJoCo's offscreen renderer, in place of the synthetic one.

``MujocoMarkerRenderer`` has the interface of the perception's ``MarkerRenderer``
(``render(pose, axle, heading) -> (2, height, width) uint8``: a centre plane and a nose plane), so the
camera estimator runs unchanged on it; but the picture is the physics scene itself, drawn by OpenGL from
the camera pose: the robots' real bodies, their red centre and green nose discs (placed as the
``MarkerConfig`` says), occlusion and anti-aliased edges. The two planes are the discs' colour
saturation, ``background + contrast x (R - max(G, B))`` and likewise for green, plus the sensor's
Gaussian noise. ``axle`` and ``heading`` are not used: the scene holds the true poses already.

Rendering needs an OpenGL context without a display: EGL (Debian: ``libegl1``, ``libegl-mesa0``, and
``libgl1-mesa-dri`` for the software rasteriser) or OSMesa (``libosmesa6``). ``MUJOCO_GL`` picks one; if it
is unset and there is no display, ``skyherd`` chooses EGL, then OSMesa, whichever library is present.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from skyherd.errors import RenderError
from skyherd.world.physics.scarab import MARKER_HALF

if TYPE_CHECKING:
    from skyherd.world.physics.world import MujocoWorld

_FLIP = np.diag([1.0, -1.0, -1.0])
"""From a camera pose's axes (image x, image y, optical axis) to MuJoCo's (right, up, backwards)."""


_PROBE = (
    "import skyherd.world.physics, mujoco\nctx = mujoco.GLContext(16, 16); ctx.make_current(); ctx.free()\n"
)


def _gl_name() -> str:
    return os.environ.get("MUJOCO_GL", "")


def _needs_display() -> bool:
    """GLFW (MuJoCo's default) opens a window: without a display it aborts the process, so never try."""
    return _gl_name().lower() in ("", "glfw", "enable", "enabled", "on", "true", "1") and not os.environ.get(
        "DISPLAY"
    )


@functools.cache
def offscreen_available() -> tuple[bool, str]:
    """Whether an offscreen OpenGL context can be made here, and if not, why (for skipping tests).

    Tried once, in a child process: a broken OpenGL stack can abort the process that tries it.
    """
    if _needs_display():
        return (
            False,
            f"MUJOCO_GL={_gl_name()!r} (GLFW) needs a display and there is none, and no EGL "
            "or OSMesa library was found to use instead",
        )
    run = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, timeout=120, check=False
    )
    last = (run.stderr.strip().splitlines() or ["(no message)"])[-1]
    return (
        run.returncode == 0,
        "" if run.returncode == 0 else f"no offscreen OpenGL context (MUJOCO_GL={_gl_name()!r}): {last}",
    )


class MujocoMarkerRenderer:
    """Draws the camera frame of the physics scene; see the module docstring.

    ``camera``, ``markers`` and ``sensor`` are the perception's ``CameraConfig``, ``MarkerConfig`` and
    ``SensorConfig``; the renderer sets the MuJoCo camera's intrinsics and the marker discs from them.
    """

    def __init__(
        self, world: MujocoWorld, camera: Any, markers: Any, sensor: Any, rng: np.random.Generator
    ) -> None:
        mj = world._mj
        self.world, self.camera, self.markers, self.sensor, self.rng = world, camera, markers, sensor, rng
        m = world.model
        self._cam = mj.mj_name2id(m, mj.mjtObj.mjOBJ_CAMERA, "down")
        w, h = int(camera.width), int(camera.height)
        cx, cy = camera.principal
        m.cam_resolution[self._cam] = (w, h)
        m.cam_sensorsize[self._cam] = (w, h)  # one unit per pixel: the intrinsics below are in pixels
        # principal point offset from the image centre; MuJoCo's sign runs opposite to the pixel axes
        m.cam_intrinsic[self._cam] = (camera.fx, camera.fy, -(cx - (w - 1) / 2), -(cy - (h - 1) / 2))
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), w)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), h)
        n = world.n
        ids_c = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, f"marker_c{i}") for i in range(n)]
        ids_n = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, f"marker_n{i}") for i in range(n)]
        z = float(markers.height) - MARKER_HALF
        if z <= 0:
            raise RenderError(f"markers.height ({markers.height} m) must be above the floor to be rendered")
        for ids, radius, ahead in (
            (ids_c, markers.centre_radius, 0.0),
            (ids_n, markers.nose_radius, markers.nose_distance),
        ):
            m.geom_size[ids, 0] = radius
            m.geom_rbound[ids] = float(np.hypot(radius, MARKER_HALF))
            m.geom_pos[ids] = (ahead, 0.0, z)
        if _needs_display():
            raise RenderError(
                "MuJoCo's offscreen renderer needs EGL or OSMesa when there is no display: install "
                "libegl1 libegl-mesa0 libgl1-mesa-dri (or libosmesa6) and set MUJOCO_GL=egl (or osmesa)"
            )
        try:
            self._renderer = mj.Renderer(m, h, w)
        except Exception as err:  # noqa: BLE001 - the GL stack reports failures in many ways
            raise RenderError(
                f"MuJoCo's offscreen renderer cannot start (MUJOCO_GL={_gl_name()!r}): {err}; "
                "install EGL (libegl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa (libosmesa6)"
            ) from None
        self._frame = np.empty((2, h, w), dtype=np.uint8)

    def rgb(self, pose: Any) -> NDArray[np.uint8]:
        """The colour image (height, width, 3) seen from ``pose`` (a perception ``CameraPose`` in {W})."""
        mj, m, d = self.world._mj, self.world.model, self.world.data
        mj.mj_kinematics(m, d)  # geoms where the bodies are now
        d.cam_xpos[self._cam] = np.asarray(pose.c, dtype=float)
        d.cam_xmat[self._cam] = (np.asarray(pose.R, dtype=float) @ _FLIP).ravel()
        self._renderer.update_scene(d, camera=self._cam)
        image: NDArray[np.uint8] = self._renderer.render()
        return image

    def render(self, pose: Any, axle: Any = None, heading: Any = None) -> NDArray[np.uint8]:
        """The two planes (2, height, width) the marker detector reads; reused by the next call."""
        img = self.rgb(pose).astype(np.int16)
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        red = np.clip(r - np.maximum(g, b), 0, 255)
        green = np.clip(g - np.maximum(r, b), 0, 255)
        s = self.sensor
        for plane, sat in enumerate((red, green)):
            level = s.background + (s.contrast / 255.0) * sat
            if s.noise > 0:
                level = level + self.rng.normal(0.0, s.noise, size=sat.shape)
            np.clip(np.rint(level), 0, 255, out=level)
            self._frame[plane] = level
        return self._frame

    def close(self) -> None:
        self._renderer.close()


def attach_renderer(estimator: Any, world: MujocoWorld) -> MujocoMarkerRenderer:
    """Make a camera estimator draw its frames with MuJoCo from ``world`` instead of synthetically."""
    needed = ("renderer", "camera", "markers", "sensor")
    if not all(hasattr(estimator, a) for a in needed):
        raise RenderError(
            "physics.render_camera needs the camera estimator (the one that renders frames); "
            f"this scenario's estimator is {type(estimator).__name__}"
        )
    rng = getattr(estimator.renderer, "rng", None) or np.random.default_rng(0)
    renderer = MujocoMarkerRenderer(world, estimator.camera, estimator.markers, estimator.sensor, rng)
    estimator.renderer = renderer
    return renderer
