"""The overhead tracker (Section IV-B.3) and the estimator seam in the simulator and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skyherd.abstraction.phi import abstract_state
from skyherd.aerial.estimator import Observation, TruthEstimator
from skyherd.aerial.perception.estimators import TrackerEstimator
from skyherd.aerial.perception.filter import FilterConfig
from skyherd.aerial.perception.tracker import OverheadTracker, TrackerConfig, reference_points
from skyherd.errors import ScenarioError, SkyherdError
from skyherd.sim.compose import build_estimator
from skyherd.sim.scenario import load_scenario, parse_scenario
from skyherd.sim.simulator import Simulation


def _team(n=25, seed=0):
    rng = np.random.default_rng(seed)
    axle = rng.uniform(-2, 2, (n, 2)) * [1.0, 0.6]
    th = rng.uniform(-np.pi, np.pi, n)
    return axle, np.column_stack([np.cos(th), np.sin(th)])


def test_tracker_errors_are_about_1cm_and_1deg():
    axle, heading = _team(400)
    tr = OverheadTracker(TrackerConfig(), np.random.default_rng(1))
    pose = tr.sample(0.0, axle, heading)
    dpos = pose[:, :2] - axle
    dth = np.angle(np.exp(1j * (pose[:, 2] - np.arctan2(heading[:, 1], heading[:, 0]))))
    assert 0.009 < dpos.std() < 0.011
    assert np.radians(0.9) < dth.std() < np.radians(1.1)


def test_tracker_rate_and_dropouts():
    axle, heading = _team(200)
    tr = OverheadTracker(TrackerConfig(rate=10.0, dropout=0.25), np.random.default_rng(2))
    got = [tr.sample(k * 0.02, axle, heading) for k in range(50)]  # one second of 50 Hz control steps
    samples = [g for g in got if g is not None]
    assert len(samples) == 10
    seen = np.array([len(s) for s in samples])
    assert 0.65 * 200 < seen.mean() < 0.85 * 200


def test_tracker_estimator_is_close_to_the_truth_and_counts():
    axle, heading = _team(25, 3)
    q = axle + 0.05 * heading
    est = TrackerEstimator(
        TrackerConfig(dropout=0.2, hold=0.0), 0.05, np.random.default_rng(4), FilterConfig(kind="none")
    )
    e = est.estimate(Observation(0.0, q, np.zeros(3), heading=heading))
    truth = abstract_state(q)
    assert 10 <= e.n_seen < 25
    assert np.hypot(*(e.a[:2] - truth[:2])) < 0.3  # a missing robot biases the estimate ...
    full = TrackerEstimator(TrackerConfig(), 0.05, np.random.default_rng(4), FilterConfig(kind="none"))
    e = full.estimate(Observation(0.0, q, np.zeros(3), heading=heading))
    assert e.n_seen == 25 and np.hypot(*(e.a[:2] - truth[:2])) < 0.01  # ... a full count does not


def test_reference_points_from_poses():
    pose = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, np.pi / 2]])
    np.testing.assert_allclose(reference_points(pose, 0.05), [[1.05, 2.0], [0.0, 0.05]], atol=1e-15)


def test_build_estimator_names():
    sc = load_scenario("waypoints")
    assert isinstance(build_estimator(sc), TruthEstimator)
    assert isinstance(build_estimator(sc.with_overrides(estimator="tracker")), TrackerEstimator)
    with pytest.raises(ScenarioError, match="estimator"):
        sc.with_overrides(estimator="sonar")


def test_scenario_estimator_field_is_checked():
    data = load_scenario("waypoints").model_dump()
    data["estimator"] = "sonar"
    with pytest.raises(ScenarioError, match="estimator"):
        parse_scenario(data, "s.toml")
    data = load_scenario("waypoints").model_dump()
    data["perception"]["tracker"]["dropout"] = 1.5
    with pytest.raises(ScenarioError, match=r"perception\.tracker\.dropout"):
        parse_scenario(data, "s.toml")


def test_tracker_in_the_loop_records_counts_and_accuracy():
    sc = load_scenario("waypoints").with_overrides(estimator="tracker", duration=4.0)
    data = sc.model_dump()
    data["perception"]["tracker"]["dropout"] = 0.25
    res = Simulation(parse_scenario(data, "t")).run()
    seen = res.arrays["n_seen"]
    assert seen.max() == 4 and seen.min() < 4  # drop-outs are reported
    est = res.summary["estimation"]
    assert est["n_seen_min"] < 4
    # robots missing from a sample are carried at their last pose, so once every robot has been seen the
    # estimate stays close
    from skyherd.aerial.perception.accuracy import estimation_errors

    err = estimation_errors(res.arrays["a"], res.arrays["a_est"])
    assert np.sqrt(np.mean(err[res.arrays["t"] > 0.5, 0] ** 2)) < 0.01


def test_tracker_carries_a_missing_robot_for_hold_seconds():
    axle, heading = _team(6, 5)
    tr = OverheadTracker(TrackerConfig(rate=10.0, hold=0.25), np.random.default_rng(0))
    tr.sample(0.0, axle, heading)
    tr.config = TrackerConfig(rate=10.0, hold=0.25, dropout=0.999)  # every robot now drops out
    assert len(tr.sample(0.1, axle, heading)) < 6
    assert len(tr.tracked(0.1)) == 6 and len(tr.tracked(0.25)) == 6
    assert len(tr.tracked(0.3)) < 6


def test_cli_run_with_the_camera(tmp_path):
    pytest.importorskip("cv2")
    from click.testing import CliRunner

    from skyherd.cli import cli
    from skyherd.cli import run as _  # noqa: F401  (registers the command)

    out = tmp_path / "cam"
    r = CliRunner().invoke(
        cli,
        [
            "run",
            "sinusoid",
            "--estimator",
            "camera",
            "--duration",
            "3",
            "--robots",
            "9",
            "--out",
            str(out),
            "--no-figures",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "estimator camera" in r.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["estimator"] == "camera"
    assert set(summary["estimation"]["rms"]) == {"mu", "theta", "s1", "s2"}
    with np.load(out / "trajectory.npz") as npz:
        for key in ("t", "q", "pose", "a", "a_des", "a_est", "a_dot_cmd", "aerial", "n_seen"):
            assert key in npz.files
        assert npz["n_seen"].max() == 9


def test_estimation_figures(tmp_path):
    pytest.importorskip("cv2")
    from skyherd.sim.compose import camera_replay
    from skyherd.viz.camera_figures import write_estimation_figures

    sc = load_scenario("waypoints").with_overrides(estimator="camera", duration=2.0)
    res = Simulation(sc).run()
    paths = write_estimation_figures(res, tmp_path, camera_replay(sc))
    assert [p.name for p in paths] == ["estimate.png", "camera_view.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_cli_rejects_a_bad_camera_with_one_line(tmp_path):
    from click.testing import CliRunner

    from skyherd.cli import cli
    from skyherd.cli import run as _  # noqa: F401

    path = tmp_path / "bad.toml"
    path.write_text(
        'name = "bad"\nrobots = 4\nestimator = "camera"\n[trajectory]\nkind = "waypoints"\n'
        "points = [[1.0, 1.0, 0.5, 1.0, 0.5]]\n[perception.camera]\nfx = -200.0\n"
    )
    r = CliRunner().invoke(cli, ["run", str(path), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2
    assert "perception.camera.fx" in r.output and "Traceback" not in r.output


def test_heading_free_observation_still_works_for_truth():
    e = TruthEstimator().estimate(
        Observation(0.0, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]]), np.zeros(3))
    )
    assert e.n_seen == 3


def test_tracker_needs_headings():
    est = TrackerEstimator(TrackerConfig(), 0.05, np.random.default_rng(0))
    with pytest.raises(SkyherdError, match="headings"):
        est.estimate(Observation(0.0, np.zeros((4, 2)), np.zeros(3)))
