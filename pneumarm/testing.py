"""pytest tools for accuracy checks of your own motions: a run fixture and assertion helpers.

Installed with pneumarm, this module is a pytest plugin (entry point ``pytest11``), so its
fixtures are available in any test file without imports::

    from pneumarm.motion import Motion, hold, move
    from pneumarm.testing import assert_moves_within, assert_settled

    def test_my_reach(pneumarm_run):
        motion = Motion(model="mm2_arm", steps=(move(2.0, extend_mm=150, lift_mm=80), hold(1.5)))
        result = pneumarm_run(motion)
        assert_moves_within(result)              # each move's own tolerance (0.5 mm / 0.2 deg)
        assert_settled(result, within_s=1.0)

``pneumarm_run`` takes a shipped motion name, a motion file or a :class:`~pneumarm.motion.Motion`
built in Python, simulates it in memory (no files) and returns the
:class:`~pneumarm.run.RunResult`. The helpers read ``result.summary`` and fail with a message
that lists every offending step and joint.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

__all__ = ["assert_check_passed", "assert_moves_within", "assert_no_unexpected_contacts", "assert_settled",
           "pneumarm_run", "simulate"]


def simulate(motion: Any, *, controller: Any = None, settings: Any = None, time_scale: bool | None = None,
             out: str | Path | None = None, check_capability: bool = True) -> Any:
    """Run ``motion`` (shipped name, file or :class:`~pneumarm.motion.Motion`) quietly in memory.

    Args:
        motion: The motion.
        controller: Controller instance (default: the PWM cascade with the model's settings).
        settings: :class:`~pneumarm.run.RunSettings`.
        time_scale: Stretch infeasible moves (None: the motion's own ``time_scaling``).
        out: Also write the run folder here (default: nothing is written).
        check_capability: False simulates moves beyond the arm's capability instead of refusing them.

    Returns:
        The :class:`~pneumarm.run.RunResult`.
    """
    from pneumarm.run import run_motion

    return run_motion(motion, out, controller=controller, settings=settings, progress=None, plots=False,
                      time_scale=time_scale, check_capability=check_capability)


def _unit(value: float, unit: str) -> str:
    return f"{value * 1e3:.3f} mm" if unit == "m" else f"{math.degrees(value):.3f} deg"


def _tolerance_for(record: Mapping[str, Any], tolerance: float | Mapping[str, float] | None) -> float:
    if tolerance is None:
        return float(record["tolerance"])
    if isinstance(tolerance, Mapping):
        kind = "slide" if record["unit"] == "m" else "hinge"
        return float(tolerance[kind])
    return float(tolerance)


def assert_moves_within(result: Any, tolerance: float | Mapping[str, float] | None = None) -> None:
    """Every move's error (at the end of its own settling window) is within ``tolerance``.

    Args:
        result: A :class:`~pneumarm.run.RunResult`.
        tolerance: None (each move's tolerance from the motion), one value in SI ([m] or [rad],
            applied to every joint), or ``{"slide": m, "hinge": rad}``.
    """
    moves = result.summary["moves"]
    if not moves:
        pytest.fail("the run has no moves to judge")
    misses = []
    for move in moves:
        for joint, r in move["joints"].items():
            limit = _tolerance_for(r, tolerance)
            if not abs(r["error"]) <= limit:
                misses.append(f"step {move['step']} ({move['label'] or 'move'}) {joint}: error "
                              f"{_unit(r['error'], r['unit'])} > {_unit(limit, r['unit'])}")
    if misses:
        pytest.fail("moves outside tolerance:\n  " + "\n  ".join(misses))


def assert_settled(result: Any, within_s: float) -> None:
    """Every move settles within its tolerance band no later than ``within_s`` [s] after it ends."""
    late = []
    for move in result.summary["moves"]:
        for joint, r in move["joints"].items():
            if r["settle_s"] is None or r["settle_s"] > within_s:
                when = "never" if r["settle_s"] is None else f"after {r['settle_s']:.3f} s"
                late.append(f"step {move['step']} ({move['label'] or 'move'}) {joint}: settled {when}")
    if not result.summary["moves"]:
        pytest.fail("the run has no moves to judge")
    if late:
        pytest.fail(f"moves not settled within {within_s} s:\n  " + "\n  ".join(late))


def assert_no_unexpected_contacts(result: Any) -> None:
    """No arm link touched the world (or the object outside the fingers) unless the motion allows it."""
    bad = [c for c in result.summary["contacts"] if not c["allowed"]]
    if bad:
        pytest.fail("unexpected contacts:\n  " + "\n  ".join(
            f"{c['body1']} ({c['geom1']}) with {c['body2']} ({c['geom2']}) at {c['t_start_s']:.3f}-"
            f"{c['t_end_s']:.3f} s, peak {c['peak_force_N']:.1f} N" for c in bad))


def assert_check_passed(result: Any) -> None:
    """The run passes what ``pneumarm run --check`` checks (tolerances, settling, holding joints, contacts)."""
    check = result.summary["check"]
    if not check["passed"]:
        pytest.fail("check failed:\n  " + "\n  ".join(check["failures"]))


@pytest.fixture
def pneumarm_run() -> Callable[..., Any]:
    """Factory fixture: ``pneumarm_run(motion, **options)`` runs a motion in memory (:func:`simulate`)."""
    return simulate
