"""The aerial robot's whole control period (Fig. 1(b)), written once for the simulator and the aerial process.

``AerialAgent.decide`` observes the team, estimates a, reads the operator's a_des(t), raises a commanded shape
that cannot hold the robots it counted (the packing bound), and computes the broadcast (a, a_dot) with the
abstract controller (Eq. 20). ``AerialAgent.fly`` then moves the aerial robot over the team's mean at the
altitude the policy of Section IV-C chooses (Eq. 4).
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyherd.abstraction.nullspace import AvoidanceConfig, abstract_velocity, avoidance_from_pairs, near_pairs
from skyherd.aerial.admissible import admissible_command
from skyherd.aerial.controller import AbstractController
from skyherd.aerial.estimator import Estimate, Estimator, Observation, TruthEstimator
from skyherd.aerial.flight import AerialRobot, FlightConfig
from skyherd.aerial.perception.altitude import AltitudePolicy
from skyherd.aerial.trajectory import Trajectory
from skyherd.errors import ShapeRaisedWarning

Array = NDArray[np.float64]


def _no_yaw(_t: float) -> float:
    return 0.0


@dataclass(frozen=True)
class AerialDecision:
    """What the aerial robot saw and decided in one control period."""

    estimate: Estimate
    a_des: Array
    """The operator's desired abstract state at this time (before any raise by the packing bound)."""
    a: Array
    """The broadcast abstract state."""
    a_dot: Array
    """The broadcast abstract velocity."""
    yaw: float
    """The aerial robot's yaw during the observation."""

    @property
    def has_estimate(self) -> bool:
        return _finite(self.estimate.a)


def _finite(a: Array) -> bool:
    """Whether every entry of the abstract state a (5,) is finite (a NaN: nothing seen yet)."""
    return all(map(math.isfinite, np.asarray(a, dtype=float).ravel().tolist()))


class AerialAgent:
    """Estimation, planning, the abstract controller and the flight law of one aerial robot.

    Built from its parts (``skyherd.sim.compose.build_agent`` makes them from a scenario): the operator's
    trajectory a_des(t), the abstract controller, the estimator, the flight law, the altitude policy (None:
    the flight config's fixed z_des), the packing radius of the shape bound (None: no bound) and the
    aerial robot's yaw over time.
    """

    def __init__(
        self,
        trajectory: Trajectory,
        controller: AbstractController,
        estimator: Estimator | None = None,
        flight: FlightConfig | None = None,
        altitude: AltitudePolicy | None = None,
        packing_radius: float | None = None,
        yaw: Callable[[float], float] | None = None,
        predict: bool = False,
        compensation: AvoidanceConfig | None = None,
    ) -> None:
        self.trajectory = trajectory
        self.controller = controller
        self.estimator: Estimator = estimator if estimator is not None else TruthEstimator()
        self.altitude = altitude
        """Section IV-C's z_des(a) policy, or None for the flight config's fixed z_des."""
        self.flight = AerialRobot(flight if flight is not None else FlightConfig())
        self.packing_radius = packing_radius
        self.yaw: Callable[[float], float] = yaw if yaw is not None else _no_yaw
        self.shape_raised = 0
        """Control periods in which the commanded shape was below the packing bound and was raised."""
        self.predict = predict
        """Carry an estimate that is older than the observation forward by the aerial robot's own commands
        since it was measured (compensation of the sensing latency; off by default)."""
        self.commands: deque[tuple[float, Array]] = deque(maxlen=4096)
        """(time, a_dot) of the broadcasts sent, newest last (for ``predict``)."""
        self.compensation = compensation
        """The robots' avoidance rule, when the aerial robot subtracts its abstract component d phi u^ from
        the broadcast a_dot (``avoidance_component``); None: off."""
        self.last_compensation = np.zeros(5)
        """d phi u^ subtracted in the last control period."""

    def seen_points(self, obs: Observation) -> Array:
        """The reference points as this aerial robot knows them: the overhead tracker's latest poses (with
        their noise) when it estimates with one, else the observation's points (the truth estimator's)."""
        est = getattr(self.estimator, "inner", self.estimator)  # behind a sensing delay
        tracker = getattr(est, "tracker", None)
        if tracker is not None:
            from skyherd.aerial.perception.tracker import reference_points

            return reference_points(tracker.tracked(obs.t), float(getattr(est, "offset", 0.0)))
        return np.asarray(obs.q, dtype=float)

    def avoidance_component(self, q: Array, a: Array) -> Array:
        """d phi u^ (5,): the abstract velocity the robots' avoidance terms u^ give the team at positions q
        (N, 2), each robot's u^ the rule's (``abstraction.nullspace``), at the ellipse description a."""
        rule = self.compensation
        if rule is None or q.shape[0] < 3:
            return np.zeros(5)
        u_hat = avoidance_from_pairs(q, near_pairs(q, rule), rule).u_hat
        if abs(a[3] - a[4]) <= 1e-6 * (a[3] + a[4]):
            # (nearly) a circle: the broadcast's theta_dot enters the field only as theta_dot (s1 - s2), so
            # the shear of u^ cannot be compensated there
            out = abstract_velocity(q, a + np.array([0, 0, 0, 1.0, 0]), u_hat)
            out[2] = 0.0
            return out
        return abstract_velocity(q, a, u_hat)

    def predicted(self, est: Estimate, t: float) -> Estimate:
        """``est`` (measured at est.t) carried to t along the a_dot this robot broadcast since: each command
        held until the next (piecewise constant, as the robots apply it)."""
        if est.t >= t - 1e-9 or not self.commands:
            return est
        a = est.a.copy()
        times = [c[0] for c in self.commands] + [t]
        for (t0, a_dot), t1 in zip(self.commands, times[1:], strict=True):
            lo, hi = max(t0, est.t), min(t1, t)
            if hi > lo:
                a += (hi - lo) * a_dot
        a[3:] = np.maximum(a[3:], 1e-9)
        return Estimate(t=t, a=a, n_seen=est.n_seen)

    @property
    def position(self) -> Array:
        return self.flight.position

    def observation(self, t: float, q: Array, heading: Array | None = None) -> Observation:
        """What this aerial robot's sensors are offered of reference points q (and headings) at time t."""
        return Observation(t, q, self.flight.position, heading=heading, aerial_yaw=self.yaw(t))

    def decide(self, t: float, q: Array, heading: Array | None = None) -> AerialDecision:
        """Observe the reference points q (and headings, for a camera's markers) at time t.

        Returns the broadcast.
        """
        return self.decide_on(self.observation(t, q, heading))

    def decide_on(self, obs: Observation) -> AerialDecision:
        """Estimate a from an observation, read a_des(t), bound the shape, and compute the broadcast."""
        t, yaw = obs.t, obs.aerial_yaw
        est = self.estimator.estimate(obs)
        if self.predict and _finite(est.a):
            est = self.predicted(est, t)
        observe = getattr(self.trajectory, "observe", None)
        if observe is not None:  # a planned trajectory sees the team (and replans)
            observe(obs)
        a_des, a_dot_des = self.trajectory(t)
        a_des, a_dot_des = np.asarray(a_des, dtype=float), np.asarray(a_dot_des, dtype=float)
        if not _finite(est.a):  # nothing seen yet (a camera beside the team): hold the team still
            return AerialDecision(est, a_des, a_des, np.zeros(5), yaw)
        a_cmd, a_dot_cmd = a_des, a_dot_des
        if self.packing_radius is not None:
            a_cmd, a_dot_cmd, raised = admissible_command(
                a_des, a_dot_des, int(est.n_seen), self.packing_radius
            )
            if raised:
                if self.shape_raised == 0:
                    warnings.warn(
                        f"t = {t:g} s: commanded shape below the packing bound for {est.n_seen} robots; "
                        "raised to the admissible minimum",
                        ShapeRaisedWarning,
                        stacklevel=2,
                    )
                self.shape_raised += 1
        a_b, a_dot = self.controller.command(est.a, a_cmd, a_dot_cmd)
        if self.compensation is not None:
            # the team's total motion d phi (u~ + u^) then realises the controller's a_dot
            self.last_compensation = self.avoidance_component(self.seen_points(obs), a_b)
            a_dot = a_dot - self.last_compensation
        if self.predict:
            self.commands.append((t, a_dot.copy()))
        return AerialDecision(est, a_des, a_b, a_dot, yaw)

    def fly(self, decision: AerialDecision, dt: float) -> Array:
        """Eq. 4: towards (mu_x, mu_y) of the estimate (hover while nothing is seen).

        z goes to the altitude policy's z_des.
        """
        est = decision.estimate
        z_des = None
        if self.altitude is not None:
            z_des = self.altitude.z_des(
                est.a, est.n_seen, getattr(self.estimator, "n_cut", 0), self.flight.position, decision.yaw
            )
        target = est.a[:2] if decision.has_estimate else self.flight.position[:2]
        return self.flight.step(target, dt, z_des=z_des)
