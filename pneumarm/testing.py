"""pytest tools for accuracy checks of your own motions: a run fixture and assertion helpers.

Installed with pneumarm, this module is a pytest plugin (entry point ``pytest11``), so its
fixtures are available in any test file without imports::

    from pneumarm.motion.script import Motion, hold, move
    from pneumarm.testing import assert_moves_within, assert_settled

    def test_my_reach(pneumarm_run):
        motion = Motion(model="mm2_arm", steps=(move(2.0, extend_mm=150, lift_mm=80), hold(1.5)))
        result = pneumarm_run(motion)
        assert_moves_within(result)              # each move's own tolerance (0.5 mm / 0.2 deg)
        assert_settled(result, within_s=1.0)

``pneumarm_run`` takes a shipped motion name, a motion file or a :class:`~pneumarm.motion.script.Motion`
built in Python, simulates it in memory (no files) and returns the
:class:`~pneumarm.experiment.run.RunResult`. The helpers read ``result.summary`` and fail with a message
that lists every offending step and joint.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

__all__ = ["assert_check_passed", "assert_moves_within", "assert_no_unexpected_contacts", "assert_settled",
           "pneumarm_run", "random_arm_motion", "simulate"]


def simulate(motion: Any, *, controller: Any = None, settings: Any = None, time_scale: bool | None = None,
             out: str | Path | None = None, check_capability: bool = True) -> Any:
    """Run ``motion`` (shipped name, file or :class:`~pneumarm.motion.script.Motion`) quietly in memory.

    Args:
        motion: The motion.
        controller: Controller instance (default: the PWM cascade with the model's settings).
        settings: :class:`~pneumarm.experiment.run.RunSettings`.
        time_scale: Stretch infeasible moves (None: the motion's own ``time_scaling``).
        out: Also write the run folder here (default: nothing is written).
        check_capability: False simulates moves beyond the arm's capability instead of refusing them.

    Returns:
        The :class:`~pneumarm.experiment.run.RunResult`.
    """
    from pneumarm.experiment.run import run_motion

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
        result: A :class:`~pneumarm.experiment.run.RunResult`.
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


def _collides(model: Any, data: Any, start: dict[str, float], target: dict[str, float]) -> bool:
    """Whether a finger comes within 20 mm of the table or the block along a joint-space move."""
    import mujoco
    import numpy as np

    pads = {model.geom("finger_left_pad").id, model.geom("finger_right_pad").id}
    for s in np.linspace(0.0, 1.0, 50):
        for joint in target:
            data.qpos[model.joint(joint).qposadr[0]] = start[joint] + s * (target[joint] - start[joint])
        mujoco.mj_kinematics(model, data)
        for pad in pads:
            for other in (model.geom("table_top").id, model.geom("object").id):
                if mujoco.mj_geomDistance(model, data, pad, other, 0.05, None) < 0.02:
                    return True
    return False


def random_arm_motion(seed: int, moves: int = 4, hold_s: float = 1.5) -> Any:
    """A seeded random motion of the ``mm2_arm`` scene over its whole workspace.

    Each move sends all four positioning joints at once to uniform random targets within
    their ranges, with a uniform random duration in [0.4, 2.5] s (often beyond the arm's
    capability: run it time-scaled), followed by a hold of ``hold_s`` [s]. Targets are
    reachable: the fingers stay 20 mm clear of the table top and the block along the whole
    joint-space move (a target that would not is drawn again).

    Args:
        seed: Seed of the draws.
        moves: Number of moves.
        hold_s: Hold after each move in [s].

    Returns:
        The :class:`~pneumarm.motion.script.Motion` (``source`` = ``"random-<seed>"``).
    """
    import mujoco
    import numpy as np

    from pneumarm.model.loader import load_model
    from pneumarm.motion.script import Motion, hold, move

    rng = np.random.default_rng(seed)
    model = load_model("mm2_arm").model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    current = {j: float(data.qpos[model.joint(j).qposadr[0]]) for j in ("base_yaw", "lift", "extend", "wrist_roll")}
    steps = []
    while len(steps) < 2 * moves:
        targets = {"base_yaw": math.radians(rng.uniform(-150, 150)), "lift": rng.uniform(0.0, 0.15),
                   "extend": rng.uniform(0.0, 0.2), "wrist_roll": math.radians(rng.uniform(-90, 90))}
        if _collides(model, data, current, targets):
            continue
        steps += [move(float(rng.uniform(0.4, 2.5)), **targets), hold(hold_s)]
        current = targets
    return Motion(model="mm2_arm", steps=tuple(steps), source=f"random-{seed}")


@pytest.fixture
def pneumarm_run() -> Callable[..., Any]:
    """Factory fixture: ``pneumarm_run(motion, **options)`` runs a motion in memory (:func:`simulate`)."""
    return simulate
