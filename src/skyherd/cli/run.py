"""``skyherd run SCENARIO``: one run, written to a folder."""

from __future__ import annotations

from pathlib import Path

import click

from skyherd.cli import cli
from skyherd.cli.common import (
    WritablePath,
    console,
    fmt,
    mse_table,
    progress_bar,
    run_folder,
    start_warning,
    with_command_line,
)
from skyherd.sim.artifacts import artifact_count, write_run
from skyherd.sim.budget import check_budget
from skyherd.sim.profiles import PROFILES
from skyherd.sim.scenario import builtin_names, load_scenario
from skyherd.sim.simulator import Simulation


@cli.command()
@click.argument("scenario")
@click.option(
    "--out",
    "out",
    type=WritablePath(directory=True),
    default=None,
    help="Folder for the artifacts [default: runs/<scenario name>, the name made a safe folder name].",
)
@click.option("--seed", type=int, default=None, help="Random seed of the start (overrides the scenario).")
@click.option("--robots", type=int, default=None, help="Number of ground robots (overrides the scenario).")
@click.option("--duration", type=float, default=None, help="Length of the run in seconds.")
@click.option(
    "--record-every",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Record every K-th step (for long or large runs).",
)
@click.option(
    "--controller",
    type=click.Choice(["abstract", "covariance"]),
    default=None,
    help="Form of the aerial robot's abstract controller.",
)
@click.option(
    "--law",
    type=click.Choice(["lyapunov", "eq11"]),
    default=None,
    help="How each ground robot evaluates the minimum-norm field.",
)
@click.option("--v-min", type=float, default=None, help="Stepper minimum wheel speed, m/s.")
@click.option(
    "--backend",
    type=click.Choice(["kinematic", "mujoco"]),
    default=None,
    help="World that simulates the robots: ideal kinematics, or SCARAB rigid bodies in MuJoCo "
    "(overrides the scenario; needs skyherd[physics]).",
)
@click.option(
    "--estimator",
    type=click.Choice(["truth", "tracker", "camera"]),
    default=None,
    help="How the aerial robot estimates the abstract state: the truth, the overhead tracker, or its "
    "own camera (overrides the scenario; the camera needs skyherd[camera]).",
)
@click.option(
    "--render-camera",
    is_flag=True,
    default=False,
    help="With --backend mujoco and --estimator camera: draw the camera's frames with MuJoCo's "
    "offscreen renderer (EGL or OSMesa) instead of synthetically.",
)
@click.option(
    "--no-avoidance",
    "no_avoidance",
    is_flag=True,
    default=False,
    help="Turn collision avoidance off (it is on by default; docs/avoidance.md).",
)
@click.option(
    "--avoidance-method",
    type=click.Choice(["triads", "repulsion"]),
    default=None,
    help="Null-space triads (default), or the plain pairwise repulsion baseline.",
)
@click.option("--figures/--no-figures", default=True, show_default=True, help="Write the PNG figures.")
@click.option(
    "--animation/--no-animation",
    default=True,
    show_default=True,
    help="Write the animation (animation.mp4; animation.gif without ffmpeg).",
)
@click.option(
    "--profile",
    type=click.Choice(list(PROFILES)),
    default=None,
    help="A named set of disturbances (docs/disturbances.md): sensing, link, actuation.",
)
@click.option(
    "--mcap",
    "mcap_path",
    type=WritablePath(),
    default=None,
    help="Also write the run as an MCAP file of ROS 2 messages (as skyherd export does).",
)
def run(
    scenario: str,
    out: Path | None,
    seed: int | None,
    robots: int | None,
    duration: float | None,
    record_every: int,
    controller: str | None,
    law: str | None,
    v_min: float | None,
    backend: str | None,
    figures: bool,
    animation: bool,
    estimator: str | None = None,
    render_camera: bool = False,
    no_avoidance: bool = False,
    avoidance_method: str | None = None,
    mcap_path: Path | None = None,
    profile: str | None = None,
) -> None:
    """Run SCENARIO (a built-in name or a TOML file) and write trajectory.npz, summary.json and figures.

    Built-in scenarios (``skyherd scenarios`` lists them all): sinusoid (25 robots, the paper's time-varying
    trajectory), waypoints (4 robots, the paper's two way-points), crowd and wide, and the planning scenarios
    corridor, forest and doors (obstacles; the aerial robot plans the path, docs/planning.md).
    """
    sc = with_command_line(
        load_scenario(scenario),
        f"{scenario} with command-line options",
        seed=seed,
        robots=robots,
        duration=duration,
        controller=controller,
        law=law,
        v_min=v_min,
        backend=backend,
        estimator=estimator,
    )
    sc = sc.override(
        {
            "physics.render_camera": True if render_camera else None,
            "avoidance.enabled": False if no_avoidance else None,
            "avoidance.method": avoidance_method,
        },
        f"{scenario} with command-line options",
    )
    if profile is not None:
        from skyherd.sim.profiles import with_profile

        sc = with_profile(sc, profile)
    out = out or run_folder(sc.name)
    if mcap_path is not None:
        from skyherd.sim.mcap_export import check_export_ready

        check_export_ready()  # before the run, not after it
    check_budget(sc, record_every, animation=animation, figures=figures)
    start_warning(sc)
    sim = Simulation(sc, record_every=record_every)
    with progress_bar(f"{sc.name}: {sc.robots} robots", sc.steps) as advance:
        result = sim.run(progress=advance)
    total = artifact_count(result, figures, animation)
    with progress_bar(f"writing {out}/", total) as advance:
        paths = write_run(
            result, out, figures=figures, animation=animation, progress=lambda _name: advance(1)
        )
    s = result.summary
    console.print(mse_table(s, f"{sc.name}: {sc.robots} robots, {sc.duration:g} s, seed {sc.seed}"))
    console.print(
        f"min separation {s['min_separation']:.3f} m (2 epsilon = {2 * s['epsilon']:.2f} m), "
        f"collisions {s['collisions']}, broadcast {s['broadcast_bytes']} bytes, wall {s['wall_time']:.1f} s"
    )
    if s.get("contacts") is not None:
        console.print(
            f"physics ({s['backend']}): robot-robot contacts {s['contacts']} "
            f"({s['contact_pairs']} distinct pairs), real-time factor {sc.duration / s['wall_time']:.1f}"
        )
    if s.get("obstacle_contacts") is not None:
        phys = s.get("obstacle_contacts_physics")
        console.print(
            f"obstacles: robot-steps touching one {s['obstacle_contacts']}, min clearance "
            f"{s['min_obstacle_clearance']:.3f} m" + ("" if phys is None else f", physics contacts {phys}")
        )
    plan = s.get("planning")
    if plan is not None:
        colour = "green" if plan["goal_reached"] else "red"
        when = "" if plan["time_to_goal"] is None else f" at t = {plan['time_to_goal']:.1f} s"
        console.print(
            f"planning: {plan['plans']} plans (time median {fmt(plan['plan_time_median'])} s, max "
            f"{fmt(plan['plan_time_max'])} s), {plan['replans']} replans, status {plan['status']}; "
            f"[{colour}]goal reached {plan['goal_reached']}{when}[/]"
            + (f"; {plan['reason']}" if plan["reason"] else "")
        )
    est = s.get("estimation")
    if est and sc.estimator != "truth":
        rms = est["rms"]
        console.print(
            f"estimator {sc.estimator}: RMS error of a_est against phi(q) in the windows: "
            f"mu {fmt(rms['mu'])} m, "
            f"theta {fmt(rms['theta'])} rad (|s1 - s2| >= {est['theta_excluded_below']:g} (s1 + s2)), "
            f"s1 {fmt(rms['s1'])}, s2 {fmt(rms['s2'])}; robots seen min {est['n_seen_min']} "
            f"mean {est['n_seen_mean']:.1f}"
        )
    av = s.get("avoidance")
    if av is not None:
        if av["enabled"]:
            console.print(
                f"avoidance {av['method']}: acted in {100 * av['acted_fraction']:.2f}% of robot-steps, "
                f"{av['triads_per_step']:.2f} triads per step, max |d phi u_hat| "
                f"{av['null_residual_max']:.1e} ({av['null_residual_rel_max']:.1e} of |u_hat|)"
            )
        else:
            console.print("avoidance off")
    if s.get("shape_raised_steps"):
        console.print(
            f"[yellow]warning: the commanded shape was below the packing bound in "
            f"{s['shape_raised_steps']} steps and was raised to the admissible minimum "
            f"sqrt(s1 s2) = {s['admissible_min']:.4g} m^2[/]"
        )
    console.print(f"wrote {len(paths)} files to {out}/: " + ", ".join(p.name for p in paths))
    if mcap_path is not None:
        from skyherd.cli.export import export_result

        export_result(result, mcap_path, f"skyherd run {scenario}")


@cli.command()
@click.option(
    "--show", "show", default=None, help="Print one scenario's TOML (a built-in name or a file), validated."
)
def scenarios(show: str | None) -> None:
    """List the built-in scenarios (or print one, to copy and edit)."""
    from importlib import resources

    if show:
        load_scenario(show)  # a built-in name or a file, validated
        if show in builtin_names() and not Path(show).suffix:
            click.echo(resources.files("skyherd").joinpath("scenarios", f"{show}.toml").read_text())
        else:
            click.echo(Path(show).read_text(encoding="utf-8"))
        return
    for name in builtin_names():
        sc = load_scenario(name)
        click.echo(f"{name:12s} {sc.robots:4d} robots, {sc.duration:g} s, trajectory {sc.trajectory.kind}")
