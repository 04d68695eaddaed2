"""Valve circuits beyond the paper's (docs/physics.md, "Valve circuits"): chamber 2 as a state of its own."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import actuator_derivatives
from pneumarm.actuator.parameters import CIRCUITS, Circuit, Iso6358Valve
from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.errors import ControllerError, ParameterError
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.simulator import Simulator

TWO_PRESSURE = tuple(c for c in CIRCUITS if c != "paper")


def with_circuit(model: PneumaticModel, kind: str, **changes: object) -> PneumaticModel:
    params = model.parameters["extend"]
    return model.with_parameters(extend=dataclasses.replace(params, circuit=Circuit(kind=kind), **changes))


class RandomCommands:
    """Open loop: seeded random valve commands in each circuit's range, every control period."""

    name = "random_commands"
    valve_commands = True

    def __init__(self, seed: int = 0, value: float | None = None) -> None:
        self.seed, self.value = seed, value

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.low = 0.0 if plant.circuit(0) in ("paper", "two_3way") else -1.0

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        command[:] = self.value if self.value is not None else self.rng.uniform(self.low, 1.0, command.shape)


def chamber_masses(model: PneumaticModel, sim: Simulator) -> tuple[float, float]:
    """(m1, m2) = p V / (R T) of both chambers, T from each chamber's polytropic law (eq 1-3)."""
    out = []
    q = float(sim.data.qpos[0])
    for aid, params, address in ((model.actuator_ids[0], model.parameters["extend"], model.pressure_addresses[0]),
                                 (model.chamber2_actuator_ids[0], model.chamber2_parameters["extend"],
                                  model.chamber2_pressure_addresses[0])):
        p = float(sim.data.act[address])
        p_ref, t_ref = sim.model.actuator_dynprm[aid, activation.DYN_P_REF:activation.DYN_T_REF + 1]
        n = params.polytropic_exponent
        gear = float(sim.model.actuator_gear[aid, 0])
        volume = params.chamber_volume(q, gear)
        out.append(p * volume / (params.gas_constant * t_ref * (p / p_ref) ** ((n - 1) / n)))
    return out[0], out[1]


def test_a_two_pressure_circuit_adds_chamber_2_on_the_opposite_gear(single_axis: PneumaticModel) -> None:
    for kind in TWO_PRESSURE:
        model = with_circuit(single_axis, kind)
        m = model.model
        second = int(model.chamber2_actuator_ids[0])
        assert m.nu == 2 and mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, second) == "extend.chamber2"
        assert m.actuator_gear[second, 0] == -m.actuator_gear[0, 0]
        assert m.actuator_user[0, activation.USER_CIRCUIT] == activation.CIRCUIT_CODES[kind]
        # Chamber 1 no longer carries the regulated term; chamber 2 starts at ps2 (its default).
        assert m.actuator_biasprm[0, activation.BIAS_D2] == 0.0
        assert m.key_act[0, model.chamber2_pressure_addresses[0]] == single_axis.parameters["extend"].regulated_pressure
        # Chamber 2 is smallest at the extended end (the far end of the range from chamber 1's reference).
        assert model.chamber2_parameters["extend"].reference_position == 0.2
    assert single_axis.model.nu == 1 and single_axis.circuits == ("paper",)


@dataclasses.dataclass(frozen=True)
class Exchange:
    """0.5 s of seeded random commands from x = 0.1 m (:func:`random_exchange`)."""

    start: tuple[float, float]
    """Chamber 1's and chamber 2's mass p V/(R T) at the start [kg]."""
    changes: tuple[float, float]
    """Their mass changes [kg]."""
    nets: tuple[float, float]
    """Their integrated net flows [kg]."""
    travel: float
    """How far the piston ended from where it started [m]."""
    air: float
    """The joint's air consumed [kg]."""
    meters: tuple[float, float]
    """The two chambers' air meters [kg]."""


def random_exchange(model: PneumaticModel, **simulator: Any) -> Exchange:
    """Run 0.5 s of seeded random commands on the joint of ``model`` (``simulator``: Simulator options)."""
    with Simulator(model, RandomCommands(seed=7), **simulator) as sim:
        sim.reset({"extend": 0.1})
        m1, m2 = chamber_masses(model, sim)
        sim.run(0.5, record=False)
        n1, n2 = chamber_masses(model, sim)
        act = sim.data.act
        return Exchange(start=(m1, m2), changes=(n1 - m1, n2 - m2), travel=abs(float(sim.data.qpos[0]) - 0.1),
                        nets=(float(act[model.mass_addresses[0] - activation.SUPPLY_MASS + activation.NET_MASS]),
                              float(act[model.chamber2_mass_addresses[0] - activation.SUPPLY_MASS
                                        + activation.NET_MASS])),
                        air=float(sim.air_consumed()[0]),
                        meters=(float(act[model.mass_addresses[0]]), float(act[model.chamber2_mass_addresses[0]])))


@pytest.mark.parametrize("kind", TWO_PRESSURE)
def test_each_circuit_balances_the_mass_of_each_chamber(single_axis: PneumaticModel, kind: str) -> None:
    """Random commands on both chambers for 0.5 s: each chamber's mass change is its counted net flow."""
    model = with_circuit(single_axis, kind, coulomb_friction=0.0, stiction_friction=0.0)
    run = random_exchange(model, integrator="rk4", timestep=2.5e-5)
    assert run.travel > 1e-3  # the piston moved
    for change, net in zip(run.changes, run.nets, strict=True):
        assert abs(change) > 1e-2 * min(run.start)  # a real exchange of air
        assert abs(net - change) <= 1e-6 * abs(change)
    # The joint's air is what both chambers drew from the supply.
    assert run.air == run.meters[0] + run.meters[1] and run.air > 0.0


@pytest.mark.parametrize("kind", ["closed_center_53", "four_22", "proportional_53"])
def test_a_closed_centre_traps_the_air(single_axis: PneumaticModel, kind: str) -> None:
    """Command 0 (centre): no air moves; at rest the pressures stay exactly, moving they follow p V^n."""
    model = with_circuit(single_axis, kind, coulomb_friction=0.0, stiction_friction=0.0)
    m, user = model.model, model.model.actuator_user
    for aid in (0, int(model.chamber2_actuator_ids[0])):
        rows = m.actuator_dynprm[aid], m.actuator_gainprm[aid], m.actuator_biasprm[aid]
        size = int(m.actuator_actnum[aid])
        for p, t in ((150e3, 0.0), (300e3, 0.013), (360e3, 0.5)):  # any pressure, any carrier phase
            act = np.zeros(size)
            act[-1] = p
            dot = np.full(size, np.nan)
            actuator_derivatives(*rows, act, 0.07 * m.actuator_gear[aid, 0], 0.0, 0.0, t, dot, user=user[aid])
            assert np.all(dot == 0.0)  # piston at rest: nothing changes
    with Simulator(model, RandomCommands(value=0.0), integrator="rk4", timestep=2.5e-5) as sim:
        sim.reset({"extend": 0.1}, {"extend": 300e3})  # unbalanced: the piston moves on the air springs
        m1, m2 = chamber_masses(model, sim)
        sim.run(0.3, record=False)
        assert abs(sim.data.qpos[0] - 0.1) > 1e-3
        n1, n2 = chamber_masses(model, sim)
        assert abs(n1 - m1) <= 1e-6 * m1 and abs(n2 - m2) <= 1e-6 * m2
        assert sim.air_consumed()[0] == 0.0


def test_a_proportional_spool_at_full_opening_is_the_on_off_valve_held_open(single_axis: PneumaticModel) -> None:
    """Kernel rates at x = +1 (-1) equal the 3-way chamber valve held at fill (vent), whatever the overlap."""
    exact = dataclasses.replace(single_axis.parameters["extend"],
                                circuit=Circuit(kind="proportional_53", overlap=0.1))
    proportional = single_axis.with_parameters(extend=exact)
    on_off = with_circuit(single_axis, "two_3way")
    rows_p = [proportional.model.actuator_dynprm[0], proportional.model.actuator_gainprm[0],
              proportional.model.actuator_biasprm[0]]
    rows_o = [on_off.model.actuator_dynprm[0], on_off.model.actuator_gainprm[0], on_off.model.actuator_biasprm[0]]
    slot = int(proportional.model.actuator_user[0, activation.USER_CIRCUIT_ACT])
    for x, duty in ((1.0, 1.0), (-1.0, 0.0)):
        for p1, velocity in ((150e3, 0.0), (300e3, 0.2), (360e3, -0.3)):
            act_p = np.array([0.0, 0.0, x, p1])
            act_o = np.array([0.0, 0.0, p1])
            dot_p, dot_o = np.zeros(4), np.zeros(3)
            actuator_derivatives(*rows_p, act_p, 0.05, velocity, x, 0.0, dot_p,
                                 user=proportional.model.actuator_user[0])
            actuator_derivatives(*rows_o, act_o, 0.05, velocity, duty, 0.0, dot_o, user=on_off.model.actuator_user[0])
            assert dot_p[slot] == 0.0  # the spool rests at its command
            assert np.array_equal(dot_p[[0, 1, 3]], dot_o)
    # With leakage, inside the overlap only the leakage flows: 2 % of each path's full flow.
    spool = dataclasses.replace(exact, circuit=Circuit(kind="proportional_53", overlap=0.1, leakage=0.02))
    proportional = single_axis.with_parameters(extend=spool)
    rows_p = [proportional.model.actuator_dynprm[0], proportional.model.actuator_gainprm[0],
              proportional.model.actuator_biasprm[0]]
    act = np.array([0.0, 0.0, 0.05, 300e3])
    dot = np.zeros(4)
    actuator_derivatives(*rows_p, act, 0.05, 0.0, 0.05, 0.0, dot, user=proportional.model.actuator_user[0])
    t1 = 293.15 * (300e3 / spool.atmospheric_pressure) ** (0.4 / 1.4)  # the polytropic law from the packed p10
    fill = spool.valve.flows(1.0, True, spool.supply_pressure, 293.15, 300e3, t1, 101.3e3, 293.15, 1.4, 287.05)[0]
    vent = spool.valve.flows(0.0, False, spool.supply_pressure, 293.15, 300e3, t1, 101.3e3, 293.15, 1.4, 287.05)[1]
    assert dot[activation.NET_MASS] == pytest.approx(0.02 * (fill - vent), rel=1e-12)


def test_legacy_controllers_are_refused_on_two_pressure_circuits(single_axis: PneumaticModel) -> None:
    from test_bridge import ConstantDuty
    with pytest.raises(ParameterError, match=r"writes one duty per joint .* circuit 'four_22'"):
        Simulator(with_circuit(single_axis, "four_22"), ConstantDuty())


def test_a_command_outside_the_circuit_range_is_refused(single_axis: PneumaticModel) -> None:
    with Simulator(with_circuit(single_axis, "two_3way"), RandomCommands(value=-0.5)) as sim, \
            pytest.raises(ControllerError, match=r"command\[0, 0\] = -0.5 for joint 'extend' "
                                                 r"\(circuit 'two_3way'\).* \[0, 1\]"):
        sim.step()


def test_circuit_keys_are_parameter_paths(single_axis: PneumaticModel) -> None:
    from pneumarm.actuator.parameter_paths import field_paths, replace_paths
    paths = {f.path for f in field_paths(single_axis.parameters["extend"])}
    assert {"circuit.kind", "circuit.dead_volume", "circuit.spool_bandwidth", "circuit.overlap"} <= paths
    changed = replace_paths(single_axis.parameters["extend"], {"circuit.kind": "four_22"})
    assert changed.circuit.kind == "four_22"
    with pytest.raises(ParameterError, match="circuit.kind|kind"):
        replace_paths(single_axis.parameters["extend"], {"circuit.kind": "five_way"})
    with pytest.raises(ParameterError, match="overlap"):
        Circuit(kind="four_22", overlap=0.1)


def test_two_3way_with_chamber_2_at_the_regulated_pressure_is_the_paper_model(single_axis: PneumaticModel) -> None:
    """At p2 = ps2: the same joint force, the same chamber-1 rates, and the regulator's supply draw is chamber 2's."""
    paper = single_axis
    two = with_circuit(single_axis, "two_3way")
    params = paper.parameters["extend"]
    for model in (paper, two):
        assert model.model.opt.timestep == paper.model.opt.timestep
    rows = []
    for model in (paper, two):
        data = mujoco.MjData(model.model)
        from pneumarm.actuator.bridge import CallbackDispatcher
        CallbackDispatcher.acquire()
        try:
            data.qpos[0], data.qvel[0] = 0.08, 0.3
            data.act[model.pressure_addresses[0]] = 280e3
            if model is two:
                data.act[model.chamber2_pressure_addresses[0]] = params.regulated_pressure
            for aid in range(model.model.nu):
                model.model.actuator_dynprm[aid, activation.DYN_P_REF] = 101.3e3
            data.ctrl[:] = 0.0
            data.ctrl[0] = 1.0  # chamber 1 filling; chamber 2's valve exhausting (duty 0)
            mujoco.mj_forward(model.model, data)
            rows.append((float(data.qfrc_actuator[0]), data.act_dot.copy()))
        finally:
            CallbackDispatcher.release()
    (force_p, dot_p), (force_t, dot_t) = rows
    assert force_t == pytest.approx(force_p, rel=1e-12)
    net, supply, p_dot = dot_p[0], dot_p[1], dot_p[2]
    assert dot_t[0] == net and dot_t[2] == p_dot  # chamber 1 exactly as the paper's
    # The paper's supply draw includes the regulator feeding chamber 2 as it grows (here it shrinks).
    regulated = -params.regulated_pressure * params.regulated_displacement * 0.3 / (params.gas_constant * 293.15)
    assert supply == pytest.approx(dot_t[1] + regulated, rel=1e-12)


def test_every_valve_of_a_circuit_counts_its_own_switches(single_axis: PneumaticModel) -> None:
    """A 5/3 spool switches on |u| either way; four 2/2 valves each on their own side of the command."""
    counts = {}
    for kind, value in (("closed_center_53", 0.5), ("closed_center_53", -0.5), ("four_22", 0.5),
                        ("four_22", -0.5), ("two_3way", 0.5)):
        with Simulator(with_circuit(single_axis, kind), RandomCommands(value=value)) as sim:
            rec = sim.run(0.2, record=False)
            counts[kind, value] = {name: (n, round(peak, 9)) for name, (n, peak) in rec.valve_switches.items()}
            assert rec.switches[0] == sum(n for n, _ in rec.valve_switches.values())
    # 0.2 s of a 20 ms carrier at half duty: 10 pulses, 20 switches (the run starts closed).
    # (a run shorter than the 1 s window: its peak rate is its mean, 100 per second)
    assert counts["closed_center_53", 0.5] == counts["closed_center_53", -0.5] == {"extend.spool": (20, 100.0)}
    assert counts["four_22", 0.5]["extend.chamber1_fill"][0] == 20 == counts["four_22", 0.5]["extend.chamber2_fill"][0]
    assert counts["four_22", 0.5]["extend.chamber1_vent"][0] == 0 == counts["four_22", -0.5]["extend.chamber1_fill"][0]
    assert counts["four_22", -0.5]["extend.chamber1_vent"][0] == 20
    assert set(counts["two_3way", 0.5]) == {"extend.chamber1", "extend.chamber2"}


class Reversing:
    """Open loop: a 5/3 spool held fully to one side, reversed every ``every`` seconds (+1, -1, +1, ...)."""

    name = "reversing"
    valve_commands = True

    def __init__(self, every: float, rest: float = 0.0) -> None:
        self.every, self.rest = every, rest

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        pass

    def compute(self, time: float, reference: Reference, measurement: Measurement, command: np.ndarray) -> None:
        phase = int(round(time / self.every, 9))
        command[:] = 1.0 if phase % 2 == 0 else -1.0
        if self.rest and round(time / self.every, 9) % 1.0 < self.rest:  # a centred pause before each side
            command[:] = 0.0


@pytest.mark.parametrize("rest", [0.0, 0.5])
def test_a_spool_reversed_from_side_to_side_counts_both_switchings(single_axis: PneumaticModel, rest: float) -> None:
    """+1 straight to -1 is two switchings of a 5/3 valve (through the centre), as it is with a pause there."""
    with Simulator(with_circuit(single_axis, "closed_center_53"), Reversing(0.1, rest)) as sim:
        sim.reset({"extend": 0.1})
        rec = sim.run(0.5, record=False)  # sides +, -, +, -, +: opened once, then four reversals
    assert rec.status == "ok"
    assert rec.valve_switches["extend.spool"][0] == 1 + 4 * 2 == rec.switches[0]


def test_the_paper_circuit_given_explicitly_is_the_default_bit_for_bit(single_axis: PneumaticModel) -> None:
    """`kind = "paper"` writes no circuit slot and adds no actuator: the same model and the same run."""
    from test_bridge import ConstantDuty
    explicit = with_circuit(single_axis, "paper")
    for name in ("actuator_dynprm", "actuator_gainprm", "actuator_biasprm", "actuator_user", "key_act",
                 "actuator_ctrlrange"):
        assert np.array_equal(getattr(explicit.model, name), getattr(single_axis.model, name)), name
    assert not np.any(single_axis.model.actuator_user[:, activation.USER_CIRCUIT:activation.USER_CIRCUIT_ACT + 1])
    runs = []
    for model in (single_axis, explicit):
        with Simulator(model, ConstantDuty(random_seed=5)) as sim:
            sim.reset({"extend": 0.05})
            rec = sim.run(0.4, record=False)
            runs.append((sim.data.qpos.copy(), sim.data.act.copy(), rec.switches.copy(), rec.valve_switches))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
    assert runs[0][3] == {}  # one valve per joint: the per-joint counts are the per-valve ones


def test_a_spool_too_fast_for_the_time_step_is_refused(single_axis: PneumaticModel) -> None:
    params = dataclasses.replace(single_axis.parameters["extend"],
                                 circuit=Circuit(kind="proportional_53", spool_bandwidth=2000.0))
    with pytest.raises(ParameterError, match=r"circuit.spool_bandwidth = 2000.0 Hz: .* must be <= 1591.55 Hz"):
        Simulator(single_axis.with_parameters(extend=params), RandomCommands(value=0.0))


def test_a_circuit_table_with_its_own_chamber_2_valve_loads_from_pneumatics_toml(
        single_axis: PneumaticModel, tmp_path: Path) -> None:
    folder = tmp_path / "axis"
    shutil.copytree(single_axis.folder, folder)
    with (folder / "pneumatics.toml").open("a") as stream:
        stream.write("""
[actuators.extend.circuit]
kind = "four_22"
dead_volume = 3.0e-5
initial_pressure = 150.0e3

[actuators.extend.circuit.valve]
model = "iso6358"
fill_conductance = 1.2e-9
fill_critical_ratio = 0.3
exhaust_conductance = 1.5e-9
exhaust_critical_ratio = 0.3
rated_cycles = 2e7
""")
    model = load_model(folder)
    params = model.parameters["extend"]
    assert params.circuit.kind == "four_22" and isinstance(params.chamber2_valve, Iso6358Valve)
    second = int(model.chamber2_actuator_ids[0])
    assert model.model.actuator_dynprm[second, activation.DYN_V0] == 3.0e-5
    assert model.model.actuator_gainprm[second, activation.GAIN_VALVE] == Iso6358Valve.code()
    assert model.model.key_act[0, model.chamber2_pressure_addresses[0]] == 150.0e3
    with Simulator(model, RandomCommands(seed=1)) as sim:
        rec = sim.run(0.1, record=False)
        assert sim.chamber2_pressures()[0] != 150.0e3  # chamber 2 runs on its own valve
        assert set(rec.valve_switches) == {"extend.chamber1_fill", "extend.chamber1_vent", "extend.chamber2_fill",
                                           "extend.chamber2_vent"}


def test_a_supply_drop_starves_both_chambers_valves(single_axis: PneumaticModel) -> None:
    from pneumarm.actuator.activation import GAIN_PS1
    from pneumarm.motion.script import FaultStep
    model = with_circuit(single_axis, "two_3way")
    second = int(model.chamber2_actuator_ids[0])
    with Simulator(model, RandomCommands(value=0.5)) as sim:
        sim.inject_fault(FaultStep(joint="extend", fault="supply_drop", pressure=150e3))
        assert sim.model.actuator_gainprm[0, GAIN_PS1] == sim.model.actuator_gainprm[second, GAIN_PS1] == 150e3
        sim.reset()
        supply = model.parameters["extend"].supply_pressure
        assert sim.model.actuator_gainprm[0, GAIN_PS1] == sim.model.actuator_gainprm[second, GAIN_PS1] == supply


def test_the_time_step_check_covers_chamber_2(single_axis: PneumaticModel) -> None:
    """A tiny chamber-2 dead volume makes chamber 2 the stiffest chamber: refused, naming it."""
    params = dataclasses.replace(single_axis.parameters["extend"], circuit=Circuit(kind="two_3way", dead_volume=1e-8))
    with pytest.raises(ParameterError, match=r"too large for the chamber of joint 'extend.chamber2'"):
        Simulator(single_axis.with_parameters(extend=params), RandomCommands(value=0.0))


def test_reset_sets_chamber_2_pressures_by_name(single_axis: PneumaticModel) -> None:
    with Simulator(with_circuit(single_axis, "closed_center_53"), RandomCommands(value=0.0)) as sim:
        sim.reset({"extend": 0.1}, {"extend": 250e3, "extend.chamber2": 180e3})
        assert sim.chamber_pressures()[0] == 250e3 and sim.chamber2_pressures()[0] == 180e3
        assert sim.measurement.pressure2[0] == 180e3
        with pytest.raises(ParameterError, match=r"'wrist.chamber2' is not a pneumatic joint"):
            sim.reset(pressures={"wrist.chamber2": 2e5})
    with Simulator(single_axis, RandomCommands(value=0.0)) as sim, \
            pytest.raises(ParameterError, match=r"'extend.chamber2' is not a pneumatic joint"):
        sim.reset(pressures={"extend.chamber2": 2e5})  # the paper's chamber 2 is regulated


@pytest.mark.parametrize("kind", ["four_22", "proportional_53"])
def test_python_callbacks_run_the_circuits_as_the_native_ones(single_axis: PneumaticModel, kind: str) -> None:
    model = with_circuit(single_axis, kind)
    states = []
    for native in (True, False):
        with Simulator(model, RandomCommands(seed=3), native=native) as sim:
            sim.run(0.05, record=False)
            states.append(sim.data.act.copy())
    assert np.array_equal(*states)
