"""The paper's claims (Figs 4, 6-8) on the single-axis model with the docs/physics.md protocols.

Each specification below is the project's statement of the paper's claim as a number; metrics
come from :func:`pneumarm.metrics.step_metrics` through :func:`pneumarm.scenarios.run_step`.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import pytest

from controllers import OnOffController, PwmCascadeController
from pneumarm.models import load_model, replace_parameter
from pneumarm.scenarios import StepResult, run_step

# Claim 1 (Fig 4 with feedforward): accuracy, settling to rest and ripple of the baseline PWM loop.
E_SS_MAX = 0.30e-3        # m
REST_WITHIN = 1.5         # s after the step
RIPPLE_MAX = 0.05e-3      # m peak-to-peak
# Claim 2 (Fig 4 without feedforward): the friction dead band of a PD loop, Fs/(m k_x) = 12.2 mm.
NO_FF_E_SS = (2e-3, 12.7e-3)   # m, bounds of |e_ss| on the 25 mm steps
NO_FF_STUCK = 0.05e-3     # m, largest motion of a 10 mm step from rest at mid-stroke
FF_IMPROVEMENT = 10.0     # |e_ss| without / with feedforward on the 25 mm steps
# Claim 3 (Fig 6): conventional on-off control limit-cycles.
ON_OFF_RIPPLE_MIN = 10e-3  # m peak-to-peak, and >= 10 x the PWM ripple + 1 mm
# Claim 4 (Fig 7): long carrier periods degrade accuracy; pressure ripple grows with T_c.
SLOW_PWM_MIN = 1e-3       # m: ripple or |e_ss| at T_c = 100 ms
RIPPLE_RATIO = (1.6, 2.4)  # hold pressure ripple at T_c = 20 ms over 10 ms
# Claim 5 (Fig 8): omega_n trades speed against overshoot.
OVERSHOOT_MAX_UP_TO_15 = 10.0  # %
OVERSHOOT_MIN_AT_30 = 30.0     # %
# Claim 6 (Fig 4 text): delay from p1 = p4 at the end of stroke.
DELAY_RANGE = (0.020, 0.050)   # s to 2 % of the step

STEPS = [("end", 0.010), ("end", 0.025), ("end", 0.050),
         ("mid", 0.010), ("mid", -0.010), ("mid", 0.025), ("mid", -0.025), ("mid", 0.050), ("mid", -0.050)]


@cache
def pwm(start: str, step: float, friction_feedforward: bool = True) -> StepResult:
    return run_step(PwmCascadeController(friction_feedforward=friction_feedforward), start, step)


@pytest.mark.parametrize(("start", "step"), STEPS)
def test_baseline_pwm_is_accurate_and_comes_to_rest(start: str, step: float) -> None:
    m = pwm(start, step).metrics
    assert abs(m.e_ss_m) <= E_SS_MAX
    assert m.rest_s <= REST_WITHIN
    assert m.ripple_x_m <= RIPPLE_MAX


@pytest.mark.parametrize(("start", "step"), [("end", 0.025), ("mid", 0.025), ("mid", -0.025)])
def test_without_feedforward_friction_leaves_a_large_error(start: str, step: float) -> None:
    without = pwm(start, step, friction_feedforward=False).metrics
    with_ff = pwm(start, step).metrics
    assert NO_FF_E_SS[0] <= abs(without.e_ss_m) <= NO_FF_E_SS[1]
    assert abs(without.e_ss_m) >= FF_IMPROVEMENT * abs(with_ff.e_ss_m)


def test_without_feedforward_a_small_step_does_not_break_away() -> None:
    assert pwm("mid", 0.010, friction_feedforward=False).metrics.moved_m < NO_FF_STUCK


@pytest.mark.parametrize(("start", "step"), [("end", 0.025), ("mid", 0.025)])
def test_conventional_on_off_limit_cycles(start: str, step: float) -> None:
    ripple = run_step(OnOffController(velocity_lead=0.0), start, step).metrics.ripple_x_m
    assert ripple >= ON_OFF_RIPPLE_MIN
    assert ripple >= 10 * pwm(start, step).metrics.ripple_x_m + 1e-3


def test_slow_carrier_degrades_accuracy() -> None:
    model = replace_parameter(load_model("single_axis"), "extend", pwm_period=0.100)
    m = run_step(PwmCascadeController(), "end", 0.025, model=model).metrics
    assert m.ripple_x_m >= SLOW_PWM_MIN or abs(m.e_ss_m) >= SLOW_PWM_MIN


def test_hold_pressure_ripple_grows_with_carrier_period() -> None:
    ripple = {}
    for period in (0.010, 0.020):
        model = replace_parameter(load_model("single_axis"), "extend", pwm_period=period)
        ripple[period] = run_step(PwmCascadeController(), "mid", 0.0, model=model).metrics.ripple_p_Pa
    assert RIPPLE_RATIO[0] <= ripple[0.020] / ripple[0.010] <= RIPPLE_RATIO[1]


def test_natural_frequency_trades_rise_time_against_overshoot() -> None:
    base = load_model("single_axis").cascades["extend"]
    metrics = {}
    for omega in (5.0, 10.0, 15.0, 30.0):
        settings = {"extend": dataclasses.replace(base, natural_frequency=omega)}
        metrics[omega] = run_step(PwmCascadeController(settings), "mid", 0.025).metrics
    rise = [metrics[w].rise_s for w in (5.0, 10.0, 15.0, 30.0)]
    assert rise == sorted(rise, reverse=True) and len(set(rise)) == 4
    assert all(metrics[w].overshoot_pct <= OVERSHOOT_MAX_UP_TO_15 for w in (5.0, 10.0, 15.0))
    assert metrics[30.0].overshoot_pct >= OVERSHOOT_MIN_AT_30


@pytest.mark.parametrize("step", [0.010, 0.025, 0.050])
def test_delay_from_the_end_of_stroke(step: float) -> None:
    assert DELAY_RANGE[0] <= pwm("end", step).metrics.delay_s <= DELAY_RANGE[1]
