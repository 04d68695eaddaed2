"""The paper's claims (Figs 4, 6-8) on the single-axis model with the docs/physics.md protocols.

Each specification below is the project's statement of the paper's claim as a number; metrics
come from :func:`pneumarm.control.metrics.step_metrics` through :func:`pneumarm.experiment.scenarios.run_step`.
Every claim is checked at the default physics step (0.1 ms, Euler) and at a step four times
smaller: a claim that holds at only one of them is a property of the discretisation, not of the
model, and is recorded as a strict xfail with the measured values (README "Measured results").
The PWM is the paper's latched modulator (the default) unless a test says otherwise.
"""

from __future__ import annotations

import dataclasses
from functools import cache

import pytest
from pneumarm_controllers import OnOffController, PwmCascadeController

from pneumarm.control.metrics import StepMetrics
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import load_model, replace_parameter

DEFAULT_STEP = 1e-4       # s, the single axis's MJCF step
FINE_STEP = DEFAULT_STEP / 4
TIMESTEPS = [pytest.param(DEFAULT_STEP, id="dt"), pytest.param(FINE_STEP, id="dt/4", marks=pytest.mark.slow)]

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
# Claim 4 (Fig 7): accuracy (|e_ss| + ripple) degrades as T_c grows beyond 20 ms; the hold
# pressure ripple grows with T_c (about in proportion at short periods).
CARRIER_PERIODS = (0.005, 0.010, 0.020, 0.050, 0.100)  # s
SLOW_CARRIER_FACTOR = 3.0  # (|e_ss| + ripple) at 100 ms over 20 ms, at least
RIPPLE_RATIO = (1.6, 2.4)  # hold pressure ripple at T_c = 20 ms over 10 ms
# Claim 5 (Fig 8): omega_n trades speed against overshoot.
NATURAL_FREQUENCIES = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0)  # rad/s
OVERSHOOT_MAX_UP_TO_15 = 10.0  # %
OVERSHOOT_MIN_AT_30 = 50.0     # % from mid-stroke
STICK_OVERSHOOT = 1.0          # %: 0.25 mm of a 25 mm step = delta of eq 18; below it the load
#                                stops where friction holds it, so the order carries no information
# Claim 6 (Fig 4 text): delay from p1 = p4 at the end of stroke.
DELAY_RANGE = (0.020, 0.050)   # s to 2 % of the step

STEPS = [("end", 0.010), ("end", 0.025), ("end", 0.050),
         ("mid", 0.010), ("mid", -0.010), ("mid", 0.025), ("mid", -0.025), ("mid", 0.050), ("mid", -0.050)]


@cache
def pwm(start: str, step: float, timestep: float, friction_feedforward: bool = True) -> StepMetrics:
    return run_step(PwmCascadeController(friction_feedforward=friction_feedforward), start, step,
                    timestep=timestep).metrics


@cache
def carrier(period: float, start: str, step: float, timestep: float) -> StepMetrics:
    model = replace_parameter(load_model("single_axis"), "extend", pwm_period=period)
    return run_step(PwmCascadeController(), start, step, model=model, timestep=timestep).metrics


@cache
def natural_frequency(omega: float, timestep: float) -> StepMetrics:
    base = load_model("single_axis").cascades["extend"]
    settings = {"extend": dataclasses.replace(base, natural_frequency=omega)}
    return run_step(PwmCascadeController(settings), "mid", 0.025, timestep=timestep).metrics


@pytest.mark.parametrize("timestep", TIMESTEPS)
@pytest.mark.parametrize(("start", "step"), STEPS)
def test_baseline_pwm_is_accurate_and_comes_to_rest(start: str, step: float, timestep: float) -> None:
    m = pwm(start, step, timestep)
    assert abs(m.e_ss_m) <= E_SS_MAX
    assert m.rest_s <= REST_WITHIN
    assert m.ripple_x_m <= RIPPLE_MAX


@pytest.mark.parametrize("timestep", TIMESTEPS)
@pytest.mark.parametrize(("start", "step"), [("end", 0.025), ("mid", 0.025), ("mid", -0.025)])
def test_without_feedforward_friction_leaves_a_large_error(start: str, step: float, timestep: float) -> None:
    without = pwm(start, step, timestep, friction_feedforward=False)
    with_ff = pwm(start, step, timestep)
    assert NO_FF_E_SS[0] <= abs(without.e_ss_m) <= NO_FF_E_SS[1]
    assert abs(without.e_ss_m) >= FF_IMPROVEMENT * abs(with_ff.e_ss_m)


@pytest.mark.parametrize("timestep", TIMESTEPS)
def test_without_feedforward_a_small_step_does_not_break_away(timestep: float) -> None:
    assert pwm("mid", 0.010, timestep, friction_feedforward=False).moved_m < NO_FF_STUCK


@pytest.mark.parametrize("timestep", TIMESTEPS)
@pytest.mark.parametrize(("start", "step"), [("end", 0.025), ("mid", 0.025)])
def test_conventional_on_off_limit_cycles(start: str, step: float, timestep: float) -> None:
    # A relay drives the valve directly (its duty is 0 or 1): natural sampling passes it through,
    # latched sampling would hold each relay decision for a whole carrier period.
    model = replace_parameter(load_model("single_axis"), "extend", pwm_sampling="natural")
    ripple = run_step(OnOffController(), start, step, model=model, timestep=timestep).metrics.ripple_x_m
    assert ripple >= ON_OFF_RIPPLE_MIN
    assert ripple >= 10 * pwm(start, step, timestep).ripple_x_m + 1e-3


@pytest.mark.parametrize("timestep", TIMESTEPS)
@pytest.mark.parametrize("start", ["end", "mid"])
def test_slow_carrier_degrades_accuracy(start: str, timestep: float) -> None:
    error = {t: abs(carrier(t, start, 0.025, timestep).e_ss_m) + carrier(t, start, 0.025, timestep).ripple_x_m
             for t in CARRIER_PERIODS}
    assert error[0.050] >= error[0.020] and error[0.100] >= error[0.050]
    assert error[0.100] >= SLOW_CARRIER_FACTOR * error[0.020]


@pytest.mark.parametrize("timestep", TIMESTEPS)
def test_hold_pressure_ripple_grows_with_carrier_period(timestep: float) -> None:
    ripple = [carrier(t, "mid", 0.0, timestep).ripple_p_Pa for t in CARRIER_PERIODS]
    assert ripple == sorted(ripple) and len(set(ripple)) == len(ripple)
    assert RIPPLE_RATIO[0] <= ripple[2] / ripple[1] <= RIPPLE_RATIO[1]


@pytest.mark.parametrize("timestep", TIMESTEPS)
def test_natural_frequency_trades_rise_time_against_overshoot(timestep: float) -> None:
    metrics = [natural_frequency(w, timestep) for w in NATURAL_FREQUENCIES]
    rise = [m.rise_s for m in metrics]
    assert rise == sorted(rise, reverse=True) and len(set(rise)) == len(rise)
    overshoot = dict(zip(NATURAL_FREQUENCIES, (m.overshoot_pct for m in metrics)))
    assert all(overshoot[w] <= OVERSHOOT_MAX_UP_TO_15 for w in (5.0, 10.0, 15.0))
    assert overshoot[30.0] >= OVERSHOOT_MIN_AT_30
    # Overshoot grows with omega_n once it exceeds the stick band.
    beyond = [w for w in NATURAL_FREQUENCIES if overshoot[w] > STICK_OVERSHOOT]
    assert beyond == list(NATURAL_FREQUENCIES[-len(beyond):])
    assert [overshoot[w] for w in beyond] == sorted(overshoot[w] for w in beyond)


@pytest.mark.parametrize("timestep", TIMESTEPS)
@pytest.mark.parametrize("step", [0.010, 0.025, 0.050])
def test_delay_from_the_end_of_stroke(step: float, timestep: float) -> None:
    assert DELAY_RANGE[0] <= pwm("end", step, timestep).delay_s <= DELAY_RANGE[1]
