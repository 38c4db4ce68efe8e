"""Scenarios: everything a run needs, from a TOML file or a built-in name, validated field by field.

A malformed file is reported as ``<file>: <field>: <problem>`` for every bad field, never as a traceback.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import fields
from importlib import resources
from itertools import pairwise
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from skyherd.abstraction.nullspace import AvoidanceConfig
from skyherd.aerial.controller import ControllerConfig
from skyherd.aerial.flight import FlightConfig
from skyherd.aerial.latency import Sensing
from skyherd.aerial.perception.config import PerceptionSection
from skyherd.aerial.perception.pose import AerialError
from skyherd.aerial.trajectory import Sinusoid, Trajectory, Waypoints
from skyherd.errors import ScenarioError
from skyherd.model.diffdrive import DiffDrive
from skyherd.transport.link import Link
from skyherd.world.disturbed import Actuation
from skyherd.world.physics.scarab import PhysicsConfig

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class StartConfig(_Strict):
    """Initial poses: a jittered grid (Fig. 4(a)), uniform random in a square, or explicit ``poses``
    (x, y, heading of each axle centre, one row a robot); random headings unless ``heading`` is a number."""

    kind: Literal["grid", "random", "poses"] = "grid"
    spacing: Positive = 1.0
    jitter: NonNegative = 0.05
    center: tuple[float, float] = (0.0, 0.0)
    heading: float | Literal["random"] = "random"
    poses: list[tuple[float, float, float]] | None = None

    @model_validator(mode="after")
    def _poses(self) -> StartConfig:
        if self.kind == "poses":
            if not self.poses:
                raise ScenarioError("kind = 'poses' needs a list `poses` of [x, y, heading] rows")
            bad = [i for i, p in enumerate(self.poses) if not all(math.isfinite(v) for v in p)]
            if bad:
                raise ScenarioError(f"poses of robots {bad} are not finite numbers (NaN or infinite)")
        elif self.poses is not None:
            raise ScenarioError(f"`poses` is only read with kind = 'poses' (kind is {self.kind!r})")
        return self


def _check_shape(values: tuple[float, float], where: str) -> None:
    if min(values) <= 0:
        raise ScenarioError(f"{where} must be positive (got s1 = {values[0]}, s2 = {values[1]})")


class SinusoidSection(_Strict):
    kind: Literal["sinusoid"]
    speed: float = 0.1
    wavelength: Positive = 10.0
    amplitude: float = 1.0
    s1: float = 1.5
    s2: float = 1.0
    x0: float = 0.0

    @model_validator(mode="after")
    def _shape(self) -> SinusoidSection:
        _check_shape((self.s1, self.s2), "the shape variances s1, s2")
        return self

    def build(self) -> Trajectory:
        return Sinusoid(**self.model_dump(exclude={"kind"}))


class WaypointsSection(_Strict):
    kind: Literal["waypoints"]
    points: list[tuple[float, float, float, float, float]] = Field(min_length=1)
    hold: Positive = 40.0

    @field_validator("points")
    @classmethod
    def _shapes(cls, pts: list[tuple[float, ...]]) -> list[tuple[float, ...]]:
        for i, p in enumerate(pts):
            _check_shape((p[3], p[4]), f"way-point {i}: s1, s2 (the 4th and 5th numbers)")
        return pts

    def build(self) -> Trajectory:
        return Waypoints(points=tuple(self.points), hold=self.hold)


class KeyframesSection(_Strict):
    """Key abstract states (t, mu_x, mu_y, theta, s1, s2), eased between (``skyherd.aerial.keyframes``).

    With ``shape_unit = "admissible"``, s1 and s2 are in units of the admissible minimum s_min of the
    scenario's team (``skyherd.aerial.admissible``): a key with s1 = s2 = 1.2 is a circle 1.2 times the
    smallest the team can fill, whatever N.
    """

    kind: Literal["keyframes"]
    keys: list[tuple[float, float, float, float, float, float]] = Field(min_length=1)
    shape_unit: Literal["m2", "admissible"] = "m2"

    @field_validator("keys")
    @classmethod
    def _key_shapes(cls, keys: list[tuple[float, ...]]) -> list[tuple[float, ...]]:
        for i, k in enumerate(keys):
            _check_shape((k[4], k[5]), f"key {i}: s1, s2 (the 5th and 6th numbers)")
        times = [k[0] for k in keys]
        if any(b <= a for a, b in pairwise(times)):
            raise ScenarioError(f"key times must increase, got {times}")
        return keys

    def build(self, unit: float = 1.0) -> Trajectory:
        from skyherd.aerial.keyframes import Keyframes

        return Keyframes(tuple((k[0], k[1], k[2], k[3], k[4] * unit, k[5] * unit) for k in self.keys))


class _Obstacle(_Strict):
    """One ``[[obstacles]]`` entry (``skyherd.model.obstacles``); positions in the world frame, m."""


class PolygonObstacle(_Obstacle):
    """A polygon, convex or not: its vertices in order (at least 3; the boundary must not cross itself)."""

    kind: Literal["polygon"]
    points: list[tuple[float, float]] = Field(min_length=3)

    @model_validator(mode="after")
    def _valid(self) -> PolygonObstacle:
        import shapely

        poly = shapely.Polygon(self.points)
        if not poly.is_valid or poly.area <= 0:
            raise ScenarioError(f"points do not make a simple polygon ({shapely.is_valid_reason(poly)})")
        return self


class DiscObstacle(_Obstacle):
    kind: Literal["disc"]
    center: tuple[float, float]
    radius: Positive


class WallObstacle(_Obstacle):
    """A straight wall from ``start`` to ``end``; each gap is (centre along the wall from start, width)."""

    kind: Literal["wall"]
    start: tuple[float, float]
    end: tuple[float, float]
    thickness: Positive = 0.2
    gaps: list[tuple[float, Positive]] = []

    @model_validator(mode="after")
    def _valid(self) -> WallObstacle:
        from skyherd.model.obstacles import wall_pieces

        wall_pieces(self.start, self.end, self.thickness, self.gaps)
        return self


class BoxObstacle(_Obstacle):
    """The arena: everything outside [min, max] is blocked (a band of ``thickness`` drawn around it)."""

    kind: Literal["box"]
    min: tuple[float, float]
    max: tuple[float, float]
    thickness: Positive = 0.5

    @model_validator(mode="after")
    def _valid(self) -> BoxObstacle:
        if not (self.max[0] > self.min[0] and self.max[1] > self.min[1]):
            raise ScenarioError(f"max {list(self.max)} must exceed min {list(self.min)} in x and y")
        return self


class RandomDiscsObstacle(_Obstacle):
    """``count`` discs drawn from the scenario's seed: radii uniform in ``radius``, centres uniform in
    ``region`` (xmin, ymin, xmax, ymax), ``gap`` apart edge to edge and ``keep_clear`` from the start's
    robots and from the goal's ellipse."""

    kind: Literal["random_discs"]
    count: Annotated[int, Field(ge=1, le=10000)]
    radius: tuple[Positive, Positive]
    region: tuple[float, float, float, float]
    gap: NonNegative = 0.5
    keep_clear: NonNegative = 0.5

    @model_validator(mode="after")
    def _valid(self) -> RandomDiscsObstacle:
        if self.radius[1] < self.radius[0]:
            raise ScenarioError(f"radius range {list(self.radius)} must be [low, high] with low <= high")
        x0, y0, x1, y1 = self.region
        if not (x1 > x0 and y1 > y0):
            raise ScenarioError(f"region {list(self.region)} must be [xmin, ymin, xmax, ymax], min < max")
        return self


ObstacleSection = Annotated[
    PolygonObstacle | DiscObstacle | WallObstacle | BoxObstacle | RandomDiscsObstacle,
    Field(discriminator="kind"),
]


class PlanSection(_Strict):
    """``kind = "plan"``: the aerial robot plans a(t) to ``goal`` through the obstacles
    (``skyherd.aerial.planning``) and tracks it with Eq. 20, replanning when the plan becomes invalid.

    ``goal`` is (mu_x, mu_y, theta, s1, s2); s1, s2 in m^2, or in units of the admissible minimum with
    ``shape_unit = "admissible"``. ``tolerance`` is (mean, m; shape, relative).
    """

    kind: Literal["plan"]
    goal: tuple[float, float, float, float, float]
    tolerance: tuple[Positive, Positive] = (0.1, 0.1)
    shape_unit: Literal["m2", "admissible"] = "m2"
    planner: Literal["rrtconnect", "rrt", "prm"] = "rrtconnect"
    time_limit: Annotated[float, Field(gt=0, le=60)] = 2.0
    """Seconds one plan may take at most."""
    margin: NonNegative = 0.1
    """m added to every clearance the plan needs (avoidance and estimation error)."""
    speed: Annotated[float, Field(gt=0, le=1)] = 0.6
    """Fraction of the controller's speed bound the plan's fastest robot may use."""
    check_every: Positive = 5.0
    """s between checks of the rest of the plan against the observed team (replan if it became invalid)."""
    max_replans: Annotated[int, Field(ge=0, le=1000)] = 10
    rigid: bool = False
    """The rigid virtual structure baseline: shape fixed to the start's, only mu and theta planned."""
    region: tuple[float, float, float, float] | None = None
    """Where mu may go (xmin, ymin, xmax, ymax) [default: the obstacles' box, or around start and goal]."""
    s_max: Positive | None = None
    """Largest variance the plan may give an axis, m^2 [default: derived from the team, four times the
    variance of one file of its N robots at the needed separation]."""

    @model_validator(mode="after")
    def _goal(self) -> PlanSection:
        _check_shape((self.goal[3], self.goal[4]), "the goal's s1, s2 (the 4th and 5th numbers)")
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            if not (x1 > x0 and y1 > y0):
                raise ScenarioError(f"region {list(self.region)} must be [xmin, ymin, xmax, ymax]")
        return self


class DisturbancesSection(_Strict):
    """A lab instead of a vacuum (docs/disturbances.md): sensing, the broadcast link, the actuation and the
    aerial robot's own position, each off by default and seeded from the scenario's seed; and the two
    compensations."""

    sensing: Sensing = Sensing()
    """The aerial robot's measurement rate and latency (``skyherd.aerial.latency``)."""
    link: Link = Link()
    """The broadcast's latency, jitter and (burst) loss (``skyherd.transport.link``)."""
    actuation: Actuation = Actuation()
    """Motor lag, wheel radius and base errors, slip, wheel friction (``skyherd.world.disturbed``)."""
    aerial: AerialError = AerialError()
    """The aerial robot's position error and lag, in the camera's back-projection
    (``skyherd.aerial.perception.pose``)."""
    predict: bool = False
    """The aerial robot carries a late estimate forward by its own commands since it was measured."""
    extrapolate: bool = True
    """Every robot carries a late broadcast along its a_dot to the present (and stops after its timeout)."""

    @property
    def active(self) -> bool:
        return self.sensing.active or self.link.active or self.actuation.active or self.aerial.active


class AvoidanceSection(_Strict):
    """Collision avoidance in the null space of d phi (``abstraction.nullspace``); delta is top-level."""

    enabled: bool = True
    method: Literal["triads", "repulsion", "separation"] = "triads"
    """``repulsion`` is the baseline: plain pairwise repulsion, not projected on the null space;
    ``separation`` that repulsion kept only where it moves no robot towards a neighbour in danger."""
    alpha: Positive = 1.0
    """Gain of Eq. 19, 1/s."""
    lookahead: NonNegative | None = None
    """m: the triads act on pairs closer than R = 2 eps + delta + this, ahead of danger [default delta]."""
    third_radius: Positive | None = None
    """rho, m: a pair's third is chosen within it of the pair's midpoint [default 2 R]."""
    third_clearance: NonNegative = 0.02
    """m: the third must be at least R + this from both robots of the pair."""
    sensing_radius: Positive | None = None
    """m; at least what the rule needs [default: that minimum, 5 R]."""
    speed_cap: Positive = 0.1
    """Largest speed one triad gives one robot, m/s."""
    skin: NonNegative = 0.1
    """Verlet skin of the simulated neighbour sensor, m (speed only, never the result)."""
    packing_bound: bool = True
    """Raise a commanded shape below the admissible minimum for the counted N (also without avoidance)."""
    compensate: bool = False
    """The aerial robot evaluates the robots' rule on the positions it sees and subtracts d phi u^ from the
    a_dot it broadcasts, so that the team's motion realises the commanded a_dot (docs/avoidance.md)."""


class MetricsSection(_Strict):
    settle: NonNegative = 20.0
    """Seconds excluded at the start of every constant way-point (or of a continuous trajectory)."""


class Scenario(_Strict):
    """A complete, validated run description."""

    name: str = "custom"
    robots: int = 25
    duration: Positive = 200.0
    dt: Positive = 0.02
    seed: Annotated[int, Field(ge=0)] = 0
    delta: NonNegative = 0.05
    estimator: Literal["truth", "tracker", "camera"] = "truth"
    """How the aerial robot estimates a (see ``skyherd.sim.compose.build_estimator``)."""
    backend: Literal["kinematic", "mujoco"] = "kinematic"
    """Which world simulates the robots (see ``skyherd.sim.compose.build_world``)."""
    start: StartConfig = StartConfig()
    robot: DiffDrive = DiffDrive()
    controller: ControllerConfig = ControllerConfig()
    trajectory: Annotated[
        SinusoidSection | WaypointsSection | KeyframesSection | PlanSection, Field(discriminator="kind")
    ]
    obstacles: list[ObstacleSection] = []
    """``[[obstacles]]``: the static obstacles of the world (``skyherd.model.obstacles``)."""
    avoidance: AvoidanceSection = AvoidanceSection()
    aerial: FlightConfig = FlightConfig()
    metrics: MetricsSection = MetricsSection()
    perception: PerceptionSection = PerceptionSection()
    """The tracker, camera, filter and altitude policy (``skyherd.aerial.perception``)."""
    physics: PhysicsConfig = PhysicsConfig()
    disturbances: DisturbancesSection = DisturbancesSection()

    @model_validator(mode="after")
    def _physical_body(self) -> Scenario:
        """With the mujoco backend, the SCARAB body must be buildable and dt a whole number of timesteps."""
        if self.physics.render_camera and (self.backend != "mujoco" or self.estimator != "camera"):
            raise ScenarioError(
                "physics.render_camera renders the camera estimator's frames in MuJoCo: it needs "
                f'backend = "mujoco" and estimator = "camera" (got {self.backend!r}, '
                f"{self.estimator!r})"
            )
        if self.backend != "mujoco":
            return self
        try:
            self.physics.validate(self.robot)
        except ScenarioError as err:
            raise ScenarioError(str(err)) from None
        k = self.dt / self.physics.timestep
        if abs(k - round(k)) > 1e-6 * max(k, 1.0) or round(k) < 1:
            raise ScenarioError(
                f"physics.timestep ({self.physics.timestep} s) must divide dt ({self.dt} s) "
                "into a whole number of physics steps"
            )
        return self

    @field_validator("robots")
    @classmethod
    def _enough_robots(cls, n: int) -> int:
        if n < 3:
            raise ScenarioError(
                f"at least 3 robots are needed, got {n}: fewer always lie on a line, and the ellipse "
                "needs width"
            )
        return n

    @model_validator(mode="after")
    def _avoidance_reach(self) -> Scenario:
        """The avoidance section must give the rule the sensing radius it needs (docs/avoidance.md)."""
        try:
            self.avoidance_config()
        except ScenarioError as err:
            raise ScenarioError(str(err)) from None
        return self

    @model_validator(mode="after")
    def _steps(self) -> Scenario:
        if self.dt > self.duration:
            raise ScenarioError(f"dt ({self.dt}) is longer than the run ({self.duration})")
        if self.start.kind == "poses" and len(self.start.poses or []) != self.robots:
            raise ScenarioError(
                f"start.poses lists {len(self.start.poses or [])} robots but robots = {self.robots}"
            )
        return self

    @model_validator(mode="after")
    def _magnitudes(self) -> Scenario:
        """Every number finite (each section checks it) and within ``MAX_MAGNITUDE``, named by its field."""
        bad = [
            f"{path}: {value:g} is beyond the largest magnitude accepted ({MAX_MAGNITUDE:g})"
            for path, value in _numbers(self.model_dump(exclude={"robots", "seed"}), "")
            if (not math.isfinite(value) or abs(value) > MAX_MAGNITUDE) and path not in UPPER_BOUNDS
        ]
        if bad:
            raise ScenarioError("\n".join(bad))
        return self

    def avoidance_config(self, robot: DiffDrive | None = None) -> AvoidanceConfig:
        """The avoidance rule's parameters: the ``[avoidance]`` section's fields that the rule has, with the
        robot's epsilon and the scenario's delta."""
        av = self.avoidance
        rule = {
            f.name: getattr(av, f.name) for f in fields(AvoidanceConfig) if f.name in type(av).model_fields
        }
        return AvoidanceConfig(epsilon=(robot or self.robot).epsilon, delta=self.delta, **rule)

    def packing_radius(self, robot: DiffDrive | None = None) -> float:
        """rho = epsilon + delta / 2 of the shape admissibility bound."""
        return (robot or self.robot).epsilon + 0.5 * self.delta

    def build_trajectory(self, robot: DiffDrive | None = None) -> Trajectory:
        """a_des(t); keys in admissible units are scaled by s_min of this team."""
        if isinstance(self.trajectory, KeyframesSection):
            unit = 1.0
            if self.trajectory.shape_unit == "admissible":
                from skyherd.aerial.admissible import admissible_min

                unit = admissible_min(self.robots, self.packing_radius(robot))
            return self.trajectory.build(unit)
        if isinstance(self.trajectory, PlanSection):
            raise ScenarioError(
                'trajectory: kind = "plan" is planned from the team\'s start, by sim.compose.build_trajectory'
            )
        return self.trajectory.build()

    @property
    def steps(self) -> int:
        return round(self.duration / self.dt)

    def override(self, changes: Mapping[str, Any], source: str = "options") -> Scenario:
        """A copy with fields replaced, validated again: the one way every command, trial and test changes a
        scenario. Keys are field paths (``"seed"``, ``"robot.v_min"``, ``"perception.filter.kind"``);
        values that are None are ignored, so command-line options left unset change nothing."""
        data = self.model_dump()
        for path, value in changes.items():
            if value is None:
                continue
            *parents, leaf = path.split(".")
            node = data
            for key in parents:
                if not isinstance(node.get(key), dict):
                    raise ScenarioError(f"{source}: {path}: no such section {key!r}")
                node = node[key]
            node[leaf] = value
        return parse_scenario(data, source)

    def with_overrides(self, **changes: Any) -> Scenario:
        """``override`` for top-level fields given as keywords."""
        return self.override(changes)


def builtin_names() -> tuple[str, ...]:
    return tuple(
        sorted(
            Path(p.name).stem
            for p in resources.files("skyherd").joinpath("scenarios").iterdir()
            if p.name.endswith(".toml")
        )
    )


def _field_path(loc: tuple[int | str, ...]) -> str:
    """A pydantic error location as a field path: ``aerial.start[0]`` (the trajectory's tag left out)."""
    out = ""
    for p in loc:
        if isinstance(p, int):
            out += f"[{p}]"
        elif p not in _TAGS and not any(c in p for c in "[(-"):  # a member of a union, not a field
            out += f".{p}" if out else p
    return out


_TAGS = {"sinusoid", "waypoints", "keyframes", "float", "int", "str", "bool", "none"}
_TAGS |= {"plan", "polygon", "disc", "wall", "box", "random_discs"}  # obstacles and plans


MAX_MAGNITUDE = 1e6
"""The largest magnitude any number of a scenario may have (metres, seconds, gains, pixels): beyond it a
value is surely a mistake, and its squares and products would leave float64's range in the metrics."""


UPPER_BOUNDS = {"controller.speed_limit"}
"""Numbers that only bound another from above: any finite value is meaningful (1e9: no bound in practice)."""


def _numbers(node: Any, path: str) -> Iterator[tuple[str, float]]:
    """Every number of a dumped scenario with its field path (``aerial.start[0]``)."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _numbers(value, f"{path}.{key}" if path else str(key))
    elif isinstance(node, list | tuple):
        for i, value in enumerate(node):
            yield from _numbers(value, f"{path}[{i}]")
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield path, node


def _format_errors(err: ValidationError, source: str) -> str:
    lines: list[str] = []
    firsts: dict[str, str] = {}  # one line per field: a non-finite number says only that
    finite: dict[str, bool] = {}
    for e in err.errors():
        loc = _field_path(e["loc"])
        # the sections that are the domain's dataclasses say "unexpected keyword argument" for an unknown
        # field; say it as every other section does
        msg = "Extra inputs are not permitted" if e["type"] == "unexpected_keyword_argument" else e["msg"]
        msg = msg.removeprefix("Value error, ")
        if e["type"] == "finite_number":
            msg = "must be finite"
        got = e.get("input")
        shown = "" if isinstance(got, dict) or e["type"] == "missing" else f" (got {got!r})"
        if not loc:  # a check of the whole scenario: its message names the fields, one a line
            lines += [f"{source}: {part}" for part in msg.split("\n")]
            continue
        if e["type"] == "finite_number" or loc not in firsts:
            firsts[loc] = f"{source}: {loc or '<top level>'}: {msg}{shown}"
            finite[loc] = finite.get(loc, False) or e["type"] == "finite_number"
        elif not finite[loc]:  # the other members of a union say what else the field may be
            lines.append(f"{source}: {loc or '<top level>'}: {msg}{shown}")
    return "\n".join([*firsts.values(), *lines])


def parse_scenario(data: dict[str, Any], source: str = "scenario") -> Scenario:
    """Validate a scenario given as a dictionary; raises ScenarioError naming each bad field."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_errors(err, source)) from None


def load_scenario(spec: str | Path) -> Scenario:
    """A built-in scenario by name (``sinusoid``, ``waypoints``, ...) or a TOML file by path."""
    path = Path(spec)
    if not path.suffix and str(spec) in builtin_names():
        text = resources.files("skyherd").joinpath("scenarios", f"{spec}.toml").read_text()
        source = f"built-in scenario {spec!r}"
    elif path.is_file():
        source = str(path)
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as err:
            raise ScenarioError(
                f"{source}: not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset {err.start}); "
                "a scenario is a TOML file, which is UTF-8"
            ) from None
        except OSError as err:
            raise ScenarioError(f"{source}: cannot be read ({err.strerror or err})") from None
    else:
        raise ScenarioError(
            f"no scenario {str(spec)!r}: not a file, and not one of the built-ins "
            f"({', '.join(builtin_names())})"
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"{source}: not valid TOML: {err}") from None
    return parse_scenario(data, source)
