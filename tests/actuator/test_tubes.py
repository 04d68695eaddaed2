"""A tube between chamber 1's valve and chamber 1: lumped volume, series resistance, delay (docs/physics.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import blocked
from pneumarm_controllers import PwmCascadeController
from pneumarm_controllers.pwm_cascade import dead_time_table
from test_bridge import ConstantDuty, assert_identical_open_loop_runs

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import actuator_derivatives, pack_parameters, pack_user, series_kernel
from pneumarm.actuator.parameter_paths import field_paths
from pneumarm.actuator.parameters import ActuatorParameters, Circuit, Tube, ValveDynamics, load_parameter_file
from pneumarm.actuator.valves import ValveModel, flow_constants
from pneumarm.errors import ParameterError
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.model.preflight import check_timestep
from pneumarm.physics.tube import CRITICAL_REYNOLDS, tube_coefficients, tube_mass_flow
from pneumarm.simulation.simulator import Simulator

TYPICAL = Tube(length=0.5, inner_diameter=4e-3)
"""The issue's line: 4 mm x 0.5 m, 6.3 cm^3, about 1.5 ms."""


def with_tube(model: PneumaticModel, tube: Tube, **changes: object) -> PneumaticModel:
    params = dataclasses.replace(model.parameters["extend"], tube=tube, **changes)
    return model.with_parameters(extend=params)


def held(model: PneumaticModel, tube: Tube, **changes: object) -> PneumaticModel:
    """Friction far above the piston force: the piston stays where it is."""
    return with_tube(model, tube, coulomb_friction=5000.0, stiction_friction=5000.0, **changes)


def test_the_typical_line_holds_and_delays_as_quoted(extend_parameters: ActuatorParameters) -> None:
    assert TYPICAL.volume == pytest.approx(6.283e-6, rel=1e-3)
    params = dataclasses.replace(extend_parameters, tube=TYPICAL)
    assert params.tube_delay == pytest.approx(0.5 / math.sqrt(1.4 * 287.05 * 293.15), rel=1e-12)
    assert 1.4e-3 < params.tube_delay < 1.5e-3
    assert params.lumped_dead_volume == extend_parameters.dead_volume + TYPICAL.volume
    assert params.chamber_volume(0.05) == pytest.approx(extend_parameters.chamber_volume(0.05) + TYPICAL.volume)
    # The delay is the spool's dead time; with an instant valve the block exists with no travel.
    dynamics = params.spool_dynamics
    assert dynamics.active and not params.valve_dynamics.active
    assert (dynamics.opening_dead_time, dynamics.closing_dead_time) == (params.tube_delay, params.tube_delay)
    assert (dynamics.opening_time, dynamics.closing_time) == (0.0, 0.0)
    assert extend_parameters.spool_dynamics is extend_parameters.valve_dynamics
    both = dataclasses.replace(params, valve_dynamics=ValveDynamics(opening_dead_time=5e-3, closing_time=3e-3))
    assert both.spool_dynamics.opening_dead_time == 5e-3 + params.tube_delay
    assert both.spool_dynamics.closing_time == 3e-3


def test_length_zero_is_no_tube_bit_for_bit(single_axis: PneumaticModel) -> None:
    """step_25mm in closed loop: the neutral table and a zero length (other fields changed) run today's path."""
    zero = Tube(length=0.0, inner_diameter=1e-3, viscosity=2e-5)
    assert not zero.active
    assert np.array_equal(pack_user(single_axis.parameters["extend"]),
                          pack_user(dataclasses.replace(single_axis.parameters["extend"], tube=zero)))
    runs = []
    for model in (single_axis, with_tube(single_axis, Tube()), with_tube(single_axis, zero)):
        result = run_step(PwmCascadeController(), "end", 0.025, duration=1.0, model=model)
        runs.append((result.recording.signal("position", "extend"), result.recording.signal("pressure", "extend")))
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert np.array_equal(a, b)


@pytest.mark.slow
def test_length_zero_on_every_arm_joint_is_bit_identical() -> None:
    arm = load_model("mm2_arm")
    zero = arm.with_parameters(**{j: dataclasses.replace(arm.parameters[j], tube=Tube(inner_diameter=1e-3))
                                  for j in arm.joints})
    assert_identical_open_loop_runs(arm, zero)


def series(params: ActuatorParameters, tube: Tube, is_open: bool, p1: float,
           ps: float | None = None) -> tuple[float, float, float]:
    """(valve alone, valve + tube, p_t): net flows into the chamber [kg/s] at chamber pressure p1 [Pa]."""
    ps = params.supply_pressure if ps is None else ps
    t = params.supply_temperature
    fill, exhaust = params.valve.flows(1.0, is_open, ps, t, p1, t, params.atmospheric_pressure, t,
                                       params.heat_capacity_ratio, params.gas_constant)
    gas = flow_constants(params.heat_capacity_ratio, params.gas_constant)
    valve = tuple(float(x) for x in params.valve.packed())
    a, b, x = tube_coefficients(tube.length, tube.inner_diameter, tube.viscosity, params.gas_constant)
    f2, e2, pt = series_kernel(ValveModel.registered())(params.valve.code(), 1.0, is_open, valve, ps, t, p1, t,
                                                        params.atmospheric_pressure, gas, a, b, x)
    return fill - exhaust, f2 - e2, pt


CHAMBER_PRESSURES = [(True, 120e3), (True, 300e3), (True, 371e3), (True, 380e3), (False, 350e3), (False, 110e3),
                     (False, 101.4e3), (False, 95e3)]


@pytest.mark.parametrize("is_open, p1", CHAMBER_PRESSURES)
def test_the_series_solve_meets_both_laws_and_never_beats_the_valve(extend_parameters: ActuatorParameters,
                                                                    is_open: bool, p1: float) -> None:
    params, t = extend_parameters, extend_parameters.supply_temperature
    alone, flow, pt = series(params, TYPICAL, is_open, p1)
    a, b, x = tube_coefficients(TYPICAL.length, TYPICAL.inner_diameter, TYPICAL.viscosity, params.gas_constant)
    assert flow * alone > 0.0 and abs(flow) < abs(alone)  # the same direction, less
    # p_t lies between the chamber and the port's own pressure, where the tube carries the valve's flow.
    assert min(p1, pt) == p1 if flow > 0 else max(p1, pt) == p1
    assert flow == pytest.approx(tube_mass_flow(pt, p1, t, t, a, b, x), rel=1e-9)


def test_the_series_solve_tends_to_the_valve_alone_as_the_tube_shortens(extend_parameters: ActuatorParameters) -> None:
    for is_open, p1 in CHAMBER_PRESSURES:
        gaps = []
        for length in (0.5, 5e-2, 5e-3, 5e-4):
            alone, flow, _ = series(extend_parameters, Tube(length=length), is_open, p1)
            gaps.append(abs(alone - flow) / abs(alone))
        assert gaps[-1] < 1e-3 and all(later < earlier for earlier, later in zip(gaps, gaps[1:], strict=False))


def test_equal_pressures_pass_no_air_and_a_closed_valve_holds(single_axis: PneumaticModel) -> None:
    params = single_axis.parameters["extend"]
    alone, flow, pt = series(params, TYPICAL, True, params.supply_pressure)
    assert alone == flow == 0.0 and pt == params.supply_pressure
    alone, flow, _ = series(params, TYPICAL, False, params.atmospheric_pressure)
    assert alone == flow == 0.0
    plugged = dataclasses.replace(params, tube=Tube(length=2.0), valve=blocked(params).valve)
    for opening in (0.0, 1.0):
        act = np.zeros(plugged.activation_size)
        act[activation.valve_dynamics_slot("polytropic") + activation.SPOOL_OPENING] = opening
        act[-1] = 250e3
        rates = kernel_rates(plugged, act, opening, 0.05, 0.0)
        assert rates[activation.NET_MASS] == rates[-1] == 0.0
    # In a run the piston creeps a little on its soft frictionloss: the chamber follows p V^n, no mass moves.
    model = held(single_axis, Tube(length=2.0), valve=blocked(params).valve)
    n = params.polytropic_exponent
    with Simulator(model, ConstantDuty(random_seed=4)) as sim:
        sim.reset({"extend": 0.05}, {"extend": 250e3})
        before = 250e3 * float(plugged.chamber_volume(sim.data.qpos[0])) ** n
        sim.run(0.3, record=False)
        after = sim.chamber_pressures()[0] * float(plugged.chamber_volume(sim.data.qpos[0])) ** n
        assert sim.data.act[activation.NET_MASS] == 0.0
        assert after == pytest.approx(before, rel=1e-6)


def test_a_long_thin_line_is_the_poiseuille_flow_it_limits(extend_parameters: ActuatorParameters) -> None:
    """The valve's drop vanishes against a 5 m x 0.5 mm line: the flow is compressible Poiseuille from ps to p1."""
    params = extend_parameters
    tube = Tube(length=5.0, inner_diameter=5e-4)
    p1, ps, t = 300e3, params.supply_pressure, params.supply_temperature
    _, flow, pt = series(params, tube, True, p1)
    poiseuille = math.pi * tube.inner_diameter ** 4 * (ps ** 2 - p1 ** 2) / (
        256.0 * tube.viscosity * tube.length * params.gas_constant * t)
    assert 4.0 * flow / (math.pi * tube.inner_diameter * tube.viscosity) < CRITICAL_REYNOLDS
    assert (ps - pt) / (ps - p1) < 1e-3  # the valve takes less than 0.1 % of the drop
    assert flow == pytest.approx(poiseuille, rel=2e-3)


def kernel_rates(params: ActuatorParameters, act: np.ndarray, duty: float, position: float,
                 velocity: float) -> np.ndarray:
    dyn, gain, bias = pack_parameters(params, 1.0, params.atmospheric_pressure, params.supply_temperature)
    out = np.full(act.shape, np.nan)
    actuator_derivatives(dyn, gain, bias, act, position, velocity, duty, 0.0, out, timestep=1e-4,
                         user=pack_user(params))
    return out


@pytest.mark.parametrize("thermal_model", ["polytropic", "energy"])
def test_the_chamber_with_its_tube_gains_the_mass_the_valve_passes(extend_parameters: ActuatorParameters,
                                                                  thermal_model: str) -> None:
    """d/dt of p1 (V1 + V_t)/(R T1), from the kernel's own rates, equals its net mass rate, spool open or shut."""
    params = dataclasses.replace(extend_parameters, tube=TYPICAL, thermal_model=thermal_model,
                                 wall_heat_conductance=0.5 if thermal_model == "energy" else 0.0)
    size = params.activation_size
    block = activation.valve_dynamics_slot(thermal_model)
    r = params.gas_constant
    for opening, p1, velocity in ((1.0, 150e3, 0.2), (1.0, 360e3, -0.3), (0.0, 300e3, 0.1), (0.0, 110e3, -0.2)):
        act = np.zeros(size)
        act[block + activation.SPOOL_OPENING] = act[block + activation.SPOOL_COMMAND] = opening
        act[-1] = p1
        t1 = 320.0
        if thermal_model == "energy":
            act[activation.TEMPERATURE] = t1
        else:
            t1 = params.supply_temperature * (p1 / params.atmospheric_pressure) ** (
                (params.polytropic_exponent - 1) / params.polytropic_exponent)
        rates = kernel_rates(params, act, opening, 0.05, velocity)
        volume = params.chamber_volume(0.05)
        volume_rate = params.controlled_displacement * velocity
        t_dot = rates[activation.TEMPERATURE] if thermal_model == "energy" else (
            t1 * (params.polytropic_exponent - 1) / params.polytropic_exponent * rates[-1] / p1)
        mass_rate = (rates[-1] * volume + p1 * volume_rate) / (r * t1) - p1 * volume * t_dot / (r * t1 ** 2)
        assert rates[activation.NET_MASS] != 0.0
        assert mass_rate == pytest.approx(rates[activation.NET_MASS], rel=1e-9)
        if opening == 1.0:  # the air drawn: the fill, and chamber 2's accumulator
            accumulator = -params.regulated_pressure * params.regulated_displacement * velocity / (
                r * params.supply_temperature)
            assert rates[activation.SUPPLY_MASS] == pytest.approx(rates[activation.NET_MASS] + accumulator,
                                                                  rel=1e-12)


def lumped_mass(model: PneumaticModel, sim: Simulator) -> float:
    """m1 = p1 (V1 + V_t) / (R T1) of an isothermal (n = 1) single-axis chamber."""
    params = model.parameters["extend"]
    return float(sim.chamber_pressures()[0] * params.chamber_volume(sim.data.qpos[0])
                 / (params.gas_constant * params.supply_temperature))


def test_mass_balance_with_a_tube_closes_to_1e_6(single_axis: PneumaticModel) -> None:
    """Held piston, isothermal chamber (its mass is linear in p1, so Euler adds no error): the chamber and
    its line gain exactly the integrated valve flow while random PWM duties fill and exhaust them."""
    model = held(single_axis, Tube(length=2.0, inner_diameter=3e-3), polytropic_exponent=1.0)
    with Simulator(model, ConstantDuty(random_seed=7)) as sim:
        sim.reset({"extend": 0.05}, {"extend": 200e3})
        m0 = lumped_mass(model, sim)
        sim.run(0.6, record=False)
        change = lumped_mass(model, sim) - m0
        net = sim.data.act[activation.NET_MASS]
        assert abs(sim.data.qpos[0] - 0.05) < 1e-6
        assert abs(change) > 1e-2 * m0
        assert abs(net - change) <= 1e-6 * abs(change)
        # Without the tube's volume the books would not close by far.
        unlumped = m0 * model.parameters["extend"].dead_volume / model.parameters["extend"].lumped_dead_volume
        assert abs(unlumped - m0) > 100 * abs(net - change)


def moving_mass_residual(model: PneumaticModel, timestep: float) -> float:
    """Relative mass-balance residual of chamber and line over a 50 mm closed-loop move (polytropic, Euler)."""
    params = model.parameters["extend"]
    n = params.polytropic_exponent

    def mass(sim: Simulator) -> float:
        p1 = sim.chamber_pressures()[0]
        p_ref, t_ref = sim.model.actuator_dynprm[0, activation.DYN_P_REF:activation.DYN_T_REF + 1]
        t1 = t_ref * (p1 / p_ref) ** ((n - 1) / n)
        return float(p1 * params.chamber_volume(sim.data.qpos[0]) / (params.gas_constant * t1))

    with Simulator(model, PwmCascadeController(), timestep=timestep) as sim:
        sim.reset({"extend": 0.0})
        m0 = mass(sim)
        sim.reference.position[0] = 0.05
        sim.run(2.0, record=False)
        change = mass(sim) - m0
        return float(abs(sim.data.act[activation.NET_MASS] - change) / abs(change))


def test_mass_balance_with_a_moving_piston_converges_with_the_step(single_axis: PneumaticModel) -> None:
    """Euler's own error (first order in the step) is all that is left, no larger than without the line."""
    lined = with_tube(single_axis, TYPICAL)
    residuals = [moving_mass_residual(lined, dt) for dt in (1e-4, 5e-5)]
    assert residuals[1] <= residuals[0] / 2 * 1.05
    assert residuals[0] <= moving_mass_residual(single_axis, 1e-4)


def test_the_chamber_starts_to_move_one_transport_delay_after_the_valve_opens(single_axis: PneumaticModel) -> None:
    model = held(single_axis, TYPICAL)
    delay = model.parameters["extend"].tube_delay
    step = 1e-5
    p4 = model.parameters["extend"].atmospheric_pressure
    pressures = []
    for duty in (0.0, 1.0):
        with Simulator(model, ConstantDuty(duty), timestep=step, control_period=step) as sim:
            sim.reset({"extend": 0.05}, {"extend": p4})
            sim.run(delay - 2 * step, record=False)
            before = sim.chamber_pressures()[0]
            sim.run(4 * step, record=False)
            pressures.append((before, sim.chamber_pressures()[0]))
    (shut_before, shut_after), (open_before, open_after) = pressures
    assert open_before == shut_before  # the valve is open, the chamber has not heard of it
    assert open_after > shut_after + 10.0  # two steps of filling at ~1e6 Pa/s


def test_halving_the_step_converges_the_closed_loop(single_axis: PneumaticModel) -> None:
    model = with_tube(single_axis, TYPICAL)
    runs = {dt: run_step(PwmCascadeController(), "end", 0.025, duration=1.0, model=model, timestep=dt)
            for dt in (1e-4, 5e-5, 2.5e-5)}
    x = {dt: r.recording.signal("position", "extend") for dt, r in runs.items()}
    coarse = np.max(np.abs(x[1e-4] - x[2.5e-5]))
    fine = np.max(np.abs(x[5e-5] - x[2.5e-5]))
    assert coarse < 2e-3 and fine < coarse


def test_the_stiffness_check_sees_the_lumped_volume(single_axis: PneumaticModel) -> None:
    """A dead volume too small for 1e-4 s passes once a line adds its volume; the refusal names the line."""
    small = with_tube(single_axis, Tube(), dead_volume=1e-7)
    with pytest.raises(ParameterError, match=r"too large for the chamber of joint 'extend'.*dead_volume = 1e-07 m"):
        check_timestep(small, small.model, 1e-4, "euler")
    lined = with_tube(single_axis, TYPICAL, dead_volume=1e-7)
    check_timestep(lined, lined.model, 1e-4, "euler")
    with pytest.raises(ParameterError, match=r"dead_volume = 1e-07 m\^3 and tube volume 6.28e-06 m\^3"):
        check_timestep(lined, lined.model, 5e-3, "euler")


def test_the_cascade_compensates_the_tube_delay(extend_parameters: ActuatorParameters) -> None:
    lined = dataclasses.replace(extend_parameters, tube=TYPICAL)
    delay = lined.tube_delay
    same = dataclasses.replace(extend_parameters,
                               valve_dynamics=ValveDynamics(opening_dead_time=delay, closing_dead_time=delay))
    table = dead_time_table([lined])
    assert table[0, 0] == 1.0
    np.testing.assert_array_equal(table, dead_time_table([same]))


def test_the_tube_is_a_parameter_table_and_its_keys(tmp_path, single_axis: PneumaticModel) -> None:
    text = (single_axis.folder / "pneumatics.toml").read_text()
    path = tmp_path / "pneumatics.toml"
    path.write_text(text + "\n[actuators.extend.tube]\nlength = 0.5\ninner_diameter = 4e-3\n")
    params = load_parameter_file(path).actuators["extend"]
    assert params.tube == TYPICAL
    paths = {f.path: f for f in field_paths(params)}
    assert {"tube.length", "tube.inner_diameter", "tube.viscosity"} <= set(paths)
    assert paths["tube.length"].unit == "m" and paths["tube.viscosity"].unit == "Pa s"


def test_bad_tubes_are_refused(extend_parameters: ActuatorParameters, single_axis: PneumaticModel) -> None:
    with pytest.raises(ParameterError, match=r"Tube.length = -0.1"):
        Tube(length=-0.1)
    with pytest.raises(ParameterError, match=r"Tube.inner_diameter = 0.0"):
        Tube(inner_diameter=0.0)
    with pytest.raises(ParameterError, match=r"tube.length = 0.5 m: must be 0 with circuit 'two_3way'"):
        dataclasses.replace(extend_parameters, tube=TYPICAL, circuit=Circuit(kind="two_3way"))
    with pytest.raises(ParameterError, match=r"tube.length = 20.0 m: its transport delay .*opening_dead_time"):
        dataclasses.replace(extend_parameters, tube=Tube(length=20.0),
                            valve_dynamics=ValveDynamics(opening_dead_time=0.99))
    with pytest.raises(ParameterError, match=r"ActuatorParameters\[extend\].tube \(its delay\).*rk4"):
        Simulator(with_tube(single_axis, TYPICAL), PwmCascadeController(), integrator="rk4")
