"""A valve model defined outside the package plugs into the kernel, the gains and the checks unchanged.

The test-only valve is proportional: each port is an orifice of the paper's flow law (eq 4)
whose area is linear in the command u, fill A1 clip(u, 0, 1) and exhaust A2 clip(1 - u, 0, 1);
it ignores the PWM carrier.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
from numba import njit
from pneumarm_controllers import PwmCascadeController
from test_bridge import ConstantDuty, chamber_mass

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import actuator_derivatives, pack_parameters
from pneumarm.actuator.parameters import OrificeValve
from pneumarm.actuator.valves import ValveModel, valve_model
from pneumarm.errors import ParameterError
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import PneumaticModel
from pneumarm.physics import pneumatics as phys
from pneumarm.simulation.simulator import Simulator


@njit
def _proportional_flows(command: float, is_open: bool, valve: tuple[float, ...], supply_pressure: float,
                        supply_temperature: float, chamber_pressure: float, chamber_temperature: float,
                        exhaust_pressure: float, exhaust_temperature: float,
                        gas: tuple[float, float, float, float]) -> tuple[float, float]:
    gamma, rc, kn, k = gas
    u = min(max(command, 0.0), 1.0)
    fill = phys.orifice_mass_flow_of(supply_pressure, supply_temperature, chamber_pressure, chamber_temperature,
                                     valve[0] * u, valve[1], valve[2], gamma, rc, kn, k)
    exhaust = phys.orifice_mass_flow_of(chamber_pressure, chamber_temperature, exhaust_pressure,
                                        exhaust_temperature, valve[3] * (1.0 - u), valve[4], valve[5], gamma, rc, kn, k)
    return fill, exhaust


@dataclass(frozen=True, kw_only=True)
class ProportionalValve(ValveModel):
    """Proportional 3-way valve: port areas linear in the command (test only)."""

    kind: ClassVar[str] = "test_proportional"
    mass_flows = staticmethod(_proportional_flows)

    fill_area: float
    fill_discharge: tuple[float, float]
    exhaust_area: float
    exhaust_discharge: tuple[float, float]

    def fully_open(self) -> OrificeValve:
        """Each port at its full area: the on-off valve whose open (closed) state is command 1 (0)."""
        return OrificeValve(fill_area=self.fill_area, fill_discharge=self.fill_discharge,
                            exhaust_area=self.exhaust_area, exhaust_discharge=self.exhaust_discharge)

    def pack(self) -> tuple[float, ...]:
        return self.fully_open().pack()

    def port_size(self, port: str) -> float:
        return self.fully_open().port_size(port)

    def describe_port(self, port: str) -> str:
        return self.fully_open().describe_port(port)

    def choked_flow_constant(self, port: str, gamma: float, gas_constant: float) -> float:
        return self.fully_open().choked_flow_constant(port, gamma, gas_constant)

    def root_slope(self, port: str, gamma: float) -> float:
        return self.fully_open().root_slope(port, gamma)

    def critical_ratio(self, port: str, gamma: float) -> float:
        return self.fully_open().critical_ratio(port, gamma)


def proportional(model: PneumaticModel) -> PneumaticModel:
    """The model with the same port areas and discharge coefficients in a proportional valve."""
    params = model.parameters["extend"]
    orifice = params.valve
    assert isinstance(orifice, OrificeValve)
    valve = ProportionalValve(fill_area=orifice.fill_area, fill_discharge=orifice.fill_discharge,
                              exhaust_area=orifice.exhaust_area, exhaust_discharge=orifice.exhaust_discharge)
    return model.with_parameters(extend=dataclasses.replace(params, valve=valve))


def test_the_valve_is_registered_by_its_definition() -> None:
    assert valve_model("test_proportional") is ProportionalValve
    assert ProportionalValve in ValveModel.registered()
    with pytest.raises(ParameterError, match="already the name of"):
        type("Other", (ValveModel,), {"kind": "test_proportional", "mass_flows": staticmethod(_proportional_flows)})


def test_zero_flow_at_equal_pressures_and_continuity_at_the_critical_ratio(single_axis: PneumaticModel) -> None:
    params = proportional(single_axis).parameters["extend"]
    valve, gamma, r = params.valve, params.heat_capacity_ratio, params.gas_constant
    ps, p4, ts = params.supply_pressure, params.atmospheric_pressure, params.supply_temperature
    # Equal pressures across a port: nothing flows, whatever the opening.
    for u in (0.0, 0.3, 1.0):
        assert valve.flows(u, True, ps, ts, ps, ts, p4, ts, gamma, r)[0] == 0.0
        assert valve.flows(u, True, ps, ts, p4, ts, p4, ts, gamma, r)[1] == 0.0
    # The kernel: chamber at the supply with the valve fully open, at the exhaust fully shut.
    dyn, gain, bias = pack_parameters(params, 1.0, p4, ts)
    act_dot = np.full(3, np.nan)
    for u, pressure in ((1.0, ps), (0.0, p4)):
        actuator_derivatives(dyn, gain, bias, np.array([0.0, 0.0, pressure]), 0.1, 0.0, u, 0.0, act_dot)
        assert act_dot[activation.NET_MASS] == 0.0 and act_dot[activation.pressure_slot("polytropic")] == 0.0
    # Choked below r_c, subsonic above: the flow is continuous across r_c (N(r) has zero slope there).
    rc = phys.critical_pressure_ratio(gamma)
    below = valve.flows(0.7, True, ps, ts, rc * ps * (1 - 1e-9), ts, p4, ts, gamma, r)[0]
    above = valve.flows(0.7, True, ps, ts, rc * ps * (1 + 1e-9), ts, p4, ts, gamma, r)[0]
    assert below > 0.0 and abs(above - below) / below < 1e-8


def test_the_flow_is_linear_in_the_command(single_axis: PneumaticModel) -> None:
    params = proportional(single_axis).parameters["extend"]
    valve, gamma, r = params.valve, params.heat_capacity_ratio, params.gas_constant
    ps, p4, ts, p1 = params.supply_pressure, params.atmospheric_pressure, params.supply_temperature, 3.0e5
    full_fill, _ = valve.flows(1.0, False, ps, ts, p1, ts, p4, ts, gamma, r)
    _, full_exhaust = valve.flows(0.0, True, ps, ts, p1, ts, p4, ts, gamma, r)
    fill, exhaust = valve.flows(0.25, False, ps, ts, p1, ts, p4, ts, gamma, r)
    assert fill == pytest.approx(0.25 * full_fill, rel=1e-12)
    assert exhaust == pytest.approx(0.75 * full_exhaust, rel=1e-12)


def test_an_open_loop_fill_conserves_the_chamber_mass(single_axis: PneumaticModel) -> None:
    model = proportional(single_axis)
    with Simulator(model, ConstantDuty(0.6), control_period=1e-3, timestep=1e-4) as sim:
        sim.reset({"extend": 0.0}, keyframe=None)
        m0 = chamber_mass(model, sim.data)
        recording = sim.run(1.0)
        change = chamber_mass(model, sim.data) - m0
        integrated = float(sim.data.act[activation.NET_MASS])
    x, p = recording.signal("position", "extend"), recording.signal("pressure", "extend")
    assert np.ptp(x) > 5e-3 and change > 0.0  # it filled and moved
    # The same bound as the on-off valve's balance (test_bridge) at the same step.
    assert abs(integrated - change) / change <= 1e-2
    assert p.max() <= model.parameters["extend"].supply_pressure


def test_at_full_command_it_is_the_on_off_valve_held_open(single_axis: PneumaticModel) -> None:
    """The kernel routes each actuator to its own valve model: same ports, same flow, same bits."""
    states = []
    for model in (single_axis, proportional(single_axis)):
        with Simulator(model, ConstantDuty(1.0), control_period=1e-3) as sim:
            sim.reset({"extend": 0.0}, keyframe=None)
            sim.run(0.3)
            states.append(np.concatenate([sim.data.qpos, sim.data.qvel, sim.data.act]))
    assert np.array_equal(states[0], states[1])


def test_it_holds_a_pressure_without_the_pwm_ripple(single_axis: PneumaticModel) -> None:
    """At a constant duty both valves settle where fill and exhaust balance on average (the piston on
    its stop); the proportional one blends the ports continuously, the on-off one alternates them."""
    ripples, means = [], []
    for model in (single_axis, proportional(single_axis)):
        with Simulator(model, ConstantDuty(0.5), control_period=1e-3) as sim:
            sim.reset({"extend": 0.0}, keyframe=None)
            recording = sim.run(3.0)
        t, p = recording.times, recording.signal("pressure", "extend")
        last = t >= t[-1] - model.parameters["extend"].pwm_period  # the last carrier period
        ripples.append(float(np.ptp(p[last])))
        means.append(float(np.mean(p[last])))
    on_off, prop = ripples
    assert on_off > 1e3 and prop < 0.05 * on_off
    # Same mean flow at each pressure (d fill + (1 - d) exhaust): the same balance pressure.
    assert means[1] == pytest.approx(means[0], rel=1e-2)


def test_the_cascade_positions_with_the_proportional_valve(single_axis: PneumaticModel) -> None:
    """Gain design and holding duties come from the protocol's flows: the paper's controller works."""
    metrics = run_step(PwmCascadeController(), "mid", 0.025, model=proportional(single_axis)).metrics
    assert abs(metrics.e_ss_m) <= 0.3e-3


def test_a_valve_model_defined_while_a_simulator_is_open_gets_a_kernel(single_axis: PneumaticModel) -> None:
    with Simulator(single_axis, ConstantDuty(1.0), control_period=1e-3) as first:
        first.reset({"extend": 0.0}, keyframe=None)

        @dataclass(frozen=True, kw_only=True)
        class LateValve(ProportionalValve):
            kind: ClassVar[str] = "test_proportional_late"
            mass_flows = staticmethod(_proportional_flows)

        params = proportional(single_axis).parameters["extend"]
        late = single_axis.with_parameters(extend=dataclasses.replace(params, valve=LateValve(
            **{f.name: getattr(params.valve, f.name) for f in dataclasses.fields(params.valve)})))
        with Simulator(late, ConstantDuty(1.0), control_period=1e-3) as second:
            second.reset({"extend": 0.0}, keyframe=None)
            second.run(0.2)
            first.run(0.2)
            assert np.array_equal(first.data.act, second.data.act)
