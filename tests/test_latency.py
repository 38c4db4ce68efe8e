"""Sensing rate and latency: which measurement the aerial robot uses when, and how often it measures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import TypeAdapter, ValidationError

from skyherd.aerial.estimator import Estimate, TruthEstimator
from skyherd.aerial.latency import DelayedEstimator, Sensing
from skyherd.errors import ScenarioError
from skyherd.model.observation import Observation
from skyherd.sim.scenario import load_scenario
from skyherd.sim.simulator import Simulation


class Clock:
    """An inner estimator whose estimate is the time it measured (a[0] = t), counting its calls."""

    def __init__(self) -> None:
        self.calls: list[float] = []
        self.n_cut = 7
        self.theta_ref: float | None = None

    def estimate(self, obs: Observation) -> Estimate:
        self.calls.append(obs.t)
        return Estimate(t=obs.t, a=np.array([obs.t, 0.0, 0.0, 1.0, 1.0]), n_seen=4)


def _obs(t: float) -> Observation:
    return Observation(t=t, q=np.zeros((3, 2)), aerial=np.zeros(3))


def _expected(t: float, latency: float, rate: float, dt: float) -> float:
    """The time of the measurement used at t: floor((t - L) R) / R (every step, floor((t - L) / dt) dt)."""
    if rate == 0:
        return math.floor((t - latency) / dt + 1e-6) * dt
    return math.floor((t - latency) * rate + 1e-6) / rate


def _check(latency: float, rate: float, dt: float, steps: int) -> None:
    inner = Clock()
    est = DelayedEstimator(inner, Sensing(rate=rate, latency=latency))
    assert math.isinf(est.age)
    for k in range(steps):
        t = k * dt
        e = est.estimate(_obs(t))
        if t < latency - 1e-6:
            assert np.all(np.isnan(e.a)) and e.n_seen == 0 and e.t == t
            assert math.isinf(est.age)
            continue
        m = _expected(t, latency, rate, dt)
        assert e.a[0] == pytest.approx(m, abs=1e-9), (t, m, e.a[0])
        assert e.t == pytest.approx(m, abs=1e-9)  # Estimate.t: the measurement time
        assert e.t == e.a[0]
        assert est.age == pytest.approx(t - m, abs=1e-9)
        assert e.n_seen == 4


@pytest.mark.parametrize(
    ("latency", "rate", "dt"),
    [(0.1, 10.0, 0.01), (0.25, 5.0, 0.05), (0.0, 20.0, 0.01), (0.3, 0.0, 0.02), (0.13, 4.0, 0.01)],
)
def test_the_estimate_used_is_the_one_measured_latency_ago_on_the_rate_grid(
    latency: float, rate: float, dt: float
) -> None:
    _check(latency, rate, dt, 500)


@given(
    latency=st.integers(0, 100).map(lambda i: i * 0.005),
    rate=st.sampled_from([0.0, 1.0, 2.0, 4.0, 5.0, 10.0, 20.0, 25.0, 50.0]),
)
def test_rate_and_latency_for_any_grid_rate(latency: float, rate: float) -> None:
    _check(latency, rate, 0.01, 300)


@pytest.mark.parametrize(
    ("rate", "dt", "gap"), [(10.0, 0.01, 10), (4.0, 0.05, 5), (10.0, 0.03, 4), (100.0, 0.02, 1)]
)
def test_the_inner_estimator_is_called_only_at_the_rate(rate: float, dt: float, gap: int) -> None:
    inner = Clock()
    est = DelayedEstimator(inner, Sensing(rate=rate, latency=0.2))
    steps = 1000
    for k in range(steps):
        est.estimate(_obs(k * dt))
    # the first step, then every first step at least 1 / rate after the previous measurement
    np.testing.assert_allclose(inner.calls, np.arange(0, steps, gap) * dt, atol=1e-12)


def test_inactive_sensing_returns_exactly_the_inner_estimates() -> None:
    assert not Sensing().active
    assert Sensing(rate=1.0).active and Sensing(latency=0.1).active
    truth, wrapped_inner = TruthEstimator(), TruthEstimator()
    est = DelayedEstimator(wrapped_inner, Sensing())
    rng = np.random.default_rng(1)
    q = rng.normal(size=(6, 2)) * [2.0, 1.0]
    for k in range(100):
        q = q + 0.05 * rng.normal(size=q.shape)
        obs = Observation(t=k * 0.02, q=q, aerial=np.zeros(3))
        a, b = truth.estimate(obs), est.estimate(obs)
        assert a.t == b.t and a.n_seen == b.n_seen
        assert a.a.tobytes() == b.a.tobytes()
        assert est.age == 0.0
    inner = Clock()
    est = DelayedEstimator(inner, Sensing())
    returned = [est.estimate(_obs(k * 0.01)) for k in range(50)]
    assert len(inner.calls) == 50
    assert [r.t for r in returned] == inner.calls


def test_other_attributes_reach_the_inner_estimator() -> None:
    inner = Clock()
    est = DelayedEstimator(inner, Sensing(rate=5.0, latency=0.1))
    assert est.n_cut == 7
    est.theta_ref = 0.5
    assert inner.theta_ref == 0.5
    est.renderer = "drawn"
    assert inner.renderer == "drawn"  # type: ignore[attr-defined]
    assert not hasattr(est, "no_such_attribute")
    assert est.sensing == Sensing(rate=5.0, latency=0.1) and est.inner is inner


def test_a_closed_loop_run_holds_the_team_until_the_first_measurement_arrives() -> None:
    sc = load_scenario("sinusoid").override({"duration": 2.0, "dt": 0.02}, "test")
    sim = Simulation(sc, estimator=DelayedEstimator(TruthEstimator(), Sensing(rate=5.0, latency=0.3)))
    q0 = sim.world.q.copy()
    ages = []
    for _ in range(100):
        t = sim.t
        assert sim.step() is not None
        ages.append(sim.estimator.age)  # type: ignore[attr-defined]
        if t < 0.3 - 1e-9:
            np.testing.assert_array_equal(sim.world.q, q0)  # held still: nothing measured has arrived
    assert np.any(sim.world.q != q0)  # and steered once the estimates arrive
    assert all(math.isinf(a) for a in ages[:15])
    assert all(0.3 - 1e-9 <= a < 0.3 + 0.2 for a in ages[15:])  # latency plus at most one period


@pytest.mark.parametrize(
    ("field", "value"), [("rate", -1.0), ("rate", math.inf), ("latency", -0.1), ("latency", math.nan)]
)
def test_bad_values_are_refused_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ScenarioError, match=rf"disturbances\.sensing\.{field}"):
        Sensing(**{field: value})
    with pytest.raises(ValidationError) as err:
        TypeAdapter(Sensing).validate_python({field: value})
    assert err.value.errors()[0]["loc"] == (field,)
    with pytest.raises(ValidationError):
        TypeAdapter(Sensing).validate_python({"delay": 0.1})
