"""The seeded time-step convergence of ``scripts/convergence.py --seeds``: its verdicts and its runs."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import convergence  # noqa: E402

TOLERANCE = convergence.POSITION_TOLERANCE["m"]


def _errors(mean: float, spread: float, n: int, seed: int) -> tuple[list[float], str, str]:
    values = np.random.default_rng(seed).normal(mean, spread, n)
    return values.tolist(), "error", "m"


@pytest.mark.parametrize(("shift", "spread", "verdict"), [
    (0.0, 0.05, "equivalent"),    # intervals of +-0.1 allowance around no shift
    (3.0, 0.05, "differs"),       # a bias three allowances wide, well resolved
    (0.0, 5.0, "unresolved"),     # the arm's lift moves: the seeds' spread hides a shift of one allowance
])
def test_a_shift_is_judged_against_its_interval(shift: float, spread: float, verdict: str) -> None:
    reference = {"1.lift.error": _errors(0.0, spread * TOLERANCE, 64, 1)}
    run = {"1.lift.error": _errors(shift * TOLERANCE, spread * TOLERANCE, 64, 2)}
    got, worst = convergence.compare_seeded(run, reference)
    assert got == verdict
    assert worst["worst_shift"] == pytest.approx(abs(np.mean(run["1.lift.error"][0])
                                                     - np.mean(reference["1.lift.error"][0])) / TOLERANCE)


def test_one_differing_metric_decides_and_missing_values_are_unresolved() -> None:
    reference = {"a.error": _errors(0.0, 0.05 * TOLERANCE, 32, 1), "b.error": _errors(0.0, 0.05 * TOLERANCE, 32, 3)}
    run = {"a.error": _errors(0.0, 0.05 * TOLERANCE, 32, 2), "b.error": _errors(5 * TOLERANCE, 0.05 * TOLERANCE, 32, 4)}
    assert convergence.compare_seeded(run, reference)[0] == "differs"
    never = {"a.error": ([math.nan] * 32, "error", "m")}
    assert convergence.compare_seeded(never, {"a.error": reference["a.error"]})[0] == "unresolved"
    # A metric neither run has (a joint that never overshoots) is not judged.
    both_absent = {"a.error": ([math.nan] * 32, "error", "m")}
    assert convergence.compare_seeded(both_absent, both_absent)[1]["counts"] == {
        "equivalent": 0, "unresolved": 0, "differs": 0}


@pytest.mark.slow
def test_seeded_runs_give_every_move_one_value_per_seed() -> None:
    metrics, passed, air, _ = convergence.seeded_metrics("pick_and_place", "exact", 1e-3, 2, 2e-5, 1)
    assert passed == 1.0
    assert 0.02 < air < 0.03  # kg: the arm's 25.7 g
    errors = {k: v for k, v in metrics.items() if k.endswith(".error")}
    assert len(errors) == 10  # the motion's judged joint moves
    assert all(len(values) == 2 and all(math.isfinite(x) for x in values) for values, _, _ in errors.values())
    # Two seeds of the noise give two paths.
    assert any(values[0] != values[1] for values, _, _ in errors.values())
