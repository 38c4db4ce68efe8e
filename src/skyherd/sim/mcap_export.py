"""A recorded run as an MCAP file with ROS 2 messages, for Foxglove, Lichtblick and ``ros2 bag play``.

The file is written by the maintained libraries (``mcap``'s writer through ``mcap_ros2.writer.Writer``,
profile ``ros2``, messages CDR-encoded) with skyherd's ROS 2 interface (``skyherd.transport.ros2_topics``):
the same topic names, stock message types, frames and field mapping as the runtime's ROS 2 nodes. One
message per topic per recorded step; log time, publish time and ``header.stamp`` are the step's time t of
the run's own clock (t = 0 at the start).

==================================  =============================================  ==========================
topic                               type                                           from
==================================  =============================================  ==========================
``/<ns>/robot_<i>/odom``            ``nav_msgs/msg/Odometry``                      pose (axle), wheels
``/<ns>/robot_<i>/cmd_vel``         ``geometry_msgs/msg/TwistStamped``             wheels -> (v, omega)
``/<ns>/broadcast``                 ``sensor_msgs/msg/JointState``                 a_est, a_dot_cmd
``/<ns>/team/estimate``             ``geometry_msgs/msg/PoseWithCovarianceStamped``  a_est
``/<ns>/team/desired``              ``geometry_msgs/msg/PoseWithCovarianceStamped``  a_des
``/<ns>/team/true``                 ``geometry_msgs/msg/PoseWithCovarianceStamped``  a
``/<ns>/aerial/pose``               ``geometry_msgs/msg/PoseStamped``              aerial
``/<ns>/detections``                ``geometry_msgs/msg/PoseArray``                pose, sorted by (x, y)
==================================  =============================================  ==========================

A robot absent from a step (its per-robot rows NaN: the runtime's membership faults) has no odom or
cmd_vel message in that step and is not among the detections; a step before the aerial robot's first
broadcast (a_est NaN) has no broadcast or estimate message. Any other non-finite value is refused.

The schemas are the ``.msg`` definitions of the installed ROS 2 message packages, concatenated with their
dependencies as rosbag2 stores them (encoding ``ros2msg``): the type's own text, then for each dependency
not yet given, depth first in name order, a line of 80 '=', a line ``MSG: pkg/Name`` and its text.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
import os
import re
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyherd.errors import ConfigurationError
from skyherd.model.diffdrive import wheels_to_unicycle
from skyherd.transport.ros2_topics import (
    BROADCAST_NAMES,
    JOINT_STATE,
    ODOMETRY,
    POSE_ARRAY,
    POSE_COV_STAMPED,
    POSE_STAMPED,
    TWIST_STAMPED,
    WORLD_FRAME,
    Topics,
    base_frame,
    check_topic,
    ellipse_covariance,
    stamp_parts,
    yaw_quaternion,
)

Array = NDArray[np.float64]

REQUIRED = ("t", "pose", "a", "a_des", "a_est", "a_dot_cmd", "aerial", "wheels")
"""The arrays of trajectory.npz the export reads."""

SEPARATOR = "=" * 80
"""The line before each dependency in a ``ros2msg`` schema."""

_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
"""The type of a field at the start of a line of a .msg ("pkg/Name" in "pkg/Name[] name"), as rosbag2
reads dependencies."""

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)

_ZERO36 = [0.0] * 36
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


@dataclass(frozen=True)
class ExportReport:
    """What ``export_mcap`` wrote."""

    path: Path
    messages: dict[str, int]
    """Messages per topic (every topic of the interface that the run fills, zero counts included)."""
    types: dict[str, str]
    """The ROS 2 type of each topic."""
    steps: int
    """Recorded steps exported (after ``record_every``)."""
    t_start: float
    t_end: float
    """The time span of the messages, s (the run's clock)."""
    bytes: int
    """Size of the file."""

    @property
    def total(self) -> int:
        return sum(self.messages.values())


# --------------------------------------------------------------------------------------------------------
# message definitions


def _share_dirs(package: str) -> list[Path]:
    """Where ``package``'s share directory may be: the ament index (``AMENT_PREFIX_PATH``), this
    interpreter's prefixes, and the files the package's wheel installed (the ``ros-<name>`` wheels put
    ``share/<package>`` under the environment's prefix)."""
    found: list[Path] = []
    try:
        from ament_index_python.packages import get_package_share_directory

        found.append(Path(get_package_share_directory(package)))
    except (ImportError, LookupError, OSError, ValueError):
        pass
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        found.append(Path(prefix) / "share" / package)
    for dist in (f"ros-{package.replace('_', '-')}", package):
        try:
            files = importlib.metadata.distribution(dist).files or []
        except importlib.metadata.PackageNotFoundError:
            continue
        for f in files:
            if f.parts[-3:] == ("share", package, "package.xml"):
                found.append(Path(str(f.locate())).resolve().parent)
    return [p for p in dict.fromkeys(found) if p.is_dir()]


def _split_type(type_name: str) -> tuple[str, str, str]:
    """(package, "msg", Name) of ``pkg/msg/Name`` or ``pkg/Name``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3 or not all(re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", p) for p in parts):
        raise ConfigurationError(f"not a ROS 2 message type name: {type_name!r} (expected pkg/msg/Name)")
    return parts[0], parts[1], parts[2]


@functools.cache
def _msg_text(type_name: str) -> str:
    package, sub, name = _split_type(type_name)
    dirs = _share_dirs(package)
    for d in dirs:
        path = d / sub / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    where = ", ".join(str(d) for d in dirs) or f"no share/{package} directory found"
    raise ConfigurationError(
        f"no ROS 2 message definition {package}/{sub}/{name}.msg in the installed packages ({where}); "
        "the MCAP export reads the schemas from the ROS 2 message packages: install skyherd[ros2]"
    )


def _dependencies(text: str, package: str) -> list[str]:
    """The message types a .msg text's fields use, as ``pkg/Name``, in name order."""
    deps: set[str] = set()
    for m in _FIELD_TYPE.finditer(text):
        kind = m.group(1)
        if kind in _PRIMITIVES:
            continue
        deps.add(kind if "/" in kind else f"{package}/{kind}")
    return sorted(deps)


@functools.cache
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` (``pkg/msg/Name``) as rosbag2 writes it.

    Raises ``ConfigurationError`` (install skyherd[ros2]) when a definition is not installed.
    """
    seen: set[str] = set()

    def text_of(name: str, depth: int) -> str:
        if depth <= 0:
            raise ConfigurationError(f"message definition of {type_name} nests too deeply (at {name})")
        text = _msg_text(name)
        for dep in _dependencies(text, _split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                text += f"\n{SEPARATOR}\nMSG: {dep}\n" + text_of(dep, depth - 1)
        return text

    return text_of(type_name, 50)


SCHEMAS = (ODOMETRY, TWIST_STAMPED, JOINT_STATE, POSE_COV_STAMPED, POSE_STAMPED, POSE_ARRAY)
"""The message types of the export."""


def check_export_ready() -> dict[str, str]:
    """The export's schemas by type name, once the mcap libraries and the ROS 2 message definitions are
    known to be installed (``ConfigurationError`` naming the extra to install otherwise): a front end
    calls it before a long run whose arrays it will export."""
    try:
        import mcap.writer  # noqa: F401
        import mcap_ros2.writer  # noqa: F401
    except ImportError:
        raise ConfigurationError(
            "the MCAP export needs the mcap and mcap-ros2-support packages: install skyherd[mcap]"
        ) from None
    return {name: message_definition(name) for name in SCHEMAS}


# --------------------------------------------------------------------------------------------------------
# checking the arrays


def _array(arrays: Mapping[str, Any], key: str, shape: tuple[int | None, ...]) -> Array:
    if key not in arrays:
        raise ConfigurationError(f"the run's arrays have no {key!r} (needed: {', '.join(REQUIRED)})")
    try:
        arr = np.asarray(arrays[key], dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"array {key!r} is not numeric") from None
    want = "(" + ", ".join("?" if n is None else str(n) for n in shape) + ")"
    if arr.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, arr.shape, strict=True)):
        raise ConfigurationError(f"array {key!r} has shape {arr.shape}, expected {want}")
    return arr


def _finite(name: str, arr: Array, steps: NDArray[np.bool_] | None = None) -> None:
    """Every value of ``arr`` (in the rows ``steps``) finite, else an error naming the first bad step."""
    bad = ~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)
    if steps is not None:
        bad &= steps
    if bad.any():
        k = int(np.argmax(bad))
        raise ConfigurationError(f"array {name!r} has a non-finite value at step {k}: {arr[k].tolist()}")


def _present(arrays: dict[str, Array]) -> NDArray[np.bool_]:
    """(T, N) True where a robot is present: its pose and wheels finite. A robot-step wholly NaN in both
    is an absent robot; anything else non-finite is refused."""
    pose, wheels = arrays["pose"], arrays["wheels"]
    fin = np.concatenate([np.isfinite(pose), np.isfinite(wheels)], axis=2)
    nan = np.concatenate([np.isnan(pose), np.isnan(wheels)], axis=2)
    present: NDArray[np.bool_] = np.all(fin, axis=2)
    absent: NDArray[np.bool_] = np.all(nan, axis=2)
    bad = ~(present | absent)
    if bad.any():
        k, i = (int(x) for x in np.argwhere(bad)[0])
        raise ConfigurationError(
            f"robot {i} at step {k} has non-finite values that are not an absent robot's NaN row: "
            f"pose {pose[k, i].tolist()}, wheels {wheels[k, i].tolist()}"
        )
    return present


def check_arrays(arrays: Mapping[str, Any]) -> dict[str, Array]:
    """The arrays the export reads, as float arrays of matching shapes and admissible values; raises
    ``ConfigurationError`` naming the array and the problem."""
    t = _array(arrays, "t", (None,))
    n_steps = t.shape[0]
    if n_steps == 0:
        raise ConfigurationError("the run recorded no steps: nothing to export")
    pose = _array(arrays, "pose", (n_steps, None, 3))
    n = pose.shape[1]
    out = {
        "t": t,
        "pose": pose,
        "wheels": _array(arrays, "wheels", (n_steps, n, 2)),
        "aerial": _array(arrays, "aerial", (n_steps, 3)),
        **{key: _array(arrays, key, (n_steps, 5)) for key in ("a", "a_des", "a_est", "a_dot_cmd")},
    }
    _finite("t", t)
    if (t < 0).any() or (np.diff(t) < 0).any():
        raise ConfigurationError("array 't' must be non-negative and non-decreasing (the run's clock)")
    for key in ("a", "a_des", "aerial"):
        _finite(key, out[key])
    a_est = out["a_est"]
    estimated = np.isfinite(a_est).all(axis=1)
    unset = np.isnan(a_est).all(axis=1)
    _finite("a_est", a_est, ~unset)
    _finite("a_dot_cmd", out["a_dot_cmd"], estimated)
    return out


# --------------------------------------------------------------------------------------------------------
# the messages


def _header(sec: int, nanosec: int, frame: str) -> dict[str, Any]:
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame}


def _pose(x: float, y: float, z: float, yaw: float | None) -> dict[str, Any]:
    if yaw is None:
        orientation = dict(_IDENTITY)
    else:
        qx, qy, qz, qw = yaw_quaternion(yaw)
        orientation = {"x": qx, "y": qy, "z": qz, "w": qw}
    return {"position": {"x": x, "y": y, "z": z}, "orientation": orientation}


def _twist(v: float, omega: float) -> dict[str, Any]:
    return {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": omega}}


def _ellipse(header: dict[str, Any], a: list[float]) -> dict[str, Any]:
    return {
        "header": header,
        "pose": {"pose": _pose(a[0], a[1], 0.0, a[2]), "covariance": ellipse_covariance(a)},
    }


def export_mcap(
    arrays: Mapping[str, Any],
    out_path: str | os.PathLike[str],
    *,
    namespace: str = "skyherd",
    wheel_base: float,
    record_every: int = 1,
    progress: Callable[[int], None] | None = None,
    metadata: Mapping[str, str] | None = None,
) -> ExportReport:
    """Write a run's arrays (trajectory.npz's) to ``out_path`` as MCAP with ROS 2 messages (module doc).

    ``wheel_base`` (m) turns the wheel speeds into (v, omega); ``record_every`` keeps every K-th recorded
    step; ``progress`` is called with 1 after each exported step; ``metadata`` goes into the file's
    ``skyherd`` metadata record beside the export's own keys (namespace, wheel_base, record_every).
    Raises ``ConfigurationError`` for arrays of the wrong shape or with non-finite values (other than an
    absent robot's NaN rows and the NaN broadcast before the first one), and when the mcap libraries or
    the ROS 2 message definitions are not installed.
    """
    if not (isinstance(record_every, int) and record_every >= 1):
        raise ConfigurationError(f"record_every must be a whole number >= 1, got {record_every!r}")
    if not (math.isfinite(wheel_base) and wheel_base > 0):
        raise ConfigurationError(f"the wheel base must be a positive length in m, got {wheel_base!r}")
    definitions = check_export_ready()
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    topics = Topics(namespace)
    truth_topic = check_topic(f"/{topics.namespace}/team/true")
    data = check_arrays(arrays)
    keep = np.arange(0, data["t"].shape[0], record_every)
    present = _present(data)[keep]
    data = {k: v[keep] for k, v in data.items()}
    n = data["pose"].shape[1]
    estimated: list[bool] = np.all(np.isfinite(data["a_est"]), axis=1).tolist()

    # per-step values as Python floats, computed once for the whole run
    v, omega = wheels_to_unicycle(data["wheels"][..., 0], data["wheels"][..., 1], wheel_base)
    t_list = data["t"].tolist()
    pose_l, v_l, w_l = data["pose"].tolist(), v.tolist(), omega.tolist()
    a_l, a_des_l, a_est_l = data["a"].tolist(), data["a_des"].tolist(), data["a_est"].tolist()
    a_dot_l, aerial_l = data["a_dot_cmd"].tolist(), data["aerial"].tolist()
    present_l = present.tolist()
    detections = []  # each step's present robots' poses, sorted by x then y (no ids: anonymity)
    for k, p in enumerate(data["pose"]):
        seen = p[present[k]]
        detections.append(seen[np.lexsort((seen[:, 1], seen[:, 0]))])

    types: dict[str, str] = {}
    for i in range(n):
        types[topics.odom(i)] = ODOMETRY
        types[topics.cmd_vel(i)] = TWIST_STAMPED
    types |= {
        topics.broadcast: JOINT_STATE,
        topics.estimate: POSE_COV_STAMPED,
        topics.desired: POSE_COV_STAMPED,
        truth_topic: POSE_COV_STAMPED,
        topics.aerial_pose: POSE_STAMPED,
        topics.detections: POSE_ARRAY,
    }
    counts = dict.fromkeys(types, 0)
    meta = {
        "namespace": topics.namespace,
        "wheel_base": repr(float(wheel_base)),
        "record_every": str(record_every),
        "clock": "the run's own time t, s from the start (log, publish and header stamps)",
        **{str(k): str(val) for k, val in (metadata or {}).items()},
    }

    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".part")
    try:
        with part.open("wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD)
            schemas = {name: writer.register_msgdef(name, text) for name, text in definitions.items()}

            def put(topic: str, message: dict[str, Any], ns: int) -> None:
                writer.write_message(
                    topic,
                    schemas[types[topic]],
                    message,
                    log_time=ns,
                    publish_time=ns,
                    sequence=counts[topic],
                )
                counts[topic] += 1

            for k, t in enumerate(t_list):
                sec, nanosec = stamp_parts(t)
                ns = sec * 1_000_000_000 + nanosec
                world = _header(sec, nanosec, WORLD_FRAME)
                for i in range(n):
                    if not present_l[k][i]:
                        continue
                    x, y, yaw = pose_l[k][i]
                    twist = _twist(v_l[k][i], w_l[k][i])
                    put(
                        topics.odom(i),
                        {
                            "header": world,
                            "child_frame_id": base_frame(i),
                            "pose": {"pose": _pose(x, y, 0.0, yaw), "covariance": _ZERO36},
                            "twist": {"twist": twist, "covariance": _ZERO36},
                        },
                        ns,
                    )
                    put(
                        topics.cmd_vel(i),
                        {"header": _header(sec, nanosec, base_frame(i)), "twist": twist},
                        ns,
                    )
                if estimated[k]:
                    put(
                        topics.broadcast,
                        {
                            "header": world,
                            "name": list(BROADCAST_NAMES),
                            "position": a_est_l[k],
                            "velocity": a_dot_l[k],
                            "effort": [],
                        },
                        ns,
                    )
                    put(topics.estimate, _ellipse(world, a_est_l[k]), ns)
                put(topics.desired, _ellipse(world, a_des_l[k]), ns)
                put(truth_topic, _ellipse(world, a_l[k]), ns)
                ax, ay, az = aerial_l[k]
                put(topics.aerial_pose, {"header": world, "pose": _pose(ax, ay, az, None)}, ns)
                seen = detections[k].tolist()
                put(
                    topics.detections,
                    {"header": world, "poses": [_pose(x, y, 0.0, yaw) for x, y, yaw in seen]},
                    ns,
                )
                if progress is not None:
                    progress(1)
            writer.add_metadata("skyherd", meta)
            writer.finish()  # type: ignore[no-untyped-call]
        part.replace(out)
    finally:
        part.unlink(missing_ok=True)
    return ExportReport(
        path=out,
        messages=counts,
        types=types,
        steps=len(t_list),
        t_start=t_list[0],
        t_end=t_list[-1],
        bytes=out.stat().st_size,
    )
