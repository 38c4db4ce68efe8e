"""``skyherd bench``: the cost of a full control step from 25 to a million robots."""

from __future__ import annotations

import json
import platform
from pathlib import Path

import click
import numpy as np
from rich.table import Table

from skyherd.cli import cli
from skyherd.cli.common import console, progress_bar, team_sizes
from skyherd.sim.bench import DEFAULT_SIZES, PHYSICS_SIZES, run_bench
from skyherd.sim.budget import max_robots


@cli.command()
@click.option(
    "--sizes",
    default=None,
    help=f"Team sizes, comma-separated (1e6 is accepted) [default: {','.join(map(str, DEFAULT_SIZES))}; "
    f"with --backend mujoco {','.join(map(str, PHYSICS_SIZES))}].",
)
@click.option("--min-time", type=float, default=1.0, show_default=True, help="Seconds of timing per size.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
@click.option(
    "--backend",
    type=click.Choice(["kinematic", "mujoco"]),
    default="kinematic",
    show_default=True,
    help="World to time: ideal kinematics, or SCARAB rigid bodies in MuJoCo (real-time factor).",
)
@click.option(
    "--avoidance",
    is_flag=True,
    default=False,
    help="Time the full step with collision avoidance (neighbour search included), N = 1e3..1e6, on the "
    "dense and the medium packing, with the time of each phase (docs/avoidance.md).",
)
@click.option(
    "--density",
    "densities",
    default=None,
    help="With --avoidance: the packings, comma-separated, of dense (the crowd's 0.44 m grid, jitter "
    "1 cm) and medium (0.55 m, jitter 5 cm) [default: both].",
)
@click.option(
    "--repeat",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="With --avoidance: time each row this many times (fresh runs) and report the median.",
)
@click.option(
    "--spacing",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="With --avoidance: one start grid of this spacing, m, instead of the two densities.",
)
@click.option(
    "--jitter",
    type=click.FloatRange(min=0.0),
    default=None,
    help="With --avoidance and --spacing: the start grid's jitter, m [default: the crowd's 0.01].",
)
@click.option(
    "--camera",
    is_flag=True,
    default=False,
    help="Instead, time the aerial camera's pipeline (render, detect, estimate) at 640 x 480 with 25 "
    "robots, and report its estimation error (needs skyherd[camera]).",
)
@click.option(
    "--transport",
    is_flag=True,
    default=False,
    help="Instead, time the launch's hop (aerial publish -> robot law -> wheel command) in a real "
    "`launch --clock wall` against a bare Zenoh fan-out of the same processes and payloads, and the step of "
    "a short lock-step launch with its split (docs/runtime.md).",
)
@click.option(
    "--robots",
    type=click.IntRange(min=1),
    default=25,
    show_default=True,
    help="With --transport: robots of the launches and subscribers of the fan-out.",
)
@click.option(
    "--rate",
    type=click.FloatRange(min=0.0, min_open=True),
    default=50.0,
    show_default=True,
    help="With --transport: broadcasts per second, Hz.",
)
@click.option(
    "--duration",
    type=click.FloatRange(min=0.0, min_open=True),
    default=4.0,
    show_default=True,
    help="With --transport: seconds of the fan-out and of the wall-clock launch.",
)
@click.option(
    "--steps",
    type=click.IntRange(min=0),
    default=200,
    show_default=True,
    help="With --transport: steps of the lock-step launch (0: skip it).",
)
def bench(
    sizes: str | None,
    min_time: float,
    json_path: Path | None,
    backend: str,
    camera: bool = False,
    avoidance: bool = False,
    spacing: float | None = None,
    jitter: float | None = None,
    densities: str | None = None,
    repeat: int = 1,
    transport: bool = False,
    robots: int = 25,
    rate: float = 50.0,
    duration: float = 4.0,
    steps: int = 200,
) -> None:
    """Time one full control step (abstraction, controller, broadcast, every robot's law, motor mapping,
    integration), in one process."""
    if camera:
        _bench_camera(min_time, json_path)
        return
    if transport:
        _bench_transport(robots, rate, duration, steps, json_path)
        return
    if avoidance:
        _bench_avoidance(sizes, min_time, json_path, spacing, jitter, densities, repeat)
        return
    if spacing is not None or jitter is not None or densities is not None or repeat != 1:
        raise click.UsageError("--spacing, --jitter, --density and --repeat apply to --avoidance only")
    if sizes is None:
        sizes = ",".join(str(n) for n in (PHYSICS_SIZES if backend == "mujoco" else DEFAULT_SIZES))
    ns = team_sizes(sizes, max_robots(), ", the largest team whose state fits in this machine's free memory")
    with progress_bar("bench", len(ns)) as advance:
        rows = run_bench(ns, min_time=min_time, progress=advance, backend=backend)
    table = Table(title=f"one full control step (median), one process, {backend} world")
    cols = (
        "N",
        "step",
        "per robot-step",
        "q += dt u (same N)",
        "real-time factor",
        "peak memory",
        "memory / robot",
    )
    for col in cols:
        table.add_column(col, justify="right")
    for r in rows:
        step = r["step_s"]
        table.add_row(
            f"{r['N']:,}",
            f"{step * 1e3:.3f} ms",
            f"{r['ns_per_robot_step'] / 1e3:.4f} us",
            f"{r['euler_s'] * 1e3:.3f} ms ({step / r['euler_s']:.0f}x)",
            f"{r['real_time_factor']:,.1f}",
            f"{r['peak_bytes'] / 2**20:.1f} MiB",
            f"{r['peak_bytes_per_robot']:.0f} B",
        )
    console.print(table)
    if backend == "mujoco":
        console.print(
            "real-time factor: simulated seconds per wall second (dt / step); MuJoCo's own memory "
            "is allocated in C and not counted above"
        )
    big = [r for r in rows if r["N"] >= 10_000]
    if len(big) >= 2:
        n = np.array([r["N"] for r in big], dtype=float)
        m = np.array([r["peak_bytes"] for r in big], dtype=float)
        slope, icpt = np.polyfit(n, m, 1)
        console.print(f"memory ~ {slope:.0f} B x N + {icpt / 2**20:.1f} MiB (least squares over N >= 1e4)")
    if json_path:
        meta = {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
            "backend": backend,
        }
        if backend == "mujoco":
            import mujoco

            meta["mujoco"] = mujoco.__version__
        json_path.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
        console.print(f"wrote {json_path}")


def _bench_camera(min_time: float, json_path: Path | None) -> None:
    from skyherd.sim.bench import bench_camera

    with console.status("timing the camera pipeline"):
        r = bench_camera(min_time=max(min_time, 1.0))
    table = Table(
        title=f"aerial camera: render + detect + estimate, {r['width']} x {r['height']}, "
        f"{r['robots']} robots, altitude {r['altitude']:.2f} m, one process"
    )
    for col in (
        "frames",
        "frames / s (median)",
        "mean",
        "best",
        "per frame",
        "RMS mu",
        "RMS theta",
        "RMS s1",
        "RMS s2",
        "fewest seen",
    ):
        table.add_column(col, justify="right")
    e = r["rms"]
    table.add_row(
        str(r["frames"]),
        f"{r['fps']:.0f}",
        f"{r['fps_mean']:.0f}",
        f"{r['fps_best']:.0f}",
        f"{r['frame_ms']:.3f} ms",
        f"{e['mu'] * 1e3:.2f} mm",
        f"{e['theta']:.4f} rad",
        f"{e['s1']:.4f}",
        f"{e['s2']:.4f}",
        str(r["n_seen_min"]),
    )
    console.print(table)
    console.print(
        "errors: single frames (no filter) against phi of the true reference points, with sensor "
        "noise and the aerial robot's own pose error"
    )
    if json_path:
        import cv2

        meta = {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "opencv": cv2.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
        }
        json_path.write_text(json.dumps({"meta": meta, "camera": r}, indent=2) + "\n")
        console.print(f"wrote {json_path}")


def _bench_transport(robots: int, rate: float, duration: float, steps: int, json_path: Path | None) -> None:
    import os
    import tempfile

    from skyherd.cli.processes import resolve_scenario
    from skyherd.runtime.transport_bench import FanoutConfig, bare_fanout, lockstep_cost, skyherd_hop

    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="skyherd-bench-") as tmp:
        with console.status(f"bare Zenoh fan-out: 1 publisher -> {robots} subscribers -> 1 collector"):
            bare = bare_fanout(FanoutConfig(subscribers=robots, rate=rate, duration=duration))
        with console.status(f"skyherd launch --clock wall, {robots} robots, {rate:g} Hz, {duration:g} s"):
            sc = resolve_scenario("waypoints", robots=robots, duration=duration, rate=rate)
            hop = skyherd_hop(sc, Path(tmp) / "wall")
        with console.status(f"bare Zenoh, the launch's messages: {robots} poses + observation -> broadcast"):
            floor = bare_fanout(
                FanoutConfig(
                    subscribers=robots,
                    rate=rate,
                    duration=duration,
                    pattern="launch",
                    pose_bytes=tuple(b or 0 for b in hop["pose_bytes"]),
                    observation_bytes=hop["observation_bytes"],
                )
            )
        lock = None
        if steps:
            with console.status(f"skyherd launch --clock sim, {robots} robots, {steps} steps"):
                sc = resolve_scenario("waypoints", robots=robots, duration=steps / rate, rate=rate)
                lock = lockstep_cost(sc, Path(tmp) / "sim")
    load1 = os.getloadavg()
    rows = (
        ("bare Zenoh: publish -> answer sent", bare["publish_to_answer_ms"]),
        ("bare Zenoh: round trip", bare["round_trip_ms"]),
        ("bare Zenoh, the launch's messages", floor["publish_to_answer_ms"]),
        ("skyherd: publish -> wheel command", hop["publish_to_command_ms"]),
    )
    table = Table(
        title=f"{robots} robots, {rate:g} Hz, {bare['processes']} processes on 127.0.0.1 "
        f"({bare['broadcast_bytes']} B broadcast, {bare['answer_bytes']} B answer)"
    )
    for col in ("hop", "p50", "p90", "p99", "max", "samples", "missed ticks"):
        table.add_column(col, justify="right")
    for name, d in rows:
        cells = [f"{d[k]:.2f} ms" if d[k] is not None else "-" for k in ("p50", "p90", "p99", "max")]
        table.add_row(name, *cells, str(d["samples"]), str(d["missed_ticks"]))
    console.print(table)
    ours, base = hop["publish_to_command_ms"], bare["publish_to_answer_ms"]
    ratio = {
        k: (ours[k] / base[k] if ours[k] is not None and base[k] else None) for k in ("p50", "p90", "p99")
    }
    console.print(
        "skyherd / bare (publish -> answer sent): "
        + ", ".join(f"{k} {'-' if v is None else f'{v:.2f}x'}" for k, v in ratio.items())
    )
    low = floor["publish_to_answer_ms"]
    over_floor = {
        k: (ours[k] / low[k] if ours[k] is not None and low[k] else None) for k in ("p50", "p90", "p99")
    }
    console.print(
        f"skyherd / bare with the launch's messages (each robot: its pose, {floor['pose_bytes_mean']:.0f} B "
        f"mean, and the broadcast in; its command and a {floor['twist_bytes']} B twist with a "
        f"{floor['attachment_bytes']} B attachment out): "
        + ", ".join(f"{k} {'-' if v is None else f'{v:.2f}x'}" for k, v in over_floor.items())
    )
    if lock is not None:
        ph = lock["phases_ms"] or {}
        split = ", ".join(f"{k} {v:.2f}" for k, v in ph.items() if k != "step")
        console.print(
            f"lock-step launch, {lock['robots']} robots, {lock['steps']} steps: "
            f"{ph.get('step', float('nan')):.2f} ms per step (mean); world's split, ms: {split}"
        )
    console.print(f"load average {load0[0]:.2f} before, {load1[0]:.2f} after, {os.cpu_count()} CPUs")
    if json_path:
        from importlib.metadata import version

        meta = {
            "python": platform.python_version(),
            "zenoh": version("eclipse-zenoh"),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "load_average_before": list(load0),
            "load_average_after": list(load1),
        }
        out = {
            "meta": meta,
            "bare": bare,
            "skyherd": hop,
            "ratio": ratio,
            "bare_launch_messages": floor,
            "ratio_to_launch_messages": over_floor,
            "lockstep": lock,
        }
        json_path.write_text(json.dumps(out, indent=2) + "\n")
        console.print(f"wrote {json_path}")


def _bench_avoidance(
    sizes: str | None,
    min_time: float,
    json_path: Path | None,
    spacing: float | None = None,
    jitter: float | None = None,
    densities: str | None = None,
    repeat: int = 1,
) -> None:
    import os

    from skyherd.sim.bench import AVOIDANCE_SIZES, DENSITIES, PHASES, run_bench_avoidance

    ns = team_sizes(sizes) if sizes else AVOIDANCE_SIZES
    names: tuple[str, ...] | None = None
    if densities is not None:
        if spacing is not None or jitter is not None:
            raise click.UsageError("--density and --spacing/--jitter exclude each other")
        names = tuple(d.strip() for d in densities.split(",") if d.strip())
        bad = [d for d in names if d not in DENSITIES]
        if bad or not names:
            raise click.BadParameter(
                f"unknown density {', '.join(bad) or repr(densities)} (choose from {', '.join(DENSITIES)})",
                param_hint="--density",
            )
    if jitter is not None and spacing is None:
        raise click.UsageError("--jitter needs --spacing")
    count = len(ns) * repeat * (len(names) if names else 1 if spacing is not None else len(DENSITIES))
    load0 = os.getloadavg()
    with progress_bar("bench --avoidance", count) as advance:
        rows = run_bench_avoidance(
            ns,
            min_time=min_time,
            progress=advance,
            spacing=spacing,
            jitter=jitter,
            densities=names,
            repeat=repeat,
        )
    load1 = os.getloadavg()
    more = f", median of {repeat} runs" if repeat > 1 else ""
    table = Table(
        title=f"full step with collision avoidance (mean over steps, rebuilds included{more}), one process"
    )
    cols = ["packing", "N", "steps", "per robot-step (wall)", "(CPU)", "acted", "triads / step", "in danger"]
    cols += ["rebuilds", "phases, ns / robot-step: wall", "CPU"]
    for col in cols:
        table.add_column(
            col, justify="right", overflow="fold", min_width=14 if col.startswith(("ph", "CPU")) else None
        )
    for r in rows:
        n = r["N"]
        table.add_row(
            r["density"],
            f"{n:,}",
            str(r["steps"]),
            f"{r['ns_per_robot_step'] / 1e3:.4f} us",
            f"{r['cpu_ns_per_robot_step'] / 1e3:.4f} us",
            f"{100 * r['acted_fraction']:.2f}%",
            f"{r['triads_per_step']:,.0f}",
            f"{100 * r['in_danger_fraction']:.1f}%",
            str(r["rebuilds"]),
            *("/".join(f"{r[key][k] / n * 1e9:.0f}" for k in PHASES) for key in ("phase_s", "phase_cpu_s")),
        )
    console.print(table)
    console.print(
        "phases: neighbours (Verlet list check and rebuilds) / select (exact distance test and acting pairs, "
        "rules 1-2) / third (rule 3) / lambda (rules 4-6 and the sum of u^) / the rest of the step (aerial "
        "estimate and controller, every robot's field, law and motors, the world)"
    )
    jit = all(r["jit"] for r in rows)
    console.print(
        f"triad rule: {'compiled (numba)' if jit else 'numpy (numba unavailable)'}; load average "
        f"{load0[0]:.2f} before, {load1[0]:.2f} after (wall time is what a loaded machine gives; CPU time is "
        "this process's own)"
    )
    if json_path:
        import numba

        meta = {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "numba": numba.__version__,
            "machine": platform.machine(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
            "avoidance": True,
            "jit": jit,
            "repeat": repeat,
            "load_average_before": list(load0),
            "load_average_after": list(load1),
        }
        json_path.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
        console.print(f"wrote {json_path}")


@cli.command()
@click.option(
    "--robots", "sizes", default="25,100,1000", show_default=True, help="Team sizes, comma-separated."
)
@click.option(
    "--trials", type=click.IntRange(min=1), default=20, show_default=True, help="Seeds 0..trials-1."
)
@click.option(
    "--modes",
    default="triads,separation+comp",
    show_default=True,
    help="Comma-separated, of triads (the default rule), separation+comp (the separation rule with the "
    "aerial robot's compensation) and separation (without it).",
)
@click.option(
    "--estimator",
    "estimators",
    default="truth",
    show_default=True,
    help="Comma-separated, of truth and tracker: the points the aerial robot compensates from.",
)
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Worker processes.")
@click.option(
    "--duration", type=click.FloatRange(min=0.0, min_open=True), default=200.0, show_default=True, help="s."
)
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None)
def jam(
    sizes: str, trials: int, modes: str, estimators: str, jobs: int, duration: float, json_path: Path | None
) -> None:
    """The crowd's shrink to 1.2 times the packing bound: how close each avoidance mode brings the team
    (final / commanded sqrt(s1 s2) at the end of the hold, 200 s), its collisions, and what avoidance did
    to the abstract state (docs/avoidance.md)."""
    from skyherd.sim.jam import MODES, aggregate, run_jam

    ns = team_sizes(sizes)
    ms = tuple(m.strip() for m in modes.split(",") if m.strip())
    es = tuple(e.strip() for e in estimators.split(",") if e.strip())
    bad = [m for m in ms if m not in MODES]
    if bad or not ms:
        raise click.BadParameter(f"unknown mode {', '.join(bad) or modes!r} (choose from {', '.join(MODES)})")
    bad = [e for e in es if e not in ("truth", "tracker")]
    if bad or not es:
        raise click.BadParameter(f"unknown estimator {', '.join(bad) or estimators!r} (truth or tracker)")
    count = len(ns) * trials * len(ms) * len(es)
    with progress_bar("jam", count) as advance:
        out = run_jam(ns, trials, ms, es, jobs=jobs, duration=duration, progress=advance)
    rows = aggregate(out)
    table = Table(title=f"crowd shrink to 1.2 s_min, {trials} seeded trials per row")
    cols = ["N", "mode", "points", "final / commanded (median, max)", "collisions", "min sep / 2 eps"]
    cols += ["shape MSE", "max |d phi u^|", "max left in a", "left / |u^|"]
    for col in cols:
        table.add_column(col, justify="right")
    for r in rows:
        sep = r["min_separation"]
        table.add_row(
            f"{r['N']:,}",
            r["mode"],
            r["estimator"],
            f"{r['shape_ratio_median']:.3f}, {r['shape_ratio_max']:.3f}",
            f"{r['collisions']:,}",
            "-" if sep is None else f"{sep / 0.4:.3f}",
            "-" if r["mse_shape"] is None else f"{r['mse_shape']:.3g}",
            f"{r['max_dphi_u_hat']:.1e}",
            f"{r['max_dphi_residual']:.1e}",
            f"{r['max_residual_over_u_hat']:.1e}",
        )
    console.print(table)
    console.print(
        "max |d phi u^|: the largest (mu, Sigma) rate (m/s, m^2/s) of the robots' avoidance terms; max left "
        "in a: of what remains in the team's motion after the aerial robot's compensation (without it, all "
        "of it); left / |u^|: its norm over |u^| (the triads': about 1e-17)"
    )
    if json_path:
        json_path.write_text(json.dumps({"rows": rows, "trials": out}, indent=2) + "\n")
        console.print(f"wrote {json_path}")
