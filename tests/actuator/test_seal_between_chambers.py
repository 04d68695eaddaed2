"""The seal leak between two chamber states (docs/physics.md, "Leakage"): two-pressure circuits."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from test_circuits import RandomCommands, chamber_masses, with_circuit

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import CallbackDispatcher, member_draw
from pneumarm.actuator.parameters import Leakage
from pneumarm.model.loader import PneumaticModel
from pneumarm.simulation.simulator import Simulator

SEAL = 1.0e-11  # [m^3/(s Pa)]: a worn seal (tests/actuator/test_leakage.py)


def sealed(model: PneumaticModel, kind: str, leakage: Leakage, **changes: object) -> PneumaticModel:
    """The single axis on circuit ``kind`` with ``leakage``, no friction unless ``changes`` give one."""
    return with_circuit(model, kind, **{"leakage": leakage, "coulomb_friction": 0.0, "stiction_friction": 0.0,
                                        **changes})


def blocks(model: PneumaticModel) -> tuple[int, int]:
    """Absolute act addresses of the leakage blocks of chamber 1 and chamber 2."""
    m, first = model.model, activation.leakage_slot(model.parameters["extend"].thermal_model)
    return (int(m.actuator_actadr[int(model.actuator_ids[0])]) + first,
            int(m.actuator_actadr[int(model.chamber2_actuator_ids[0])]) + first)


def test_a_seal_leak_couples_the_two_chamber_actuators(single_axis: PneumaticModel) -> None:
    model = sealed(single_axis, "closed_center_53", Leakage(seal=SEAL, atmosphere=SEAL))
    user = model.model.actuator_user
    one, two = int(model.actuator_ids[0]), int(model.chamber2_actuator_ids[0])
    assert user[one, activation.USER_SEAL] == activation.SEAL_TO_PEER and user[one, activation.USER_SEAL_PEER] == two
    assert user[two, activation.USER_SEAL] == activation.SEAL_FROM_PEER and user[two, activation.USER_SEAL_PEER] == one
    # Chamber 2 packs the same seal law and size (it evaluates chamber 1's call), and no vent leak.
    assert user[two, activation.USER_LEAK] == user[one, activation.USER_LEAK] == activation.LEAKAGE_LAMINAR
    assert user[two, activation.USER_LEAK_SEAL] == user[one, activation.USER_LEAK_SEAL] == SEAL
    assert user[two, activation.USER_LEAK_VENT] == 0.0
    assert model.model.actuator_actnum[two] == 3 + activation.LEAKAGE_SLOTS
    # No seal leak: no coupling, and chamber 2 keeps its layout (the vent leak alone is chamber 1's).
    vent = sealed(single_axis, "closed_center_53", Leakage(atmosphere=SEAL))
    two = int(vent.chamber2_actuator_ids[0])
    assert np.all(vent.model.actuator_user[:, activation.USER_SEAL] == activation.SEAL_ACCUMULATOR)
    assert vent.model.actuator_actnum[two] == 3 and vent.model.actuator_user[two, activation.USER_LEAK] == 0.0


@pytest.mark.parametrize(("law", "seal", "friction"), [("laminar", 1e-10, 5000.0), ("orifice", 2e-7, 5000.0),
                                                      ("orifice", 2e-7, 0.0)])
def test_the_seal_moves_mass_from_one_chamber_state_to_the_other(single_axis: PneumaticModel, law: str,
                                                                 seal: float, friction: float) -> None:
    """Valves closed (u = 0): m1 + m2 is conserved; what chamber 1 loses chamber 2 gains, bit for bit.

    Held by friction far above the piston force, the pressures approach each other; free, the
    piston swings on the two air springs and the seal flow reverses with it.
    """
    model = sealed(single_axis, "closed_center_53", Leakage(law=law, seal=seal), coulomb_friction=friction,
                   stiction_friction=friction)
    leak1, leak2 = blocks(model)
    with Simulator(model, RandomCommands(value=0.0), integrator="rk4", timestep=2.5e-5) as sim:
        sim.reset({"extend": 0.1}, {"extend": 300e3, "extend.chamber2": 150e3})
        m1, m2 = chamber_masses(model, sim)
        sim.run(0.5, record=False)
        n1, n2 = chamber_masses(model, sim)
        act = sim.data.act
        passed = float(act[leak1 + activation.SEAL_MASS])
        assert abs(passed) > 1e-3 * m1  # a real share crossed the seal (1000x the tolerance below)
        assert act[leak2 + activation.SEAL_MASS] == -passed  # one flow, two signs
        net1 = act[model.mass_addresses[0] - activation.SUPPLY_MASS + activation.NET_MASS]
        net2 = act[model.chamber2_mass_addresses[0] - activation.SUPPLY_MASS + activation.NET_MASS]
        assert net1 == -net2 == -passed
        assert abs((n1 + n2) - (m1 + m2)) <= 1e-6 * (m1 + m2)
        assert abs((n1 - m1) + passed) <= 1e-6 * abs(passed) and abs((n2 - m2) - passed) <= 1e-6 * abs(passed)
        # No accumulator with two pressures: the air meters count the valves only (closed: nothing).
        assert sim.air_consumed()[0] == 0.0
        p1, p2 = sim.chamber_pressures()[0], sim.chamber2_pressures()[0]
        if friction > 0.0:
            assert abs(sim.data.qpos[0] - 0.1) < 1e-5 and passed > 0.0 and 150e3 < p2 < p1 < 300e3
        else:
            assert abs(sim.data.qpos[0] - 0.1) > 1e-2


def test_the_pressures_approach_each_other_at_the_laminar_rate(single_axis: PneumaticModel) -> None:
    """Piston at rest, valves closed: dp1/dt = -n C (p1^2 - p2^2) / V1 and dp2/dt = n C (p1^2 - p2^2) / V2.

    From eq 3, dp/dt = n R T mdot / V at dV/dt = 0, with the laminar seal flow
    mdot = C (p1^2 - p2^2) / (R T1) out of chamber 1 and into chamber 2 (T2 = T1 = Ts at reset).
    """
    model = sealed(single_axis, "closed_center_53", Leakage(seal=SEAL))
    params, second = model.parameters["extend"], model.chamber2_parameters["extend"]
    p1, p2, q = 300e3, 150e3, 0.1
    with Simulator(model, RandomCommands(value=0.0)) as sim:
        sim.reset({"extend": q}, {"extend": p1, "extend.chamber2": p2})  # ends with mj_forward: act_dot at t = 0
        gear = float(model.model.actuator_gear[0, 0])
        v1, v2 = params.chamber_volume(q, gear), second.chamber_volume(q, -gear)
        n = params.polytropic_exponent
        drive = n * SEAL * (p1 * p1 - p2 * p2)
        assert sim.data.act_dot[model.pressure_addresses[0]] == pytest.approx(-drive / v1, rel=1e-12)
        assert sim.data.act_dot[model.chamber2_pressure_addresses[0]] == pytest.approx(drive / v2, rel=1e-12)


def test_the_seal_carries_chamber_1s_enthalpy_into_chamber_2(tmp_path) -> None:
    """Energy model, piston at rest, valves closed, no heat: the gas leaves chamber 1 at T1 and enters chamber 2 at T1.

    With dV/dt = 0 each chamber's first law reads V dp/dt = gamma R (T_in mdot_in - T mdot_out), so
    V1 dp1/dt = -gamma R T1 mdot and V2 dp2/dt = +gamma R T1 mdot, with T2 != T1 (gas entering at
    chamber 2's own temperature or at Ts would not match).
    """
    from test_bridge import energy_model_folder

    from pneumarm.model.loader import load_model

    base = load_model(energy_model_folder(tmp_path))
    model = sealed(base, "closed_center_53", Leakage(seal=SEAL), wall_heat_conductance=0.0)
    leak1, leak2 = blocks(model)
    params, second = model.parameters["extend"], model.chamber2_parameters["extend"]
    m = model.model
    d = mujoco.MjData(m)
    q, t1, t2 = 0.1, 330.0, 280.0
    d.qpos[0] = q
    start1 = int(m.actuator_actadr[int(model.actuator_ids[0])])
    start2 = int(m.actuator_actadr[int(model.chamber2_actuator_ids[0])])
    d.act[start1 + activation.TEMPERATURE], d.act[model.pressure_addresses[0]] = t1, 300e3
    d.act[start2 + activation.TEMPERATURE], d.act[model.chamber2_pressure_addresses[0]] = t2, 150e3
    d.ctrl[:] = 0.0  # the closed centre
    CallbackDispatcher.acquire()
    try:
        mujoco.mj_forward(m, d)
    finally:
        CallbackDispatcher.release()
    gear = float(m.actuator_gear[0, 0])
    v1, v2 = params.chamber_volume(q, gear), second.chamber_volume(q, -gear)
    seal = float(d.act_dot[leak1 + activation.SEAL_MASS])
    # The laminar law at chamber 1's upstream temperature.
    r, g = params.gas_constant, params.heat_capacity_ratio
    assert seal == pytest.approx(SEAL * (300e3**2 - 150e3**2) / (r * t1), rel=1e-12)
    assert d.act_dot[leak2 + activation.SEAL_MASS] == -seal
    assert d.act_dot[start1 + activation.NET_MASS] == -seal and d.act_dot[start2 + activation.NET_MASS] == seal
    assert v1 * d.act_dot[model.pressure_addresses[0]] == pytest.approx(-g * r * t1 * seal, rel=1e-12)
    assert v2 * d.act_dot[model.chamber2_pressure_addresses[0]] == pytest.approx(g * r * t1 * seal, rel=1e-12)


@pytest.mark.parametrize("kind", ["closed_center_53", "two_3way", "four_22", "proportional_53"])
def test_python_callbacks_couple_the_seal_as_the_native_ones(single_axis: PneumaticModel, kind: str) -> None:
    model = sealed(single_axis, kind, Leakage(seal=SEAL, atmosphere=SEAL))
    states = []
    for native in (True, False):
        with Simulator(model, RandomCommands(seed=3), native=native) as sim:
            sim.reset({"extend": 0.1}, {"extend": 250e3})
            sim.run(0.05, record=False)
            states.append(sim.data.act.copy())
    assert np.array_equal(*states)
    leak1, leak2 = blocks(model)
    assert states[0][leak1] != 0.0 and states[0][leak2] == -states[0][leak1]


def test_a_coupled_seal_on_a_shared_supply_draws_only_the_valves_fill(single_axis: PneumaticModel) -> None:
    """On a reservoir the coupled chambers draw their air meters: the seal passes no accumulator."""
    from test_supply_circuits import LINE, step_open_loop

    params = dataclasses.replace(single_axis.parameters["extend"], supply="line")
    model = sealed(single_axis.with_changes(parameters={"extend": params}, supplies={"line": LINE}),
                   "two_3way", Leakage(seal=SEAL, atmosphere=SEAL))
    d, _ = step_open_loop(model, [(400, 0.8, 0.5)])
    m = model.model
    leak1, _ = blocks(model)
    assert d.act_dot[leak1 + activation.SEAL_MASS] != 0.0
    for aid, meter in ((int(model.actuator_ids[0]), int(model.mass_addresses[0])),
                       (int(model.chamber2_actuator_ids[0]), int(model.chamber2_mass_addresses[0]))):
        start, count = m.actuator_actadr[aid], m.actuator_actnum[aid]
        draw = member_draw(m.actuator_dynprm[aid], m.actuator_gainprm[aid], m.actuator_biasprm[aid],
                           m.actuator_user[aid], float(d.actuator_velocity[aid]), d.act_dot[start:start + count])
        assert draw == d.act_dot[meter] >= 0.0
