"""The run record: one typed record per control step, one typed summary, one writer.

``skyherd run`` (the in-process simulator), the world process of ``skyherd launch`` and every later front
end hand each step to a ``Recorder`` as a ``StepRecord``; ``summarize`` turns the recorder into the
``Summary``; ``write_npz`` and ``write_summary`` put them on disk. So a launch's summary has every key a
run's has, computed by the same code.

trajectory.npz (T recorded steps, N robots; state before each step and the commands computed from it):

=============  =========  ===================================================================
key            shape      meaning
=============  =========  ===================================================================
t              (T,)       time, s
q              (T, N, 2)  reference points, world frame
pose           (T, N, 3)  axle centre (x, y) and heading
a              (T, 5)     true abstract state of q (theta tracked continuously)
a_des          (T, 5)     desired abstract state
a_est          (T, 5)     the abstract state the aerial robot broadcast
a_dot_cmd      (T, 5)     the abstract velocity it broadcast
u_tilde        (T, N, 2)  abstract term of each robot's velocity (Eq. 11 on the broadcast)
u_hat          (T, N, 2)  avoidance term (Eq. 14)
aerial         (T, 3)     aerial robot's position
wheels         (T, N, 2)  left and right wheel speeds the motors ran at, m/s
n_seen         (T,)       robots the aerial robot counted
=============  =========  ===================================================================

When the team's membership changes during a run (the runtime's faults), the per-robot arrays have one slot
per robot id, NaN where that robot was absent.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyherd.abstraction.nullspace import null_space_residual
from skyherd.aerial.admissible import admissible_min
from skyherd.aerial.perception.accuracy import estimation_summary
from skyherd.errors import ConfigurationError
from skyherd.model.diffdrive import DiffDrive
from skyherd.model.obstacles import ObstacleMap
from skyherd.sim import metrics
from skyherd.sim.scenario import Scenario

Array = NDArray[np.float64]

ARRAYS = (
    "t",
    "q",
    "pose",
    "a",
    "a_des",
    "a_est",
    "a_dot_cmd",
    "u_tilde",
    "u_hat",
    "aerial",
    "wheels",
    "n_seen",
)
"""The arrays of trajectory.npz, in order."""

_PER_ROBOT = {"q": 2, "pose": 3, "u_tilde": 2, "u_hat": 2, "wheels": 2}


@dataclass(frozen=True)
class StepRecord:
    """One control period: the state before the step and what was observed, decided and broadcast from it."""

    t: float
    q: Array
    """(N, 2) reference points."""
    pose: Array
    """(N, 3) axle centres and headings."""
    a: Array
    """True abstract state of q."""
    a_des: Array
    a_est: Array
    """What the aerial robot broadcast as a (NaN before its first broadcast)."""
    a_dot_cmd: Array
    u_tilde: Array
    u_hat: Array
    wheels: Array
    aerial: Array
    n_seen: int
    ids: NDArray[np.int64] | None = None
    """Robot id of each row (None: rows are robots 0 .. N-1 throughout the run)."""
    triads: int | None = None
    """Triads that acted in this step, where the team's rule was evaluated as a whole (else None)."""


class Recorder:
    """Takes every step; keeps the per-step series every metric needs and the full record every
    ``record_every``-th step."""

    def __init__(
        self,
        collision_distance: float,
        record_every: int = 1,
        obstacles: ObstacleMap | None = None,
        epsilon: float | None = None,
    ) -> None:
        if record_every < 1:
            raise ConfigurationError(f"record_every must be at least 1, got {record_every}")
        self.record_every = record_every
        self.kept: list[StepRecord] = []
        self._t: list[float] = []
        self._a: list[Array] = []
        self._a_des: list[Array] = []
        self._a_est: list[Array] = []
        self._seen: list[int] = []
        self._sep: list[float] = []
        self._hit: list[int] = []
        self.separation = metrics.SeparationMonitor(collision_distance)
        self.obstacles = obstacles if obstacles is not None and not obstacles.empty else None
        """The world's obstacles: each step, every robot's disc (radius ``epsilon``, default half the
        collision distance) is measured against them (None: no obstacles, no such series)."""
        self.epsilon = 0.5 * collision_distance if epsilon is None else epsilon
        self._clear: list[float] = []
        self._touch: list[int] = []
        self.acted = 0
        self.triads: int | None = 0
        self.residual = 0.0
        self.residual_rel = 0.0

    def add(self, step: StepRecord) -> None:
        """One more control period."""
        k = len(self._t)
        self._t.append(step.t)
        self._a.append(step.a)
        self._a_des.append(step.a_des)
        self._a_est.append(step.a_est)
        self._seen.append(step.n_seen)
        sep, hit = self.separation.measure(step.q)
        self._sep.append(sep)
        self._hit.append(hit)
        if self.obstacles is not None:
            q = step.q[np.all(np.isfinite(step.q), axis=1)]
            nearest, touching = self.obstacles.nearest(q, self.epsilon)
            self._clear.append(nearest - self.epsilon)
            self._touch.append(touching)
        moved = int(np.count_nonzero(np.any(step.u_hat != 0, axis=1)))
        self.acted += moved
        self.triads = None if self.triads is None or step.triads is None else self.triads + step.triads
        if moved:
            r = float(np.linalg.norm(null_space_residual(step.q, step.u_hat)))
            self.residual = max(self.residual, r)
            self.residual_rel = max(self.residual_rel, r / float(np.linalg.norm(step.u_hat)))
        if k % self.record_every == 0:
            self.kept.append(step)

    @property
    def steps(self) -> int:
        return len(self._t)

    def series(self) -> dict[str, Array]:
        """Per-step arrays over every step: t, a, a_des, a_est, n_seen, min_separation, collisions."""
        return {
            "t": np.asarray(self._t, dtype=float),
            "a": np.asarray(self._a, dtype=float).reshape(-1, 5),
            "a_des": np.asarray(self._a_des, dtype=float).reshape(-1, 5),
            "a_est": np.asarray(self._a_est, dtype=float).reshape(-1, 5),
            "n_seen": np.asarray(self._seen, dtype=float),
            "min_separation": np.asarray(self._sep, dtype=float),
            "collisions": np.asarray(self._hit, dtype=np.int64),
        } | (
            {}
            if self.obstacles is None
            else {
                "obstacle_clearance": np.asarray(self._clear, dtype=float),
                "obstacle_contacts": np.asarray(self._touch, dtype=np.int64),
            }
        )

    def stats(self) -> RecordStats:
        """What ``summarize`` needs of every step, in a form that can be saved and read back."""
        return RecordStats(self.series(), self.acted, self.triads, self.residual, self.residual_rel)

    def arrays(self) -> dict[str, Array]:
        """The recorded steps as trajectory.npz's arrays (per-robot slots by id when membership changed)."""
        recs = self.kept
        if all(r.ids is None for r in recs):
            return {key: np.asarray([getattr(r, key) for r in recs]) for key in ARRAYS}
        ids = [np.arange(r.q.shape[0]) if r.ids is None else r.ids for r in recs]
        slots = max(int(i.max()) for i in ids) + 1
        out: dict[str, Array] = {}
        for key in ARRAYS:
            if key in _PER_ROBOT:
                arr = np.full((len(recs), slots, _PER_ROBOT[key]), np.nan)
                for k, (r, i) in enumerate(zip(recs, ids, strict=True)):
                    arr[k, i] = getattr(r, key)
                out[key] = arr
            else:
                out[key] = np.asarray([getattr(r, key) for r in recs])
        return out


@dataclass(frozen=True)
class RecordStats:
    """The per-step series of a run and the avoidance counters over it (``Recorder.stats``)."""

    series: dict[str, Array]
    acted: int
    triads: int | None
    residual: float
    residual_rel: float

    @property
    def steps(self) -> int:
        return int(self.series["t"].shape[0])

    def save(self, path: Path) -> None:
        """``path`` (.npz: the series) and the counters beside it as JSON (``path`` with suffix .json)."""
        write_npz(self.series, path)
        counters = {"acted": self.acted, "triads": self.triads, "residual": self.residual}
        path.with_suffix(".json").write_text(json.dumps({**counters, "residual_rel": self.residual_rel}))

    @classmethod
    def load(cls, path: Path) -> RecordStats:
        with np.load(path) as z:
            series = {k: z[k] for k in z.files}
        c = json.loads(path.with_suffix(".json").read_text())
        return cls(series, int(c["acted"]), c["triads"], float(c["residual"]), float(c["residual_rel"]))


@dataclass(frozen=True)
class Summary(Mapping[str, Any]):
    """summary.json: what a run measured (README, "Outputs of skyherd run"). Read like a mapping too."""

    scenario: str
    N: int
    seed: int
    dt: float
    steps: int
    duration: float
    epsilon: float
    delta: float
    v_min: float
    controller: str
    law: str
    estimator: str
    mse: dict[str, float]
    """Steady-state MSE {xy, theta, shape} over ``windows``."""
    window: list[float] | None
    windows: list[list[float]]
    mse_whole_run: dict[str, float]
    min_separation: float | None
    """Smallest distance between two reference points, m."""
    collisions: int
    """Robot-steps whose nearest neighbour was closer than 2 epsilon."""
    backend: str
    contacts: int | None
    """Robot-robot contacts the physics detected, as (control period, pair); None without physics."""
    contact_pairs: int | None
    broadcast_bytes: int
    wall_time: float
    estimation: dict[str, Any]
    avoidance: dict[str, Any]
    shape_raised_steps: int | None
    admissible_min: float
    runtime: dict[str, Any] | None = None
    """Only in a launch: processes, middleware, latency, rejected messages, leftovers."""
    faults: list[dict[str, Any]] | None = None
    """Only in a launch: each injected fault and what it did."""
    artifacts: dict[str, float] | None = None
    """Seconds each written artifact took (``sim.artifacts.write_run``)."""
    obstacle_contacts: int | None = None
    """Only with obstacles: robot-steps whose disc (radius epsilon at the reference point) overlapped an
    obstacle."""
    min_obstacle_clearance: float | None = None
    """Only with obstacles: smallest distance from a robot's disc to an obstacle over the run, m (negative:
    overlap)."""
    obstacle_contacts_physics: int | None = None
    """Only with obstacles in the physics world: (control period, robot) pairs whose body touched an
    obstacle's geom."""
    planning: dict[str, Any] | None = None
    """Only with ``kind = "plan"``: plans, replans, planning time (median, max), status, goal reached."""
    mse_reason: str | None = None
    """Why ``mse`` is null (no steady-state window: the run ends before ``metrics.settle`` is over)."""
    start_contacts: int = 0
    """Robots whose nearest neighbour was closer than 2 epsilon already at the start."""
    collisions_from_start: int = 0
    """Robot-steps of ``collisions`` from the start's contact, until the first step without any."""
    collisions_caused: int = 0
    """Robot-steps of ``collisions`` after that: the collisions the run itself caused."""

    def as_dict(self) -> dict[str, Any]:
        """The summary as summary.json holds it (a launch's two extra keys only in a launch; ``artifacts``
        once the run's folder was written)."""
        out = asdict(self)
        for key in (
            "runtime",
            "faults",
            "artifacts",
            "obstacle_contacts",
            "min_obstacle_clearance",
            "obstacle_contacts_physics",
            "planning",
        ):
            if out[key] is None:
                del out[key]
        return out

    def __getitem__(self, key: str) -> Any:
        if key not in self._keys():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(self.as_dict())

    def __len__(self) -> int:
        return len(self.as_dict())

    @classmethod
    def _keys(cls) -> set[str]:
        return {f.name for f in fields(cls)}


@dataclass
class RunResult:
    """Everything a run produced: the recorded arrays (``ARRAYS``) and the summary."""

    scenario: Scenario
    robot: DiffDrive
    arrays: dict[str, Array]
    summary: Summary
    windows: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class RunFacts:
    """What only the front end knows about a run: its cost, the broadcast's size, the physics' contacts,
    the aerial robot's shape raises, the neighbour sensor's rebuilds, the sensing radius in use."""

    wall_time: float
    broadcast_bytes: int
    contact_stats: tuple[int, int] | None = None
    shape_raised_steps: int | None = None
    neighbour_rebuilds: int | None = None
    sensing_radius: float | None = None
    obstacle_contacts_physics: int | None = None
    planning: dict[str, Any] | None = None
    """The aerial planner's report (``aerial.planning.PlanningReport.as_dict``), with a plan."""


def mse_windows(scenario: Scenario, segments: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The steady-state windows: each segment of a_des without its first ``metrics.settle`` seconds."""
    return metrics.windows_after_settling(segments, scenario.metrics.settle)


def summarize(
    scenario: Scenario,
    record: RecordStats,
    windows: list[tuple[float, float]],
    facts: RunFacts,
    runtime: dict[str, Any] | None = None,
    faults: list[dict[str, Any]] | None = None,
) -> Summary:
    """The summary of a run of ``scenario`` from its record (every step) and what the front end knows."""
    robot = scenario.robot
    s = record.series
    t, n = s["t"], record.steps
    sq = metrics.squared_errors(s["a"], s["a_des"]) if n else np.empty((0, 3))
    av = scenario.avoidance
    rule = scenario.avoidance_config(robot) if av.enabled else None
    contacts = facts.contact_stats
    hits = s["collisions"]
    clear = np.flatnonzero(hits == 0)
    first_clear = int(clear[0]) if clear.size else len(hits)  # the start's contact lasts until here
    no_window = (
        f"no steady-state window: the run ({scenario.duration:g} s) ends before the settling time "
        f"metrics.settle = {scenario.metrics.settle:g} s after each change of a_des is over"
    )
    return Summary(
        mse_reason=None if windows else no_window,
        start_contacts=int(hits[0]) if n else 0,
        collisions_from_start=int(hits[:first_clear].sum()),
        collisions_caused=int(hits[first_clear:].sum()),
        scenario=scenario.name,
        N=scenario.robots,
        seed=scenario.seed,
        dt=scenario.dt,
        steps=n,
        duration=scenario.duration,
        epsilon=robot.epsilon,
        delta=scenario.delta,
        v_min=robot.v_min,
        controller=scenario.controller.form,
        law=scenario.controller.law,
        estimator=scenario.estimator,
        mse=metrics.mse(t, sq, windows),
        window=[windows[0][0], windows[-1][1]] if windows else None,
        windows=[list(w) for w in windows],
        mse_whole_run=metrics.mse(t, sq, None),
        min_separation=float(s["min_separation"].min()) if n else None,
        collisions=int(s["collisions"].sum()),
        backend=scenario.backend,
        contacts=None if contacts is None else int(contacts[0]),
        contact_pairs=None if contacts is None else int(contacts[1]),
        broadcast_bytes=facts.broadcast_bytes,
        wall_time=facts.wall_time,
        estimation=estimation_summary(t, s["a"], s["a_est"], s["n_seen"], windows),
        avoidance={
            "enabled": rule is not None,
            "method": av.method if rule is not None else None,
            "alpha": av.alpha,
            "sensing_radius": facts.sensing_radius if rule is not None else None,
            # fraction of robot-steps with u_hat != 0, and triads acting per step (None where the team's
            # rule was not evaluated as a whole: every robot decided alone)
            "acted_fraction": record.acted / (n * scenario.robots) if n else 0.0,
            "triads_per_step": None if record.triads is None else record.triads / max(n, 1),
            # |(mu_dot, Sigma_dot)| of u_hat alone: zero in exact arithmetic (null space of d phi)
            "null_residual_max": record.residual,
            "null_residual_rel_max": record.residual_rel,
            "neighbour_rebuilds": facts.neighbour_rebuilds,
        },
        shape_raised_steps=facts.shape_raised_steps,
        admissible_min=admissible_min(scenario.robots, scenario.packing_radius(robot)),
        runtime=runtime,
        faults=faults,
        obstacle_contacts=int(s["obstacle_contacts"].sum()) if "obstacle_contacts" in s else None,
        min_obstacle_clearance=float(s["obstacle_clearance"].min())
        if "obstacle_clearance" in s and n
        else None,
        obstacle_contacts_physics=facts.obstacle_contacts_physics,
        planning=_planning(scenario, s, facts.planning),
    )


def _planning(
    scenario: Scenario, s: dict[str, Array], report: dict[str, Any] | None
) -> dict[str, Any] | None:
    """The planner's report with whether (and when) the team reached the goal, from the record."""
    plan = getattr(scenario.trajectory, "goal", None)
    if report is None or plan is None:
        return None
    from skyherd.aerial.planning import goal_reached
    from skyherd.sim.compose import goal_state

    goal = goal_state(scenario)
    assert goal is not None
    tol = scenario.trajectory.tolerance  # type: ignore[union-attr]
    rigid = bool(scenario.trajectory.rigid)  # type: ignore[union-attr]
    reached, when = goal_reached(s["t"], s["a"], goal, tol, rigid)
    return {**report, "goal": goal.tolist(), "goal_reached": reached, "time_to_goal": when}


COMPRESS_BELOW = 64 * 2**20
"""Arrays of more bytes than this are stored uncompressed: deflate costs tens of seconds on a large run
(2000 robots, 1000 steps: 176 MB in 40 s) and saves a fifth of the size; np.load reads both alike."""


def write_npz(arrays: Mapping[str, NDArray[Any]], path: Path) -> Path:
    """Arrays by name as .npz: trajectory.npz (module docstring), transport.npz, the world's record.
    Compressed unless the arrays hold more than ``COMPRESS_BELOW`` bytes. Written to a temporary name and
    renamed, so a reader never sees half a file."""
    raw = sum(np.asarray(v).nbytes for v in arrays.values())
    save = np.savez_compressed if raw < COMPRESS_BELOW else np.savez
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        # numpy's stub types **kwds as if a key could be ``allow_pickle``; every key here is an array's name
        save(f, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)
    return path


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.floating | float):
        value = float(obj)
        return value if np.isfinite(value) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def write_summary(summary: Summary | Mapping[str, Any], path: Path) -> Path:
    """summary.json (non-finite numbers as null), written to a temporary name and renamed."""
    data = summary.as_dict() if isinstance(summary, Summary) else dict(summary)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(_jsonable(data), indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path
