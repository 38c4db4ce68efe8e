"""The layering contract (pyproject.toml, ``[tool.importlinter]``) holds, and it would catch a wrong import:
a copy of the package whose ground robot imports the simulator's scenario schema breaks it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _lint(src: Path, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """Run import-linter with the project's contract on the package under ``src``."""
    contract = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    lines = ["[importlinter]", f"root_package = {contract['root_package']}"]
    for k, c in enumerate(contract["contracts"]):
        lines += [f"[importlinter:contract:{k}]", f"name = {c['name']}", f"type = {c['type']}", "layers ="]
        lines += [f"    {layer}" for layer in c["layers"]]
    config = tmp_path / "layers.ini"
    config.write_text("\n".join(lines) + "\n")
    env = {**os.environ, "PYTHONPATH": str(src)}
    code = "from importlinter.cli import lint_imports_command; lint_imports_command()"
    return subprocess.run(
        [sys.executable, "-c", code, str(config), "--no-cache"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
        check=False,
    )


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "skyherd", src / "skyherd", ignore=shutil.ignore_patterns("__pycache__"))
    return src


def test_the_package_keeps_its_layers(package_copy: Path, tmp_path: Path) -> None:
    res = _lint(package_copy, tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "1 kept, 0 broken" in res.stdout


def test_a_ground_robot_importing_the_simulator_breaks_the_contract(
    package_copy: Path, tmp_path: Path
) -> None:
    law = package_copy / "skyherd" / "ground" / "law.py"
    law.write_text(law.read_text() + "\nimport skyherd.sim.scenario  # a ground robot reading the scenario\n")
    res = _lint(package_copy, tmp_path)
    assert res.returncode != 0
    assert "skyherd.ground.law -> skyherd.sim.scenario" in res.stdout
