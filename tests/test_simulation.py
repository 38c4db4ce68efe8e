"""Closed-loop behaviour of the whole system on the kinematic world, and the run artifacts."""

from __future__ import annotations

import numpy as np
import pytest

from skyherd.abstraction import abstract_state, to_covariance, velocity_field
from skyherd.abstraction.ellipse import abstract_error
from skyherd.sim.artifacts import write_run
from skyherd.sim.scenario import load_scenario, parse_scenario
from skyherd.sim.simulator import Simulation


def _scenario(points, hold=30.0, robots=9, v_min=0.0, form="abstract", seed=3, spacing=1.0, **extra):
    data = {
        "name": "test",
        "robots": robots,
        "duration": hold * len(points),
        "dt": 0.05,
        "seed": seed,
        "start": {"kind": "grid", "spacing": spacing, "jitter": 0.05},
        "robot": {"v_min": v_min},
        "controller": {"form": form},
        "trajectory": {"kind": "waypoints", "points": points, "hold": hold},
        "metrics": {"settle": hold / 2},
    }
    data.update(extra)
    return parse_scenario(data)


def _final_error(result) -> np.ndarray:
    return np.abs(abstract_error(result.arrays["a"][-1], result.arrays["a_des"][-1]))


@pytest.mark.parametrize("form", ["abstract", "covariance"])
@pytest.mark.parametrize(
    "target",
    [
        [1.0, -0.5, 0.2, 0.4, 1.2],  # s1 < s2
        [0.0, 0.0, 1.4, 1.2, 0.3],  # theta far from the start
        [0.5, 0.5, -1.2, 0.3, 1.5],  # both
        [0.0, 1.0, 0.0, 0.8, 0.8],  # a circle
    ],
)
def test_converges_to_targets(form: str, target: list[float]) -> None:
    res = Simulation(_scenario([target], form=form)).run()
    a = res.arrays["a"][-1]
    mu, sig = to_covariance(a)
    mu_des, sig_des = to_covariance(target)
    np.testing.assert_allclose(mu, mu_des, atol=1e-3)
    np.testing.assert_allclose(sig, sig_des, atol=1e-3)
    if target[3] != target[4]:  # theta is only defined off a circle
        assert _final_error(res)[2] < 1e-2
    assert res.summary["collisions"] == 0


@pytest.mark.parametrize("form", ["abstract", "covariance"])
def test_passes_through_a_circle(form: str) -> None:
    """From elongated along x to elongated along y without rotating: s1 and s2 cross."""
    pts = [[0.0, 0.0, 0.0, 1.5, 0.5], [0.0, 0.0, 0.0, 0.5, 1.5]]
    res = Simulation(_scenario(pts, form=form)).run()
    a = res.arrays["a"]
    gap = a[:, 3] - a[:, 4]
    assert (gap.max() > 0.9 and gap.min() < -0.9) or abs(gap).min() < 0.05
    # the estimate never jumps by pi/2 between steps
    assert np.abs(np.diff(res.arrays["a_est"][:, 2])).max() < 0.5
    err = _final_error(res)
    assert err.max() < 1e-2, err
    _, sig = to_covariance(a[-1])
    _, sig_des = to_covariance(pts[-1])
    np.testing.assert_allclose(sig, sig_des, atol=1e-3)


def test_stepper_minimum_costs_steady_state_error_but_stays_bounded() -> None:
    ideal = Simulation(_scenario([[1.0, 1.0, 0.5, 1.0, 0.5]], v_min=0.0)).run().summary["mse"]
    stepper = Simulation(_scenario([[1.0, 1.0, 0.5, 1.0, 0.5]], v_min=0.03)).run().summary["mse"]
    assert ideal["xy"] < 1e-8
    assert ideal["xy"] < stepper["xy"] < 1e-3


def test_run_is_deterministic_for_a_seed() -> None:
    sc = _scenario([[1.0, 1.0, 0.5, 1.0, 0.5]], hold=5.0)
    a = Simulation(sc).run().arrays["q"]
    b = Simulation(sc).run().arrays["q"]
    c = Simulation(sc.with_overrides(seed=4)).run().arrays["q"]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.fixture(scope="module")
def sinusoid_run(tmp_path_factory):
    sc = load_scenario("sinusoid").with_overrides(duration=30.0)
    res = Simulation(sc).run()
    out = tmp_path_factory.mktemp("run")
    write_run(res, out, figures=True, animation=False)
    return res, out


def test_artifacts_are_written(sinusoid_run) -> None:
    _res, out = sinusoid_run
    import json

    for name in ("trajectory.npz", "summary.json", "team.png", "squared_error.png", "aerial_3d.png"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "scenario",
        "N",
        "seed",
        "dt",
        "epsilon",
        "delta",
        "v_min",
        "mse",
        "window",
        "mse_whole_run",
        "min_separation",
        "collisions",
        "wall_time",
    ):
        assert key in summary
    assert set(summary["mse"]) == {"xy", "theta", "shape"}
    data = np.load(out / "trajectory.npz")
    t, n = data["t"].shape[0], summary["N"]
    shapes = {
        "q": (t, n, 2),
        "pose": (t, n, 3),
        "a": (t, 5),
        "a_des": (t, 5),
        "a_est": (t, 5),
        "a_dot_cmd": (t, 5),
        "u_tilde": (t, n, 2),
        "u_hat": (t, n, 2),
        "aerial": (t, 3),
    }
    for key, shape in shapes.items():
        assert data[key].shape == shape, key


def test_recorded_a_is_phi_of_recorded_q(sinusoid_run) -> None:
    _, out = sinusoid_run
    data = np.load(out / "trajectory.npz")
    for k in range(0, data["t"].shape[0], 97):
        recomputed = abstract_state(data["q"][k], theta_ref=data["a"][k, 2])
        np.testing.assert_allclose(recomputed, data["a"][k], atol=1e-10)


def test_recorded_u_tilde_is_eq11_on_the_broadcast(sinusoid_run) -> None:
    _, out = sinusoid_run
    data = np.load(out / "trajectory.npz")
    for k in range(0, data["t"].shape[0], 53):
        u = velocity_field(data["q"][k], data["a_est"][k], data["a_dot_cmd"][k])
        np.testing.assert_allclose(data["u_tilde"][k], u, atol=1e-12)


def test_reference_points_follow_the_axle_and_offset(sinusoid_run) -> None:
    res, _ = sinusoid_run
    pose, q = res.arrays["pose"], res.arrays["q"]
    off = res.robot.offset
    np.testing.assert_allclose(
        pose[..., :2] + off * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], -1), q, atol=1e-12
    )


def test_aerial_robot_flies_over_the_mean(sinusoid_run) -> None:
    res, _ = sinusoid_run
    aerial, a = res.arrays["aerial"], res.arrays["a"]
    assert abs(aerial[-1, 2] - 3.0) < 0.01
    assert np.linalg.norm(aerial[-1, :2] - a[-1, :2]) < 0.2


def test_record_every_subsamples_consistently() -> None:
    sc = _scenario([[1.0, 1.0, 0.5, 1.0, 0.5]], hold=5.0)
    full = Simulation(sc).run()
    sub = Simulation(sc, record_every=7).run()
    np.testing.assert_array_equal(sub.arrays["q"], full.arrays["q"][::7])
    assert sub.summary["mse"] == full.summary["mse"]
