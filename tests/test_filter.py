"""The ellipse filter: no pi/2 flips and no lag blow-up when s1 and s2 cross (Section IV-D)."""

from __future__ import annotations

import numpy as np
import pytest

from skyherd.abstraction.ellipse import abstract_error, from_covariance, to_covariance, wrap_half_pi
from skyherd.aerial.perception.filter import EllipseFilter, FilterConfig
from skyherd.errors import SkyherdError

DT = 0.02
THETA0 = 0.3


def crossing(seconds: float = 20.0, noise: float = 0.01, seed: int = 0):
    """A team that turns from s1 > s2 to s1 < s2 through a circle at t = seconds / 2, its orientation
    fixed at THETA0 and its mean moving at 0.1 m/s; measurements are noisy covariances read in the
    major-axis convention (so their theta jumps by pi/2 at the crossing, as a raw estimator's does)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, DT)
    frac = t / seconds
    truth = np.column_stack([0.1 * t, 0.05 * t, np.full_like(t, THETA0), 1.0 - 0.5 * frac, 0.5 + 0.5 * frac])
    meas = []
    for a in truth:
        mu, sig = to_covariance(a)
        e = rng.normal(0.0, noise, 3)
        sig = sig + np.array([[e[0], e[1]], [e[1], e[2]]])
        meas.append(from_covariance(mu + rng.normal(0.0, noise, 2), sig))
    return t, truth, np.array(meas)


def run(filt: EllipseFilter, t, meas):
    return np.array([filt.update(ti, m) for ti, m in zip(t, meas, strict=True)])


def test_raw_measurements_flip_at_the_crossing():
    """The premise: read raw, theta jumps by about pi/2 where s1 and s2 cross."""
    _, _, meas = crossing()
    assert np.abs(np.diff(meas[:, 2])).max() > 1.0


@pytest.mark.parametrize("kind", ["alpha-beta", "first-order"])
def test_filter_through_s1_equal_s2(kind):
    t, truth, meas = crossing()
    out = run(EllipseFilter(FilterConfig(kind=kind, tau=0.3)), t, meas)
    err = abstract_error(out, truth)
    away = np.abs(truth[:, 3] - truth[:, 4]) > 0.1 * (truth[:, 3] + truth[:, 4])
    # the ellipse is followed on both sides of the crossing
    assert np.abs(err[away, 2]).max() < 0.08
    assert np.sqrt(np.mean(err[away, 2] ** 2)) < 0.03
    # no pi/2 flip anywhere: theta moves by far less than pi/4 in any step, and smoothly away from the
    # circle (near it theta is undefined and may drift, continuously, to another description)
    step = np.abs(np.diff(out[:, 2]))
    assert step.max() < 0.4
    assert step[away[1:] & away[:-1]].max() < 0.05
    # the ellipse itself (s1, s2 on the matching description) is followed throughout, circle included
    assert np.abs(err[:, 3:]).max() < 0.05
    lag = 0.1 * 0.3 if kind == "first-order" else 0.0
    assert np.sqrt(np.mean(err[away, 0] ** 2 + err[away, 1] ** 2)) < lag + 0.01


def test_a_low_pass_on_theta_itself_fails_there():
    """What the filter avoids: smoothing theta read raw turns the pi/2 jump into a long wrong rotation."""
    t, truth, meas = crossing()
    theta = np.empty(len(t))
    theta[0] = meas[0, 2]
    k = 1 - np.exp(-DT / 0.3)
    for i in range(1, len(t)):
        theta[i] = theta[i - 1] + k * (meas[i, 2] - theta[i - 1])
    wrong = np.abs(wrap_half_pi(theta - truth[:, 2]))
    assert wrong.max() > 0.5


def test_alpha_beta_has_no_lag_on_a_steady_ramp():
    t = np.arange(0.0, 10.0, DT)
    truth = np.column_stack([0.2 * t, -0.1 * t, 0.02 * t, 1.5 + 0.01 * t, np.full_like(t, 0.7)])
    out_ab = run(EllipseFilter(FilterConfig("alpha-beta", 0.3)), t, truth)
    out_fo = run(EllipseFilter(FilterConfig("first-order", 0.3)), t, truth)
    late = t > 5.0
    e_ab = abstract_error(out_ab[late], truth[late])
    e_fo = abstract_error(out_fo[late], truth[late])
    assert np.abs(e_ab[:, :2]).max() < 1e-6  # mu is linear in m: followed exactly
    assert np.abs(e_ab[:, 2:]).max() < 1e-3  # a steady turn is only nearly linear in Sigma
    assert np.hypot(e_fo[:, 0], e_fo[:, 1]).max() > 0.05  # a first-order filter lags by v tau


def test_noise_is_reduced():
    t, truth, meas = crossing(noise=0.02, seed=3)
    out = run(EllipseFilter(FilterConfig("alpha-beta", 0.3)), t, meas)
    raw = abstract_error(meas, truth)
    filt = abstract_error(out, truth)
    assert np.sqrt(np.mean(filt[:, 3] ** 2)) < 0.6 * np.sqrt(np.mean(raw[:, 3] ** 2))


def test_before_and_between_measurements():
    f = EllipseFilter(FilterConfig("alpha-beta", 0.2))
    assert np.isnan(f.update(0.0, None)).all()
    a = np.array([1.0, 2.0, 0.4, 2.0, 1.0])
    np.testing.assert_allclose(f.update(0.02, a), a)
    for k in range(2, 20):
        np.testing.assert_allclose(f.update(0.02 * k, a if k % 3 == 0 else None), a, atol=1e-12)


@pytest.mark.parametrize("kw, words", [({"tau": 0.0}, "tau"), ({"kind": "kalman"}, "kind")])
def test_bad_filter_config(kw, words):
    with pytest.raises(SkyherdError, match=words):
        FilterConfig(**kw)


def test_a_run_whose_team_crosses_s1_equal_s2():
    """In the loop: a team driven from s1 > s2 to s1 < s2 at a fixed orientation passes through a circle;
    the broadcast estimate (tracker, filtered) never flips and the team still reaches the target."""
    from skyherd.aerial.perception.accuracy import estimation_errors
    from skyherd.sim.scenario import load_scenario, parse_scenario
    from skyherd.sim.simulator import Simulation

    data = load_scenario("waypoints").model_dump()
    data.update(robots=9, duration=30.0, estimator="tracker", seed=2)
    data["start"].update(spacing=0.9, jitter=0.05)
    data["trajectory"] = {
        "kind": "waypoints",
        "hold": 15.0,
        "points": [(0.0, 0.0, 0.0, 1.0, 0.5), (0.0, 0.0, 0.0, 0.5, 1.0)],
    }
    data["metrics"]["settle"] = 10.0
    res = Simulation(parse_scenario(data, "crossing")).run()
    a, est, t = res.arrays["a"], res.arrays["a_est"], res.arrays["t"]
    second = t >= 15.0
    gap = a[:, 3] - a[:, 4]
    assert gap[(t > 10) & (t < 15)].min() > 0.2 and gap[t > 25].max() < -0.2  # it did cross
    # no pi/2 flip of the broadcast theta: it moves fast only where the team is nearly round (where theta is
    # undefined, and the law's theta term vanishes with (s1 - s2) / (s1 + s2))
    step = np.abs(np.diff(est[:, 2]))
    round_ = np.abs(gap) < 0.1 * (a[:, 3] + a[:, 4])
    later = t[1:] > 1.0
    assert step[later].max() < np.pi / 4
    assert step[later & ~round_[1:] & ~round_[:-1]].max() < 0.05
    err = estimation_errors(a, est)
    away = second & np.isfinite(err[:, 1])
    assert np.sqrt(np.nanmean(err[away, 1] ** 2)) < 0.05
    assert np.sqrt(np.mean(err[second, 2] ** 2 + err[second, 3] ** 2)) < 0.03
    assert res.summary["mse"]["shape"] < 0.005 and res.summary["mse"]["theta"] < 0.01
