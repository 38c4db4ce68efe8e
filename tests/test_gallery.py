"""``skyherd gallery`` writes every figure of its runs and an index that shows each one."""

from __future__ import annotations

import re
from pathlib import Path

from click.testing import CliRunner

from skyherd.cli import cli, gallery, run  # noqa: F401  (importing them registers the commands)


def test_gallery_writes_the_figures_and_an_index_that_shows_them(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        cli, ["gallery", "--out", str(tmp_path), "--only", "waypoints"], catch_exceptions=False
    )
    assert res.exit_code == 0, res.output
    index = (tmp_path / "gallery.md").read_text()
    shown = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", index)
    assert {Path(s).name for s in shown} >= {"team.png", "squared_error.png", "aerial_3d.png"}
    for rel in shown:
        assert (tmp_path / rel).stat().st_size > 10_000, rel
    # the gallery keeps figures only: the run's data stay with `skyherd run`
    assert not list((tmp_path / "waypoints").glob("*.npz"))


def test_gallery_refuses_an_unknown_entry(tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["gallery", "--out", str(tmp_path), "--only", "nope"])
    assert res.exit_code == 2
    assert "no gallery entry" in res.output
