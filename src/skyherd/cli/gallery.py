"""``skyherd gallery``: every figure of the representative runs, written into one folder with an index page.

The runs: the paper's sinusoid (with its animation), the paper's two way-points, the 100-robot crowd, the
way-points with the aerial camera in the loop, and the way-points as separate processes (``launch``). The
index (``gallery.md`` in the folder) shows every figure under its run's command line.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import click

from skyherd.cli import cli
from skyherd.cli.common import console, progress_bar

FIGURES = (".png", ".mp4", ".gif")


@dataclass(frozen=True)
class Entry:
    name: str
    title: str
    argv: tuple[str, ...]
    """The command line after ``skyherd`` (without ``--out``)."""
    animation: bool = False


ENTRIES = (
    Entry("sinusoid", "The paper's sinusoid, 25 robots (Figs. 4(a)-(e), 5)", ("run", "sinusoid"), True),
    Entry("waypoints", "The paper's two way-points, 4 robots (Figs. 4(f)-(j), 6)", ("run", "waypoints")),
    Entry(
        "crowd", "The crowd: 100 robots packed, grown, turned, squeezed", ("run", "crowd", "--robots", "100")
    ),
    Entry(
        "camera",
        "The way-points, the aerial camera in the loop",
        ("run", "waypoints", "--estimator", "camera"),
    ),
    Entry(
        "launch",
        "The way-points as separate processes over Zenoh",
        ("launch", "waypoints", "--duration", "30"),
    ),
)


def _write_index(out: Path, done: list[tuple[Entry, list[Path], float]]) -> Path:
    lines = [
        "# Figure gallery",
        "",
        "Every figure of the representative runs, as `skyherd run` and `skyherd launch` write them.",
        "Regenerate the page with `python3 dev.py skyherd gallery` (each run's folder is written anew).",
        "",
    ]
    for entry, files, seconds in done:
        command = f"`skyherd {' '.join(entry.argv)}` ({seconds:.0f} s to run and draw)"
        lines += [f"## {entry.title}", "", command, ""]
        for f in files:
            rel = f.relative_to(out)
            if f.suffix == ".png":
                lines += [f"![{entry.name}: {f.stem}]({rel.as_posix()})", ""]
            elif f.suffix in (".mp4", ".gif"):
                lines += [f"Animation: [{rel.as_posix()}]({rel.as_posix()})", ""]
    index = out / "gallery.md"
    index.write_text("\n".join(lines))
    return index


@cli.command()
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("docs/gallery"),
    show_default=True,
    help="Folder for the figures and the index page.",
)
@click.option(
    "--only", multiple=True, help="Run only these entries (repeatable): " + ", ".join(e.name for e in ENTRIES)
)
def gallery(out: Path, only: tuple[str, ...]) -> None:
    """Write every figure of the representative runs (sinusoid, way-points, crowd, camera, launch) into OUT,
    with an index page, gallery.md."""
    from click.testing import CliRunner

    from skyherd.errors import ScenarioError

    unknown = set(only) - {e.name for e in ENTRIES}
    if unknown:
        raise ScenarioError(
            f"--only: no gallery entry {sorted(unknown)} (entries: {[e.name for e in ENTRIES]})"
        )
    entries = [e for e in ENTRIES if not only or e.name in only]
    out.mkdir(parents=True, exist_ok=True)
    done: list[tuple[Entry, list[Path], float]] = []
    with progress_bar("gallery", len(entries)) as advance:
        for entry in entries:
            folder = out / entry.name
            if folder.exists():
                shutil.rmtree(folder)  # one run's figures, none left from an earlier one
            argv = [*entry.argv, "--out", str(folder)]
            if not entry.animation:
                argv.append("--no-animation")
            t0 = time.perf_counter()
            res = CliRunner().invoke(cli, argv, catch_exceptions=False)
            if res.exit_code != 0:
                raise click.ClickException(f"skyherd {' '.join(argv)} failed:\n{res.output[-2000:]}")
            files = sorted(p for p in folder.iterdir() if p.suffix in FIGURES)
            for p in folder.iterdir():  # the gallery keeps the figures; the data stay with `skyherd run`
                if p.suffix not in FIGURES:
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
            done.append((entry, files, time.perf_counter() - t0))
            advance(1)
    index = _write_index(out, done)
    console.print(f"wrote {sum(len(f) for _, f, _ in done)} figures and {index}")
