"""Recorded reference values: today's code reproduces the trajectories of the code before the redesign of the
ground law, the run record and the seams (commit 2ae643e), array by array, to 1e-12.

``tests/data/reference_runs.npz`` holds every K-th recorded step of each array of trajectory.npz for the five
runs below, written by that commit's ``skyherd run`` / ``skyherd launch`` with the same options. Each run is
repeated here with the current code and compared at the same steps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from skyherd.cli import cli, processes, run  # noqa: F401  (importing them registers the commands)

REFERENCE = Path(__file__).parent / "data" / "reference_runs.npz"

RUNS = {
    # name: (command line after ``skyherd``, every K-th recorded step kept in the reference)
    "sinusoid": (["run", "sinusoid", "--duration", "30"], 100),
    "crowd100": (["run", "crowd", "--robots", "100", "--duration", "20"], 100),
    "mujoco": (["run", "sinusoid", "--duration", "10", "--backend", "mujoco"], 50),
    "camera": (["run", "sinusoid", "--duration", "20", "--estimator", "camera"], 100),
    "launch8": (["launch", "sinusoid", "--robots", "8", "--duration", "10"], 50),
}


def _check(name: str, tmp_path: Path) -> None:
    args, every = RUNS[name]
    out = tmp_path / name
    res = CliRunner().invoke(cli, [*args, "--out", str(out), "--no-figures"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    ref = np.load(REFERENCE)
    keys = sorted(k.split("/", 1)[1] for k in ref.files if k.startswith(f"{name}/"))
    with np.load(out / "trajectory.npz") as got:
        assert sorted(got.files) == keys
        for key in keys:
            want, have = ref[f"{name}/{key}"], got[key][::every]
            assert have.shape == want.shape, key
            np.testing.assert_array_equal(np.isnan(have), np.isnan(want), err_msg=key)
            np.testing.assert_allclose(have, want, rtol=0, atol=1e-12, equal_nan=True, err_msg=key)


@pytest.mark.parametrize("name", ["sinusoid", "crowd100", "mujoco", "camera"])
def test_runs_reproduce_the_recorded_reference(name: str, tmp_path: Path) -> None:
    _check(name, tmp_path)


@pytest.mark.slow
def test_launch_reproduces_the_recorded_reference(tmp_path: Path) -> None:
    _check("launch8", tmp_path)
