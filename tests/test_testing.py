"""The pytest tools of pneumarm.testing judge a run's summary and say what failed, in display units."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest

from pneumarm.testing import assert_moves_within


def result(errors: dict[str, tuple[float, str]]) -> Any:
    """A stand-in for a RunResult whose one move ends with ``errors`` (joint: (error [m|rad], unit))."""
    joints = {j: {"error": e, "unit": u, "tolerance": 0.5e-3 if u == "m" else math.radians(0.2)}
              for j, (e, u) in errors.items()}
    return SimpleNamespace(summary={"moves": [{"step": 1, "label": "reach", "joints": joints}]})


def test_moves_within_names_each_miss_in_display_units() -> None:
    run = result({"lift": (0.8e-3, "m"), "base_yaw": (math.radians(0.1), "rad")})
    with pytest.raises(pytest.fail.Exception, match=r"step 1 \(reach\) lift: error 0.800 mm > 0.500 mm$"):
        assert_moves_within(run)
    assert_moves_within(run, {"slide": 1e-3, "hinge": math.radians(0.2)})  # tolerances by joint kind
    with pytest.raises(pytest.fail.Exception, match=r"base_yaw: error 0.100 deg > 0.057 deg"):
        assert_moves_within(run, {"slide": 1e-3, "hinge": 1e-3})
