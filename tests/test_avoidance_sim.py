"""Avoidance in the simulator and on the command line: on by default, ``--no-avoidance``, u_hat recorded
in the null space, the crowd scenario, the packing bound's warning and count, ``skyherd stress``."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from skyherd.abstraction.phi import jacobian
from skyherd.cli import bench, cli, run, stress  # noqa: F401  (register commands)
from skyherd.errors import ShapeRaisedWarning
from skyherd.sim.scenario import load_scenario, parse_scenario
from skyherd.sim.simulator import Simulation
from skyherd.sim.stress import MODES, aggregate, mse_ratio, stress_trial


def crowd(n: int = 25, duration: float = 12.0, **avoidance: object):
    data = load_scenario("crowd").model_dump()
    data.update(robots=n, duration=duration)
    data["avoidance"].update(avoidance)
    return parse_scenario(data, "test")


def test_avoidance_is_on_by_default() -> None:
    for name in ("sinusoid", "waypoints", "crowd"):
        assert load_scenario(name).avoidance.enabled


def test_crowd_starts_packed_in_danger_and_keeps_clear() -> None:
    sim = Simulation(crowd(25, 24.0))
    res = sim.run()
    q0 = res.arrays["q"][0]
    d = np.linalg.norm(q0[:, None] - q0[None], axis=2) + np.eye(q0.shape[0]) * 9
    assert 0.40 < d.min() < 2.2 * 0.2 + 0.02  # about 2.2 epsilon apart
    assert res.summary["collisions"] == 0
    assert res.summary["min_separation"] >= 2 * res.summary["epsilon"]
    uh = res.arrays["u_hat"]
    moved = [k for k in range(uh.shape[0]) if np.any(uh[k])]
    assert moved, "avoidance never acted on a packed start"
    for k in moved[:40]:
        u = uh[k]
        assert np.linalg.norm(jacobian(res.arrays["q"][k]) @ u.ravel()) <= 1e-9 * np.linalg.norm(u)
    av = res.summary["avoidance"]
    assert av["enabled"] and av["acted_fraction"] > 0 and av["null_residual_rel_max"] < 1e-9


def squeeze(enabled: bool, method: str = "triads"):
    """The packed crowd commanded to 0.7 of its admissible minimum in 10 s, the packing bound off."""
    data = load_scenario("crowd").model_dump()
    data.update(robots=25, duration=14.0)
    data["trajectory"]["keys"] = [[0.0, 0, 0, 0, 1.2, 1.2], [10.0, 0, 0, 0, 0.7, 0.7]]
    data["avoidance"].update(enabled=enabled, method=method, packing_bound=False)
    return parse_scenario(data, "squeeze")


def test_avoidance_wins_when_the_abstract_command_drives_robots_together() -> None:
    on = Simulation(squeeze(True)).run().summary
    res = Simulation(squeeze(False)).run()
    assert not np.any(res.arrays["u_hat"])
    assert res.summary["avoidance"]["enabled"] is False
    assert res.summary["collisions"] > 0
    assert on["collisions"] == 0 and on["min_separation"] >= 0.40


def test_a_shape_below_the_packing_bound_is_raised_with_a_warning_and_counted() -> None:
    data = load_scenario("sinusoid").model_dump()
    data.update(duration=1.0)
    data["trajectory"].update(s1=0.05, s2=0.04)
    sim = Simulation(parse_scenario(data, "test"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = sim.run().summary
    assert any(issubclass(w.category, ShapeRaisedWarning) for w in caught)
    assert summary["shape_raised_steps"] == sim.scenario.steps
    assert summary["admissible_min"] == pytest.approx(25 * 0.225**2 / (4 * np.pi / (2 * np.sqrt(3))))
    fine = Simulation(load_scenario("sinusoid").with_overrides(duration=1.0)).run().summary
    assert fine["shape_raised_steps"] == 0


def test_crowd_shapes_scale_with_the_team() -> None:
    small, big = crowd(25), crowd(400)
    a_small = small.build_trajectory()(100.0)[0]
    a_big = big.build_trajectory()(100.0)[0]
    np.testing.assert_allclose(a_big[3:] / a_small[3:], 400 / 25)


def test_stress_trial_and_aggregate() -> None:
    runs = [stress_trial("crowd", 9, 0, mode, duration=3.0) for mode in ("triads", "none", "repulsion")]
    rows = aggregate(runs)
    assert {r["mode"] for r in rows} == {"triads", "none", "repulsion"}
    assert all(r["trials"] == 1 for r in rows)
    assert runs[1]["null_residual_max"] == 0 and runs[1]["acted_fraction"] == 0
    ratio = mse_ratio(rows, "crowd", 9)
    assert ratio is not None and set(ratio) == {"xy", "theta", "shape"}


def invoke(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=True)


def test_cli_run_no_avoidance(tmp_path: Path) -> None:
    r = invoke(
        "run",
        "crowd",
        "--robots",
        "9",
        "--duration",
        "1",
        "--no-figures",
        "--no-avoidance",
        "--out",
        str(tmp_path / "a"),
    )
    assert r.exit_code == 0, r.output
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["avoidance"]["enabled"] is False and "shape_raised_steps" in s
    r = invoke(
        "run", "crowd", "--robots", "9", "--duration", "1", "--no-figures", "--out", str(tmp_path / "b")
    )
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["avoidance"]["enabled"] is True


def test_cli_stress_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "stress.json"
    r = invoke(
        "stress",
        "--trials",
        "1",
        "--robots",
        "9",
        "--scenarios",
        "crowd",
        "--duration",
        "2",
        "--json",
        str(out),
    )
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert len(data["rows"]) == len(data["runs"]) == len(MODES) == 4  # every mode by default
    assert "min sep" in r.output


def test_cli_stress_rejects_bad_modes_and_sizes() -> None:
    assert invoke("stress", "--modes", "magic", "--trials", "1").exit_code != 0
    assert invoke("stress", "--robots", "2", "--trials", "1").exit_code != 0


def test_cli_bench_avoidance_small(tmp_path: Path) -> None:
    out = tmp_path / "b.json"
    r = invoke("bench", "--avoidance", "--sizes", "200", "--min-time", "0", "--json", str(out))
    assert r.exit_code == 0, r.output
    row = json.loads(out.read_text())["rows"][0]
    assert row["N"] == 200 and row["steps"] >= 24 and row["in_danger_fraction"] > 0.5


def test_bench_avoidance_times_every_size_on_the_same_stretch_of_the_run() -> None:
    from skyherd.errors import ConfigurationError
    from skyherd.sim.bench import bench_avoidance

    row = bench_avoidance(100, min_time=0.0, min_steps=30, window=8, spacing=0.55, jitter=0.05)
    assert row["steps"] == 30 and row["runs"] == 4 and row["window"] == 8  # 8 + 8 + 8 + 6 steps
    eight, six = (
        bench_avoidance(100, min_time=0.0, min_steps=k, window=8, spacing=0.55, jitter=0.05) for k in (8, 6)
    )
    # each run is the same seeded run's first steps again: the triads counted are three first-8s and a first-6
    total = round(row["triads_per_step"] * 30)
    assert total == 3 * round(eight["triads_per_step"] * 8) + round(six["triads_per_step"] * 6) > 0
    assert eight["runs"] == six["runs"] == 1
    with pytest.raises(ConfigurationError, match="window"):
        bench_avoidance(100, window=0)


def test_the_simulator_applies_the_team_rule_at_the_pre_step_positions() -> None:
    """u_hat recorded by the simulator (Verlet-list sensing, block-wise driving) is the rule evaluated on
    the positions before the step, for every recorded step."""
    from skyherd.sim.team import team_avoidance

    sc = crowd(49, 24.0)
    res = Simulation(sc, record_every=5).run()
    cfg = sc.avoidance_config()
    acted = 0
    for q, uh in zip(res.arrays["q"], res.arrays["u_hat"], strict=True):
        np.testing.assert_allclose(uh, team_avoidance(q, cfg), rtol=1e-12, atol=1e-15)
        acted += int(np.any(uh))
    assert acted > 0


def test_stress_keeps_the_paper_sinusoid_and_scales_an_inadmissible_one() -> None:
    small = stress_trial("sinusoid", 25, 0, "triads", duration=0.2)
    big = stress_trial("sinusoid", 100, 0, "triads", duration=0.2)
    kept = stress_trial("sinusoid", 100, 0, "triads", duration=0.2, min_shape=None)
    assert small["shape_scale"] == 1.0
    assert big["shape_scale"] == pytest.approx(
        2 * 100 * 0.225**2 / (4 * np.pi / (2 * np.sqrt(3))) / np.sqrt(1.5)
    )
    assert big["shape_raised_steps"] == 0 and kept["shape_raised_steps"] > 0


def test_a_scenario_with_too_short_a_sensing_radius_is_refused_by_name() -> None:
    from skyherd.errors import ScenarioError

    data = load_scenario("crowd").model_dump()
    data["avoidance"]["sensing_radius"] = 1.0
    with pytest.raises(ScenarioError, match=r"avoidance\.sensing_radius"):
        parse_scenario(data, "bad.toml")
    data["avoidance"].update(sensing_radius=None, method="magic")
    with pytest.raises(ScenarioError, match=r"avoidance\.method"):
        parse_scenario(data, "bad.toml")


def test_stress_in_worker_processes_gives_the_same_trials() -> None:
    from skyherd.sim.stress import run_stress

    args = (("crowd",), (6,), 2, ("triads", "none"), 1.0)
    one = run_stress(*args)
    two = run_stress(*args, jobs=2)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
    np.testing.assert_equal(strip(one), strip(two))  # NaN-aware: a 1 s run has no MSE window
    assert [(r["seed"], r["mode"]) for r in two] == [(0, "triads"), (0, "none"), (1, "triads"), (1, "none")]


def test_an_interrupted_stress_run_resumes_from_its_checkpoint(tmp_path) -> None:
    from skyherd.sim.stress import run_stress

    ckpt = tmp_path / "stress.trials.jsonl"
    first = run_stress(("crowd",), (6,), 1, ("triads",), 1.0, checkpoint=ckpt)
    assert len(ckpt.read_text().splitlines()) == 1
    with ckpt.open("a") as f:  # a run killed while writing leaves a torn line
        f.write('{"key": "[\\"crowd\\"')
    ran = []
    both = run_stress(("crowd",), (6,), 2, ("triads",), 1.0, progress=ran.append, checkpoint=ckpt)
    assert ran == [1, 1]  # one trial taken from the file, one run
    np.testing.assert_equal(both[0], first[0])  # the stored trial, wall time and all (NaN-aware)
    assert both[1]["seed"] == 1
    fresh = run_stress(("crowd",), (6,), 2, ("triads",), 1.0)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]  # noqa: E731
    np.testing.assert_equal(strip(both), strip(fresh))


def test_a_scaled_sinusoid_starts_as_much_wider_than_its_command_as_the_paper_one() -> None:
    from skyherd.abstraction import abstract_state
    from skyherd.sim.compose import initial_poses
    from skyherd.sim.stress import trial_scenario

    def widening(n: int) -> tuple[float, float]:
        sc, scale = trial_scenario("sinusoid", n, 0, "none")
        a = abstract_state(initial_poses(sc, np.random.default_rng(0))[:, :2])
        tr = sc.trajectory
        return float(np.sqrt(a[3] * a[4] / (tr.s1 * tr.s2))), scale

    (paper, one), (big, scale) = widening(25), widening(400)
    assert one == 1.0 and scale > 4.0
    assert big == pytest.approx(paper, rel=0.15)


@pytest.mark.parametrize("seed", range(4))
def test_the_separation_monitor_equals_the_nearest_neighbour_distances(seed: int) -> None:
    from skyherd.sim.metrics import SeparationMonitor, nearest_neighbour_distances

    rng = np.random.default_rng(seed)
    q = rng.uniform(-3, 3, (60, 2))
    mon = SeparationMonitor(0.4, radius=0.8, skin=0.1)
    for k in range(40):  # drifting, sometimes sparse (no pair within 0.8 m), sometimes overlapping
        q = q * (0.97 if k < 20 else 1.03) + rng.normal(0, 0.01, q.shape)
        nn = nearest_neighbour_distances(q)
        sep, hit = mon.measure(q)
        assert sep == pytest.approx(float(nn.min()), rel=1e-12)
        assert hit == int(np.count_nonzero(nn < 0.4))


@pytest.mark.parametrize("spacing", [1.0, 2.0])
def test_the_separation_monitor_is_exact_for_a_sparse_team(spacing: float) -> None:
    """Robots farther apart than the monitor's radius: its wider list (twice the radius) answers at 1 m,
    the k-d tree at 2 m; both give the nearest-neighbour distance."""
    from skyherd.sim.metrics import SeparationMonitor, nearest_neighbour_distances

    rng = np.random.default_rng(5)
    q = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(-1, 2) * spacing
    mon = SeparationMonitor(0.4, radius=0.8, skin=0.1)
    for _ in range(30):  # a drift of 0.2 m in all (the lists rebuilt), no pair nearer than 0.8 m
        q = q + rng.normal(0, 0.005, q.shape) + 0.007
        nn = nearest_neighbour_distances(q)
        sep, hit = mon.measure(q)
        assert sep == float(nn.min()) and hit == 0
    assert mon.sensor.pairs(q).shape[0] == 0
    assert (mon.wide.pairs(q).shape[0] > 0) == (spacing == 1.0)
