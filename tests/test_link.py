"""The disturbed broadcast link: latency, jitter with reordering, Gilbert-Elliott loss, bounded memory."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import TypeAdapter, ValidationError

from skyherd.errors import ScenarioError
from skyherd.transport.broadcast import Broadcast
from skyherd.transport.inprocess import InProcessBus
from skyherd.transport.link import Link, LossyLink


def _link(seed: int = 0, **kw: float) -> LossyLink:
    return LossyLink(Link(**kw), np.random.default_rng(seed))


def _stamp(payload: bytes | None) -> float | None:
    return None if payload is None else struct.unpack("<d", payload)[0]


def _losses(link: LossyLink, n: int) -> np.ndarray:
    """Whether each of n sends (every 0.02 s) was lost."""
    lost = np.zeros(n, dtype=bool)
    for k in range(n):
        before = link.lost
        link.send(b"x", k * 0.02)
        lost[k] = link.lost > before
    return lost


def _runs(lost: np.ndarray) -> np.ndarray:
    """The lengths of the runs of consecutive losses."""
    edges = np.diff(np.concatenate(([0], lost.astype(int), [0])))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


# ---- latency and jitter ---------------------------------------------------------------------------------


@given(
    latency=st.floats(0.0, 2.0, allow_nan=False),
    t=st.floats(0.0, 1000.0, allow_nan=False),
)
def test_a_message_arrives_exactly_latency_later(latency: float, t: float) -> None:
    link = _link(latency=latency)
    assert link.receive(t) is None
    link.send(b"m", t)
    if latency > 1e-6:
        assert link.receive(t + latency - 1e-6) is None
        assert link.in_flight == 1
    assert link.receive(t + latency) == b"m"
    assert (link.sent, link.lost, link.delivered, link.in_flight) == (1, 0, 1, 0)


@pytest.mark.parametrize("steps", [0, 1, 5, 12])
def test_periodic_sends_are_received_a_fixed_number_of_steps_late(steps: int) -> None:
    dt = 0.02
    link = _link(latency=steps * dt)
    for k in range(2000):
        link.send(struct.pack("<d", k * dt), k * dt)
        got = _stamp(link.receive(k * dt))
        if k < steps:
            assert got is None
        else:
            assert got == (k - steps) * dt


def test_jitter_stays_in_bounds_and_reordering_keeps_the_newest() -> None:
    dt, latency, jitter, seed = 0.02, 0.05, 0.1, 7
    link = _link(seed, latency=latency, jitter=jitter)
    # the documented draws: rng.random(2) per send, u[1] the jitter
    ref = np.random.default_rng(seed)
    flying: list[tuple[float, float]] = []  # (arrival, stamp) by the reference
    ref_newest: float | None = None
    first_seen: dict[float, float] = {}
    for k in range(5000):
        t = k * dt
        flying.append((t + latency + jitter * ref.random(2)[1], t))
        arrived = [s for a, s in flying if a <= t + 1e-9]
        flying = [(a, s) for a, s in flying if a > t + 1e-9]
        ref_newest = max([*arrived, ref_newest] if ref_newest is not None else arrived, default=None)
        link.send(struct.pack("<d", t), t)
        got = _stamp(link.receive(t))
        assert got == ref_newest  # the newest by stamp of all that arrived, never an older one
        if got is not None:
            first_seen.setdefault(got, t)
    for stamp, t in first_seen.items():
        assert latency - 1e-9 <= t - stamp < latency + jitter + dt
    assert link.stale > 100  # jitter of 5 periods: messages did overtake each other
    assert link.delivered == link.sent - link.in_flight
    assert len(first_seen) <= link.delivered - link.stale


def test_the_clock_never_goes_back() -> None:
    link = _link(latency=0.1)
    link.send(b"a", 1.0)
    with pytest.raises(ValueError, match="before"):
        link.receive(0.5)
    with pytest.raises(ValueError, match="before"):
        link.send(b"b", 0.9)
    with pytest.raises(ValueError, match="nan"):
        link.receive(math.nan)


# ---- loss -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("loss", [0.05, 0.2, 0.5])
def test_independent_looking_loss_rate_within_four_binomial_sigmas(loss: float) -> None:
    n = 20_000
    lost = _losses(_link(11, loss=loss), n)
    assert abs(lost.mean() - loss) < 4 * math.sqrt(loss * (1 - loss) / n)
    assert _runs(lost).max() == 1  # burst = 1: every loss isolated


@pytest.mark.parametrize(("loss", "burst"), [(0.2, 5.0), (0.05, 5.0), (0.6, 3.0)])
def test_bursty_loss_rate_and_mean_burst(loss: float, burst: float) -> None:
    n = 200_000
    cfg = Link(loss=loss, burst=burst)
    lost = _losses(LossyLink(cfg, np.random.default_rng(5)), n)
    runs = _runs(lost)
    assert abs(runs.mean() - burst) < 0.1 * burst
    # the loss indicator is a Markov chain with lag-1 correlation rho: the variance of its mean is inflated
    rho = cfg.correlation
    sigma = math.sqrt(loss * (1 - loss) / n * (1 + rho) / (1 - rho))
    assert abs(lost.mean() - loss) < 4 * sigma
    # and it is correlated: the empirical lag-1 autocorrelation matches rho
    x = lost - lost.mean()
    assert abs(float(x[1:] @ x[:-1] / (x @ x)) - rho) < 0.02


def _reference_losses(seed: int, loss: float, burst: float, n: int) -> np.ndarray:
    """The documented chain: u[0] of rng.random(2) per send; first stationary, then p_GB / p_BG moves."""
    rng = np.random.default_rng(seed)
    p_bg = 1.0 / burst
    p_gb = loss * p_bg / (1.0 - loss)
    out = np.zeros(n, dtype=bool)
    bad = None
    for k in range(n):
        u = rng.random(2)[0]
        bad = (u < loss) if bad is None else (u >= p_bg if bad else u < p_gb)
        out[k] = bad
    return out


@pytest.mark.parametrize(("loss", "burst"), [(0.1, 1.0), (0.3, 4.0)])
def test_the_documented_draws_reproduce_the_losses(loss: float, burst: float) -> None:
    expected = _reference_losses(3, loss, burst, 5000)
    np.testing.assert_array_equal(_losses(_link(3, loss=loss, burst=burst), 5000), expected)
    # the same pattern whatever the delay: the chain and the jitter draw from fixed slots
    delayed = _link(3, loss=loss, burst=burst, latency=0.07, jitter=0.2)
    np.testing.assert_array_equal(_losses(delayed, 5000), expected)


@given(
    loss=st.floats(0.0, 0.95),
    burst=st.floats(1.0, 30.0),
    latency=st.floats(0.0, 0.3),
    jitter=st.floats(0.0, 0.3),
)
def test_counters_add_up(loss: float, burst: float, latency: float, jitter: float) -> None:
    burst = max(burst, loss / (1 - loss) * (1 + 1e-9))
    link = _link(1, loss=loss, burst=burst, latency=latency, jitter=jitter)
    for k in range(300):
        link.send(b"x", k * 0.02)
        link.receive(k * 0.02)
        assert link.sent == link.lost + link.delivered + link.in_flight
        assert link.stale <= link.delivered


# ---- memory, activity and the bus -----------------------------------------------------------------------


@pytest.mark.parametrize("receive", [True, False])
def test_pending_deliveries_stay_bounded(receive: bool) -> None:
    dt, latency, jitter = 0.02, 0.1, 0.05
    link = _link(2, latency=latency, jitter=jitter, loss=0.1, burst=2.0)
    bound = math.ceil((latency + jitter) / dt) + 1
    worst = 0
    for k in range(100_000):
        link.send(b"x" * 104, k * dt)
        if receive:
            link.receive(k * dt)
        worst = max(worst, link.in_flight)
    assert 0 < worst <= bound
    assert link.sent == 100_000


def test_default_link_is_inactive() -> None:
    assert not Link().active
    assert not Link(burst=4.0).active  # no loss to make bursty
    assert Link(latency=0.01).active and Link(jitter=0.01).active and Link(loss=0.01).active


def _messages(n: int) -> list[Broadcast]:
    rng = np.random.default_rng(0)
    return [
        Broadcast(stamp=k * 0.02, a=rng.normal(size=5), a_dot=rng.normal(size=5), seq=k) for k in range(n)
    ]


def test_bus_without_a_link_is_unchanged() -> None:
    bus = InProcessBus()
    assert bus.latest() is None
    for msg in _messages(200):
        bus.publish(msg)
        for got in (bus.latest(), bus.latest(msg.stamp), bus.latest(-5.0), bus.latest(1e9)):
            assert got is not None
            assert got.to_bytes() == msg.to_bytes()
    assert (bus.sent, bus.bytes_sent) == (200, 200 * len(_messages(1)[0].to_bytes()))


def test_bus_through_an_inactive_link_returns_the_same_messages() -> None:
    bus = InProcessBus(_link())
    assert bus.latest() is None and bus.latest(0.0) is None
    for msg in _messages(200):
        bus.publish(msg)
        a, b = bus.latest(msg.stamp), bus.latest()
        assert a is not None and b is not None
        assert a.to_bytes() == b.to_bytes() == msg.to_bytes()


def test_bus_through_a_lossy_link() -> None:
    link = _link(4, latency=0.06, loss=0.25, burst=3.0)
    bus = InProcessBus(link)
    msgs = _messages(3000)
    seen = []
    for msg in msgs:
        bus.publish(msg)
        got = bus.latest(msg.stamp)
        if got is not None:
            assert msg.stamp - got.stamp >= 0.06 - 1e-9
            seen.append(got.seq)
    assert np.all(np.diff(seen) >= 0)
    # the counters are what the aerial robot sent, lost ones included
    assert bus.sent == 3000 and bus.bytes_sent == 3000 * 104
    assert link.lost > 0 and len(set(seen)) == link.delivered - link.stale


# ---- validation -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("loss", 1.0),
        ("loss", -0.1),
        ("burst", 0.5),
        ("latency", -1.0),
        ("jitter", math.nan),
        ("latency", math.inf),
    ],
)
def test_bad_values_are_refused_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ScenarioError, match=rf"disturbances\.{field}"):
        Link(**{field: value})
    with pytest.raises(ValidationError) as err:
        TypeAdapter(Link).validate_python({field: value})
    assert err.value.errors()[0]["loc"] == (field,)


def test_burst_must_allow_deliveries_at_high_loss() -> None:
    with pytest.raises(ScenarioError, match=r"disturbances\.burst"):
        Link(loss=0.9, burst=2.0)
    Link(loss=0.9, burst=9.0)
    Link(loss=0.5, burst=1.0)


def test_unknown_fields_are_refused() -> None:
    with pytest.raises(ValidationError):
        TypeAdapter(Link).validate_python({"delay": 0.1})
    assert TypeAdapter(Link).validate_python({"loss": 0.1, "burst": 2}) == Link(loss=0.1, burst=2.0)
