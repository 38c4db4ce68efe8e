"""The simulator: the roles of Fig. 1(b) wired together on one fixed time step.

Each step: the world offers an observation, the aerial robot estimates a, reads a_des(t), computes a_dot
(Eq. 20) and publishes one broadcast; every ground robot evaluates its own law from its own pose and that
broadcast (one vectorised call for the whole team); the world integrates the wheel speeds, and the aerial
robot flies towards the team's mean.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyherd.aerial.admissible import admissible_min
from skyherd.aerial.agent import AerialAgent, ShapeRaisedWarning  # noqa: F401
from skyherd.aerial.broadcast import Broadcast
from skyherd.aerial.controller import AbstractController
from skyherd.aerial.estimator import Estimate, Estimator, Observation, TruthEstimator
from skyherd.aerial.flight import AerialRobot
from skyherd.aerial.perception.accuracy import estimation_summary
from skyherd.aerial.trajectory import Trajectory
from skyherd.ground.avoidance import AvoidanceResult, avoidance_from_pairs, null_space_residual
from skyherd.ground.controller import ground_command
from skyherd.ground.robot import DiffDrive
from skyherd.sim import metrics
from skyherd.sim.scenario import Scenario
from skyherd.transport.inprocess import InProcessBus
from skyherd.world import make_world
from skyherd.world.neighbours import NeighbourSensor

Array = NDArray[np.float64]


def initial_poses(scenario: Scenario, rng: np.random.Generator) -> Array:
    """(N, 3) start poses: a jittered grid (Fig. 4(a)) or uniform in a square, headings as configured."""
    n, st = scenario.robots, scenario.start
    if st.kind == "poses":
        return np.array(st.poses, dtype=float)
    if st.kind == "grid":
        side = int(np.ceil(np.sqrt(n)))
        idx = np.arange(n)
        xy = np.column_stack([idx % side, idx // side]).astype(float)
        xy -= xy.mean(axis=0)
        xy *= st.spacing
        xy += rng.uniform(-st.jitter, st.jitter, size=xy.shape)
    else:
        width = st.spacing * np.sqrt(n)
        xy = rng.uniform(-width / 2, width / 2, size=(n, 2))
    xy += np.asarray(st.center)
    heading = rng.uniform(-np.pi, np.pi, n) if st.heading == "random" else np.full(n, float(st.heading))
    return np.column_stack([xy, heading])


@dataclass
class RunResult:
    """Everything a run produced: recorded arrays (see ``ARRAYS``) and the summary."""

    scenario: Scenario
    robot: DiffDrive
    arrays: dict[str, Array]
    summary: dict[str, Any]
    windows: list[tuple[float, float]] = field(default_factory=list)


BLOCK = 16384
"""Robots per block in a step: large enough to amortise numpy's call overhead, small enough for cache."""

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


class Simulation:
    """One run of a scenario on the kinematic world. ``step()`` advances one dt; ``run()`` all of it."""

    def __init__(self, scenario: Scenario, estimator: Estimator | None = None, record_every: int = 1) -> None:
        if record_every < 1:
            raise ValueError("record_every must be at least 1")
        self.scenario = scenario
        self.robot = scenario.robot.build()
        rng = np.random.default_rng(scenario.seed)
        self.world = make_world(scenario, initial_poses(scenario, rng), self.robot)
        self.agent = AerialAgent(scenario, self.robot, estimator)
        """The aerial robot: estimation, trajectory, abstract controller, flight (``aerial.agent``)."""
        self.law = scenario.controller.law
        if scenario.physics.render_camera:  # the camera's frames drawn by MuJoCo from the physics scene
            from skyherd.world.physics.camera import attach_renderer

            attach_renderer(self.estimator, self.world)
        self.truth = TruthEstimator()
        self.bus = InProcessBus()
        self.record_every = record_every
        self.avoidance = scenario.avoidance_config(self.robot) if scenario.avoidance.enabled else None
        """The avoidance rule (Section III-B), or None with avoidance off."""
        # the near pairs (closer than the triads' reach R); everything else the rule needs follows from them
        # and the positions
        reach = self.avoidance.reach if self.avoidance else 1.0
        self.sensor = NeighbourSensor(reach, scenario.avoidance.skin)
        self.last_avoidance: AvoidanceResult | None = None
        self.k = 0
        self.t = 0.0

    @property
    def aerial(self) -> AerialRobot:
        return self.agent.flight

    @property
    def estimator(self) -> Estimator:
        return self.agent.estimator

    @property
    def trajectory(self) -> Trajectory:
        return self.agent.trajectory

    @property
    def controller(self) -> AbstractController:
        return self.agent.controller

    def step(self, record: bool = True) -> dict[str, Any] | None:
        """One control period. With ``record``, returns what was observed, decided and broadcast in it."""
        q = self.world.q
        # the true a of the record is the aerial robot's own estimate when that is phi(q) with the same
        # theta history (the truth estimator): computed once
        own = self.agent.estimator
        same = type(own) is TruthEstimator and own.theta_ref == self.truth.theta_ref
        decision = self.agent.decide(self.t, q, self.world.heading)
        est, a_des, a_b, a_dot = decision.estimate, decision.a_des, decision.a, decision.a_dot
        self.bus.publish(Broadcast(stamp=self.t, a=a_b, a_dot=a_dot, seq=self.k))
        msg = self.bus.latest()
        out = None
        if record:
            out = {
                "t": self.t,
                "q": q.copy(),
                "pose": self.world.poses(),
                "a": self._true_a(q, est, same),
                "a_des": a_des,
                "a_est": msg.a,
                "a_dot_cmd": msg.a_dot,
                "aerial": self.aerial.position.copy(),
                "n_seen": est.n_seen,
                "u_tilde": np.empty((self.world.n, 2)),
                "u_hat": np.zeros((self.world.n, 2)),
                "wheels": np.empty((self.world.n, 2)),
            }
        u_hat = hold = None
        if self.avoidance is not None:
            # every robot senses its neighbours at the pre-step positions, before any block moves
            q0 = self.world.q
            res = avoidance_from_pairs(q0, self.sensor.pairs(q0), self.avoidance, exact=True)
            u_hat, hold = res.u_hat, res.danger
            self.last_avoidance = res
        self._drive(msg, out, u_hat, hold)
        self.agent.fly(decision, self.scenario.dt)
        if hasattr(self.world, "set_aerial"):  # a physics world carries the aerial robot as a mocap body
            self.world.set_aerial(self.aerial.position)
        self.k += 1
        self.t = self.k * self.scenario.dt
        return out

    def _true_a(self, q: Array, est: Estimate, same: bool) -> Array:
        """phi(q) with theta tracked continuously (the record's true a)."""
        if same:
            self.truth.theta_ref = float(est.a[2])
            return est.a.copy()
        return self.truth.estimate(Observation(self.t, q, self.aerial.position)).a

    def _drive(
        self,
        msg: Broadcast,
        rec: dict[str, Any] | None,
        u_hat: Array | None = None,
        hold: NDArray[np.bool_] | None = None,
    ) -> None:
        """Every ground robot's law and the world's step, block by block.

        A robot's command depends only on its own state, the broadcast and (with avoidance) its u_hat and
        in-danger flag, which ``step`` computed for every robot from the pre-step positions; so blocks are
        independent. Blocks of ``BLOCK`` robots keep the per-robot arithmetic in cache.
        """
        world, n = self.world, self.world.n
        for start in range(0, n, BLOCK):
            rows = slice(start, min(start + BLOCK, n))
            cmd = ground_command(
                world.q[rows],
                world.heading[rows],
                msg,
                self.robot,
                self.law,
                None if u_hat is None else u_hat[rows],
                hold=None if hold is None else hold[rows],
            )
            if rec is not None:
                rec["u_tilde"][rows] = cmd.u_tilde
                rec["u_hat"][rows] = cmd.u_hat
                rec["wheels"][rows, 0], rec["wheels"][rows, 1] = cmd.left, cmd.right
            world.step(cmd.left, cmd.right, self.scenario.dt, rows)

    def run(self, progress: Callable[[int], None] | None = None) -> RunResult:
        """Run the whole scenario, recording every ``record_every``-th step."""
        sc = self.scenario
        steps = sc.steps
        n_rec = (steps + self.record_every - 1) // self.record_every
        rec: dict[str, list[Any]] = {k: [] for k in ARRAYS}
        t_all = np.empty(steps)
        a_all = np.empty((steps, 5))
        des_all = np.empty((steps, 5))
        est_all = np.empty((steps, 5))
        seen_all = np.empty(steps)
        eps2 = 2 * self.robot.epsilon
        min_sep, collisions = np.inf, 0
        separation = metrics.SeparationMonitor(eps2)
        acted, triads, resid, resid_rel = 0, 0, 0.0, 0.0
        wall0 = time.perf_counter()
        for k in range(steps):
            out = self.step()
            av = self.last_avoidance
            if av is not None:
                moved = int(np.count_nonzero(np.any(av.u_hat != 0, axis=1)))
                acted += moved
                triads += int(av.lam.size)
                if moved:
                    r = float(np.linalg.norm(null_space_residual(out["q"], av.u_hat)))
                    resid = max(resid, r)
                    resid_rel = max(resid_rel, r / float(np.linalg.norm(av.u_hat)))
            t_all[k], a_all[k], des_all[k] = out["t"], out["a"], out["a_des"]
            est_all[k], seen_all[k] = out["a_est"], out["n_seen"]
            sep, hit = separation.measure(out["q"])
            min_sep = min(min_sep, sep)
            collisions += hit
            if k % self.record_every == 0:
                for key in ARRAYS:
                    rec[key].append(out[key])
            if progress is not None:
                progress(1)
        wall = time.perf_counter() - wall0
        arrays = {k: np.asarray(v) for k, v in rec.items()}
        assert arrays["t"].shape[0] == n_rec
        sq = metrics.squared_errors(a_all, des_all)
        windows = metrics.windows_after_settling(self.trajectory.segments(sc.duration), sc.metrics.settle)
        summary = {
            "scenario": sc.name,
            "N": sc.robots,
            "seed": sc.seed,
            "dt": sc.dt,
            "steps": steps,
            "duration": sc.duration,
            "epsilon": self.robot.epsilon,
            "delta": sc.delta,
            "v_min": self.robot.v_min,
            "controller": sc.controller.form,
            "law": sc.controller.law,
            "estimator": sc.estimator,
            "mse": metrics.mse(t_all, sq, windows),
            "window": [windows[0][0], windows[-1][1]] if windows else None,
            "windows": [list(w) for w in windows],
            "mse_whole_run": metrics.mse(t_all, sq, None),
            "min_separation": min_sep,
            "collisions": collisions,
            "backend": sc.backend,
            # robot-robot contacts the physics detected: (control period, robot pair) touching; None when the
            # world has no physics (kinematic)
            "contacts": getattr(self.world, "contacts", None),
            "contact_pairs": len(self.world.contact_pairs) if hasattr(self.world, "contact_pairs") else None,
            "broadcast_bytes": self.bus.bytes_sent // max(self.bus.sent, 1),
            "wall_time": wall,
            "estimation": estimation_summary(t_all, a_all, est_all, seen_all, windows),
            "avoidance": {
                "enabled": self.avoidance is not None,
                "method": sc.avoidance.method if self.avoidance is not None else None,
                "alpha": sc.avoidance.alpha,
                "sensing_radius": self.avoidance.radius if self.avoidance is not None else None,
                # fraction of robot-steps with u_hat != 0, and triads acting per step
                "acted_fraction": acted / (steps * sc.robots),
                "triads_per_step": triads / steps,
                # |(mu_dot, Sigma_dot)| of u_hat alone: zero in exact arithmetic (null space of d phi)
                "null_residual_max": resid,
                "null_residual_rel_max": resid_rel,
                "neighbour_rebuilds": self.sensor.rebuilds,
            },
            "shape_raised_steps": self.agent.shape_raised,
            "admissible_min": admissible_min(sc.robots, sc.packing_radius(self.robot)),
        }
        return RunResult(sc, self.robot, arrays, summary, windows)
