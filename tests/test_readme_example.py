"""The README's pytest example, run as it is written there (kept equal to the README by a test)."""

from __future__ import annotations

import re
from pathlib import Path

# --- README example (between the markers, verbatim) ---
from pneumarm.motion.script import Motion, hold, move
from pneumarm.testing import assert_check_passed, assert_moves_within, assert_settled


def test_my_reach(pneumarm_run):
    motion = Motion(model="mm2_arm", steps=(
        move(2.0, extend_mm=150, lift_mm=120, label="reach"), hold(1.5),
        move(1.5, base_yaw_deg=45, wrist_roll_deg=-30, label="turn"), hold(1.5)))
    result = pneumarm_run(motion)           # also: a shipped motion name or a motion file
    assert_moves_within(result)             # each move's own tolerance (default 0.5 mm / 0.2 deg)
    assert_settled(result, within_s=1.0)    # in band at most 1 s after each move ends
    assert_check_passed(result)             # what `pneumarm run --check` checks, contacts included
# --- end of README example ---


def test_the_readme_shows_this_example() -> None:
    source = Path(__file__).read_text()
    example = source.split("# --- README example (between the markers, verbatim) ---\n")[1]
    example = example.split("# --- end of README example ---")[0].strip()
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert any(example in block for block in blocks), "README pytest example differs from tests/test_readme_example.py"
