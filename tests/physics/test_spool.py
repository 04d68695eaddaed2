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


# --- the spring-centred spool of a closed-centre 5/3 valve ------------------------------------------

def centred_trace(signal: float | np.ndarray, timestep: float, duration: float, exact: bool = True,
                  law: float = spool.LAW_LINEAR, dead: tuple[float, float] = (DEAD, DEAD),
                  travel: tuple[float, float] = (TRAVEL, TRAVEL)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position at each step's end, mean fill and mean exhaust opening of each step) from the centre.

    ``signal``: the signed command u, constant or one value per step.
    """
    steps = round(duration / timestep)
    signals = np.broadcast_to(np.asarray(signal, dtype=float), (steps,))
    state = (0.0, 0.0, 0.0)
    ends, fills, vents = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        *state, fills[k], vents[k] = spool.advance_centred(*state, k * timestep, timestep, float(signals[k]), PERIOD,
                                                           exact, law, *dead, *travel)
        ends[k] = state[0]
    return ends, fills, vents


@pytest.mark.parametrize("law", [spool.LAW_LINEAR, spool.LAW_LAG])
@pytest.mark.parametrize("duty", [0.2, 0.3, 0.55, 0.8, 1.0])
def test_towards_one_side_the_centred_spool_moves_as_the_3way_spool(duty: float, law: float) -> None:
    """From the centre to one side and back is the 2-position spool's stroke from exhaust to fill, bit for bit."""
    ends, means = trace(duty, 1e-4, 0.1, exact=True, law=law)
    centred, fills, vents = centred_trace(duty, 1e-4, 0.1, law=law)
    assert np.array_equal(centred, ends) and np.array_equal(fills, means)
    assert not vents.any()
    # The other side is its mirror image.
    mirrored, fills2, vents2 = centred_trace(-duty, 1e-4, 0.1, law=law)
    assert np.array_equal(mirrored, -ends) and np.array_equal(vents2, means) and not fills2.any()


def test_a_pulse_shorter_than_the_dead_time_leaves_the_centred_spool_closed() -> None:
    for signal in (0.2, -0.2):  # 4 ms per 20 ms period against a 5 ms dead time
        ends, fills, vents = centred_trace(signal, 1e-4, 0.2)
        assert not ends.any() and not fills.any() and not vents.any()


@pytest.mark.parametrize("law", [spool.LAW_LINEAR, spool.LAW_LAG])
def test_a_reversal_through_the_centre_splits_fill_and_exhaust_exactly(law: float) -> None:
    """Held at +1, then at -1: after the dead time the spool crosses the centre; the shares follow the law."""
    timestep, flip = 1e-4, 0.03
    steps = round(0.06 / timestep)
    signal = np.where(np.arange(steps) * timestep < flip - 1e-12, 1.0, -1.0)
    ends, fills, vents = centred_trace(signal, timestep, 0.06, law=law)
    turn = flip + DEAD  # the spool leaves +1 (linear) or its approach to +1 (lag) here
    if law == spool.LAW_LINEAR:
        # Fill: open over [5, 8] ms (ramp), full to `turn`, then a ramp to the centre over 3 ms.
        fill = 0.5 * TRAVEL + (turn - DEAD - TRAVEL) + 0.5 * TRAVEL
        vent = 0.5 * TRAVEL + (0.06 - turn - 2 * TRAVEL)
    else:
        s_turn = 1.0 - math.exp(-(turn - DEAD) / TRAVEL)
        crossing = TRAVEL * math.log1p(s_turn)
        rise = (turn - DEAD) - TRAVEL * (1.0 - math.exp(-(turn - DEAD) / TRAVEL))
        # s(t) = -1 + (s_turn + 1) e^{-t/T}: its integral to the crossing, and below zero after it.
        fall = -crossing + (s_turn + 1.0) * TRAVEL * (1.0 - math.exp(-crossing / TRAVEL))
        rest = 0.06 - turn - crossing
        vent = rest - TRAVEL * (1.0 - math.exp(-rest / TRAVEL))
        fill = rise + fall
        assert ends[-1] == pytest.approx(-1.0 + (s_turn + 1.0) * math.exp(-(0.06 - turn) / TRAVEL), rel=1e-9)
    if law == spool.LAW_LINEAR:
        assert ends[-1] == -1.0
    assert fills.sum() * timestep == pytest.approx(fill, rel=1e-9)
    assert vents.sum() * timestep == pytest.approx(vent, rel=1e-9)
    # No step is open both ways but the one where it crosses the centre.
    assert np.count_nonzero((fills > 0) & (vents > 0)) == 1


def test_a_command_on_the_other_side_restarts_the_dead_time() -> None:
    """The valve at +1 for 4 ms, then -1: the wait for -1 starts at the reversal, not at the first edge."""
    timestep = 1e-4
    steps = round(0.02 / timestep)
    times = np.arange(steps) * timestep
    signal = np.where(times < 4e-3 - 1e-12, 1.0, -1.0)
    ends, _, _ = centred_trace(signal, timestep, 0.02, exact=False)
    first_move = times[np.flatnonzero(ends != 0.0)[0]] + timestep
    assert first_move == pytest.approx(4e-3 + DEAD + timestep, abs=1e-9)
    assert ends.min() < 0.0 and ends.max() == 0.0


def test_the_centred_spool_does_not_depend_on_the_step_with_exact_edges() -> None:
    coarse, fill_coarse, vent_coarse = centred_trace(-0.63, 2e-4, 0.1)
    fine, fill_fine, vent_fine = centred_trace(-0.63, 1e-4, 0.1)
    np.testing.assert_allclose(coarse, fine[1::2], atol=1e-12)
    np.testing.assert_allclose(vent_coarse, 0.5 * (vent_fine[0::2] + vent_fine[1::2]), atol=1e-12)
    assert not fill_coarse.any() and not fill_fine.any()
