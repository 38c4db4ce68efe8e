"""The README's library example runs and does what it says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_library_example_drives_the_team_to_its_trajectory() -> None:
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    example = next(b for b in blocks if "robot.step(poses[i], msg)" in b)
    scope: dict = {}
    exec(compile(example.replace("print(", "_ = ("), "README example", "exec"), scope)
    from skyherd.abstraction.ellipse import abstract_error

    err = abstract_error(scope["abstract_state"](scope["q"], scope["theta"]), scope["wanted"](scope["t"])[0])
    assert np.abs(err).max() < 0.02, err
