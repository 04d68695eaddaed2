"""The spool law of valve dynamics (pneumarm.physics.spool): dead times, travel, reversal, step independence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pneumarm.physics import spool

PERIOD = 0.020  # [s]
DEAD, TRAVEL = 5e-3, 3e-3  # [s]


def trace(duty: float, timestep: float, duration: float, exact: bool, law: float = spool.LAW_LINEAR,
          dead: tuple[float, float] = (DEAD, DEAD), travel: tuple[float, float] = (TRAVEL, TRAVEL)
          ) -> tuple[np.ndarray, np.ndarray]:
    """(opening at each step's end, mean opening of each step) from rest at the exhaust position."""
    state = (0.0, 0.0, 0.0)
    steps = round(duration / timestep)
    ends, means = np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        *state, means[k] = spool.advance(*state, k * timestep, timestep, duty, PERIOD, exact, law, *dead, *travel)
        ends[k] = state[0]
    return ends, means


@pytest.mark.parametrize("exact", [False, True])
def test_a_pulse_shorter_than_the_dead_time_never_moves_the_spool(exact: bool) -> None:
    # 4 ms open per 20 ms period, against a 5 ms opening dead time.
    ends, means = trace(0.2, 1e-4, 0.2, exact)
    assert ends.max() == 0.0 and means.max() == 0.0
    # 6 ms moves it: by 1 ms of a 3 ms stroke (no closing dead time: it turns back at once).
    ends, _ = trace(0.3, 1e-4, 0.02, exact, dead=(DEAD, 0.0))
    assert ends.max() == pytest.approx(1e-3 / TRAVEL, rel=1e-9)
    assert ends[-1] == 0.0


def test_linear_stroke_and_reversal_mid_travel_follow_the_piecewise_law() -> None:
    """Open for 6.5 ms: the spool starts at 5 ms, reaches 0.5 at 6.5 ms, keeps rising for the closing
    dead time (to 0.5 + 5/3, capped at 1 after 3 ms of stroke), then falls at 1/closing_time."""
    close_travel = 6e-3
    duty = 6.5e-3 / PERIOD
    ends, _ = trace(duty, 1e-4, 0.02, exact=True, travel=(TRAVEL, close_travel))
    times = np.arange(1, len(ends) + 1) * 1e-4

    def expected(t: float) -> float:
        if t <= DEAD:
            return 0.0
        rising = min((t - DEAD) / TRAVEL, 1.0) if t <= 6.5e-3 + DEAD else 1.0
        if t <= 6.5e-3 + DEAD:
            return rising
        return max(1.0 - (t - 6.5e-3 - DEAD) / close_travel, 0.0)

    np.testing.assert_allclose(ends, [expected(t) for t in times], atol=1e-12)
    # A reversal before the end of the stroke: 5.5 ms open, a closing dead time of 0.5 ms.
    ends, _ = trace(5.5e-3 / PERIOD, 1e-4, 0.02, exact=True, dead=(DEAD, 0.5e-3))
    top = ends.max()
    assert top == pytest.approx(1e-3 / TRAVEL, rel=1e-9)  # rose for 1 ms: 5 ms dead, 0.5 + 0.5 ms moving
    k = int(np.argmax(ends))
    assert ends[k + 5] == pytest.approx(top - 0.5e-3 / TRAVEL, rel=1e-9)  # and turned back at once


def test_the_lag_law_approaches_the_command_exponentially() -> None:
    ends, means = trace(1.0, 1e-4, 0.02, exact=False, law=spool.LAW_LAG)
    times = np.arange(1, len(ends) + 1) * 1e-4
    expected = np.where(times > DEAD, -np.expm1(-(times - DEAD) / TRAVEL), 0.0)
    np.testing.assert_allclose(ends, expected, atol=1e-12)
    # The mean of a step is the integral of the exponential over it.
    k = 80  # the step [8.0, 8.1] ms
    a, b = k * 1e-4 - DEAD, (k + 1) * 1e-4 - DEAD
    mean = 1.0 - TRAVEL * (math.exp(-a / TRAVEL) - math.exp(-b / TRAVEL)) / 1e-4
    assert means[k] == pytest.approx(mean, rel=1e-12)


def test_the_mean_opening_is_exact_so_halving_the_step_changes_nothing_with_exact_edges() -> None:
    """The law is integrated in closed form: the air-weighting integral over a period is the same at any step."""
    duty = 0.4737  # edges off the step grid
    coarse_ends, coarse = trace(duty, 2e-4, 0.06, exact=True)
    fine_ends, fine = trace(duty, 1e-4, 0.06, exact=True)
    np.testing.assert_allclose(coarse_ends, fine_ends[1::2], atol=1e-12)
    np.testing.assert_allclose(coarse, 0.5 * (fine[0::2] + fine[1::2]), atol=1e-12)
    # Step edges sample the command at each step's start: each closing edge comes late by less
    # than a step (the openings fall on the grid), so the error is below one step per period.
    periods = 3
    for timestep in (4e-4, 2e-4, 1e-4, 2.5e-5):
        _, means = trace(duty, timestep, 0.06, exact=False)
        late = means.sum() * timestep - fine.sum() * 1e-4
        assert 0.0 <= late < periods * timestep


def test_an_instant_valve_follows_its_command_exactly() -> None:
    _, means = trace(0.5, 1e-4, 0.04, exact=False, dead=(0.0, 0.0), travel=(0.0, 0.0))
    states = (np.arange(400) * 1e-4 / PERIOD + 1e-9) % 1.0 < 0.5
    assert means.tolist() == states.astype(float).tolist()
