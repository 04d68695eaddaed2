"""Valve dynamics on the two-pressure circuits: the 3-way valve per chamber, the closed-centre 5/3 spool and the
2/2 valve pairs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_circuits import RandomCommands, chamber_masses, random_exchange
from test_seal_between_chambers import SEAL
from test_supply_circuits import PHASES, SMALL, on_line, step_open_loop
from test_valve_dynamics import TYPICAL

from pneumarm.actuator import activation
from pneumarm.actuator.parameters import ActuatorParameters, Circuit, Leakage, ValveDynamics
from pneumarm.errors import ParameterError
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.simulator import Simulator

INSTANT_SPOOL = ValveDynamics(opening_time=1e-300, closing_time=1e-300)
"""No dead time and a stroke too short to matter: the instant valve, through the spool's code path."""


def with_circuit(model: PneumaticModel, kind: str, dynamics: ValveDynamics, **changes: object) -> PneumaticModel:
    params = dataclasses.replace(model.parameters["extend"], circuit=Circuit(kind=kind), valve_dynamics=dynamics,
                                 **changes)
    return model.with_parameters(extend=params)


def spool_blocks(model: PneumaticModel) -> tuple[int, int]:
    """First act slot of chamber 1's and chamber 2's valve-dynamics block."""
    blocks = []
    for params, pressure in ((model.parameters["extend"], model.pressure_addresses[0]),
                             (model.chamber2_parameters["extend"], model.chamber2_pressure_addresses[0])):
        start = int(pressure) - (params.activation_size - 1)
        blocks.append(start + activation.valve_dynamics_slot(params.thermal_model, params.leakage.active))
    return blocks[0], blocks[1]


def test_the_proportional_spool_refuses_valve_dynamics(extend_parameters: ActuatorParameters) -> None:
    with pytest.raises(ParameterError, match=r"valve_dynamics: must be the instant valve .*proportional_53.*four_22"):
        dataclasses.replace(extend_parameters, circuit=Circuit(kind="proportional_53"), valve_dynamics=TYPICAL)


def test_the_closed_centre_spool_is_one_spool_seen_from_both_chambers(single_axis: PneumaticModel) -> None:
    """Chamber 2's port moves as the mirror image of chamber 1's at every instant (commands u and -u)."""
    model = with_circuit(single_axis, "closed_center_53", TYPICAL)
    first, second = spool_blocks(model)
    assert second > first
    positions = []
    with Simulator(model, RandomCommands(seed=3)) as sim:
        sim.reset({"extend": 0.1})
        for _ in range(100):
            sim.run(0.005, record=False)
            block1 = sim.data.act[first:first + activation.VALVE_DYNAMICS_SLOTS].copy()
            block2 = sim.data.act[second:second + activation.VALVE_DYNAMICS_SLOTS].copy()
            assert block2[activation.SPOOL_OPENING] == -block1[activation.SPOOL_OPENING]
            assert block2[activation.SPOOL_COMMAND] == -block1[activation.SPOOL_COMMAND]
            positions.append(block1[activation.SPOOL_OPENING])
    positions = np.asarray(positions)
    assert positions.max() > 0.5 and positions.min() < -0.5  # it went both ways
    assert np.all(np.abs(positions) <= 1.0)


def test_each_chamber_of_four_22_has_its_own_valve_pair(single_axis: PneumaticModel) -> None:
    """Chamber 2's fill/vent pair follows chamber 2's command, not the mirror of chamber 1's."""
    model = with_circuit(single_axis, "four_22", TYPICAL)
    first, second = spool_blocks(model)
    positions = []
    with Simulator(model, RandomCommands(seed=3)) as sim:
        sim.reset({"extend": 0.1})
        for _ in range(100):
            sim.run(0.005, record=False)
            positions.append((sim.data.act[first + activation.SPOOL_OPENING],
                              sim.data.act[second + activation.SPOOL_OPENING]))
    positions = np.asarray(positions)
    assert np.all(np.abs(positions) <= 1.0)
    assert positions.max(axis=0).min() > 0.5 and positions.min(axis=0).max() < -0.5  # both pairs went both ways
    assert np.count_nonzero(positions[:, 1] != -positions[:, 0]) > 50
    assert abs(np.corrcoef(positions.T)[0, 1]) < 0.5  # independent random commands


@pytest.mark.parametrize("kind", ["closed_center_53", "four_22"])
@pytest.mark.parametrize("signal", [0.2, -0.2])
def test_a_pulse_shorter_than_the_dead_time_keeps_the_centre_closed(single_axis: PneumaticModel, kind: str,
                                                                    signal: float) -> None:
    """4 ms pulses per 20 ms carrier against a 5 ms dead time: bit for bit the valves held closed."""
    model = with_circuit(single_axis, kind, TYPICAL, coulomb_friction=5000.0, stiction_friction=5000.0)
    assert model.parameters["extend"].pwm_period == 0.02
    first, second = spool_blocks(model)
    results = {}
    for value in (0.0, signal):
        with Simulator(model, RandomCommands(value=value)) as sim:
            sim.reset({"extend": 0.1}, {"extend": 250e3})
            sim.run(0.3, record=False)
            results[value] = (sim.data.act.copy(), sim.air_consumed()[0])
    assert np.array_equal(results[signal][0], results[0.0][0])
    assert results[signal][1] == 0.0
    assert results[signal][0][first] == 0.0 and results[signal][0][second] == 0.0
    # 6 ms pulses move the spool and pass air (to the supply side or the exhaust's).
    with Simulator(model, RandomCommands(value=1.5 * signal)) as sim:
        sim.reset({"extend": 0.1}, {"extend": 250e3})
        m1, _ = chamber_masses(model, sim)
        sim.run(0.3, record=False)
        n1, _ = chamber_masses(model, sim)
    assert (n1 - m1) * signal > 1e-3 * m1


def test_a_3way_valve_per_chamber_keeps_exhausting_through_pulses_shorter_than_its_dead_time(
        single_axis: PneumaticModel) -> None:
    """two_3way: duties of 0.2 (4 ms) on both chambers are bit for bit duties of 0; 0.3 (6 ms) fill."""
    model = with_circuit(single_axis, "two_3way", TYPICAL, coulomb_friction=5000.0, stiction_friction=5000.0)
    first, second = spool_blocks(model)
    results = {}
    for value in (0.0, 0.2, 0.3):
        with Simulator(model, RandomCommands(value=value)) as sim:
            sim.reset({"extend": 0.1}, {"extend": 250e3})
            sim.run(0.3, record=False)
            results[value] = (sim.data.act.copy(), sim.air_consumed()[0])
    assert np.array_equal(results[0.2][0], results[0.0][0]) and results[0.2][1] == 0.0
    assert results[0.2][0][first] == 0.0 and results[0.2][0][second] == 0.0
    assert results[0.3][1] > 0.0


@pytest.mark.parametrize("kind", ["two_3way", "closed_center_53", "four_22"])
def test_an_instant_spool_is_the_instant_valve(single_axis: PneumaticModel, kind: str) -> None:
    """No dead time and a 1e-300 s stroke: the spool's code path gives the instant valve's run."""
    runs = []
    for dynamics in (ValveDynamics(), INSTANT_SPOOL):
        model = with_circuit(single_axis, kind, dynamics)
        with Simulator(model, RandomCommands(seed=11)) as sim:
            sim.reset({"extend": 0.1})
            sim.run(0.5, record=False)
            runs.append((sim.data.qpos.copy(), sim.chamber_pressures(), sim.air_consumed()))
    assert abs(runs[0][0][0] - 0.1) > 1e-3  # the piston moved
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, b)


def mass_residuals(model: PneumaticModel, timestep: float) -> tuple[float, ...]:
    """Relative mismatch of each chamber's mass change p V/(R T) and its integrated net flow after 0.5 s."""
    run = random_exchange(model, timestep=timestep)
    return tuple(abs(net - change) / abs(change) for net, change in zip(run.nets, run.changes, strict=True))


@pytest.mark.parametrize("kind", ["two_3way", "closed_center_53", "four_22"])
def test_each_chamber_balances_its_mass_with_valve_dynamics(single_axis: PneumaticModel, kind: str) -> None:
    """Euler, the only family valve dynamics run with: the residual is first order in the step."""
    model = with_circuit(single_axis, kind, dataclasses.replace(TYPICAL, closed_leakage=0.01),
                         coulomb_friction=0.0, stiction_friction=0.0)
    coarse, fine = mass_residuals(model, 1e-4), mass_residuals(model, 5e-5)
    for r_coarse, r_fine in zip(coarse, fine, strict=True):
        assert r_coarse <= 1e-2
        assert r_fine <= r_coarse / 2 * 1.05


def test_slow_spools_a_seal_leak_and_a_shared_reservoir_together_balance_every_mass(
        single_axis: PneumaticModel) -> None:
    """closed_center_53 with every feature of its joint on: the reservoir's balance to 1e-6, its draw the
    two meters, the seal's two integrals exact negatives and the spool one spool seen from both sides."""
    model = on_line(single_axis, "closed_center_53", SMALL, valve_dynamics=TYPICAL,
                    leakage=Leakage(law="laminar", seal=SEAL))
    d, history = step_open_loop(model, PHASES["closed_center_53"])
    params, supply = model.parameters["extend"], model.supplies["line"]
    adr = model.reservoirs["line"]
    meter1, meter2 = int(model.mass_addresses[0]), int(model.chamber2_mass_addresses[0])
    drawn = float(d.act[adr + activation.RESERVOIR_DRAWN])
    delivered = float(d.act[adr + activation.RESERVOIR_DELIVERED])
    stored = supply.volume / (params.gas_constant * params.supply_temperature)
    change = stored * (float(d.act[adr + activation.RESERVOIR_PRESSURE]) - supply.set_pressure)
    assert d.act[meter1] > 1e-5 and d.act[meter2] > 1e-5 and delivered > 0.0
    assert drawn == pytest.approx(float(d.act[meter1] + d.act[meter2]), rel=1e-9)
    assert change == pytest.approx(delivered - drawn, rel=1e-6)
    first, second = spool_blocks(model)
    openings = np.array([(a[first], a[second]) for a in history])
    assert np.array_equal(openings[:, 1], -openings[:, 0]) and openings[:, 0].max() == 1.0
    assert openings[:, 0].min() == -1.0
    seal1 = model.mass_addresses[0] - activation.SUPPLY_MASS + activation.leakage_slot(params.thermal_model)
    chamber2 = model.chamber2_parameters["extend"]
    seal2 = (int(model.chamber2_pressure_addresses[0]) - (chamber2.activation_size - 1)
             + activation.leakage_slot(chamber2.thermal_model))
    assert d.act[seal1 + activation.SEAL_MASS] != 0.0
    assert d.act[seal2 + activation.SEAL_MASS] == -d.act[seal1 + activation.SEAL_MASS]
