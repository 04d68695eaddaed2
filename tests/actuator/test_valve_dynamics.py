"""Valve dynamics in the actuator kernel: the spool block, partial openings, closed-port leakage (docs/physics.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from pneumarm_controllers import PwmCascadeController
from scipy.integrate import solve_ivp
from test_bridge import ConstantDuty, assert_identical_open_loop_runs, chamber_mass

from pneumarm.actuator import activation
from pneumarm.actuator.bridge import CallbackDispatcher, actuator_derivatives, pack_parameters, pack_user
from pneumarm.actuator.parameters import Leakage, ValveDynamics
from pneumarm.errors import ParameterError
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.model.preflight import check_timestep, stiffness_limit
from pneumarm.physics import spool
from pneumarm.simulation.simulator import Simulator

TYPICAL = ValveDynamics(opening_dead_time=5e-3, closing_dead_time=5e-3, opening_time=3e-3, closing_time=3e-3)
"""The issue's figures: 5 ms dead time and 3 ms travel each way (an SMC SX90-class valve is slower)."""
BLOCK = activation.valve_dynamics_slot("polytropic")  # first slot of the block on the single axis


def with_dynamics(model: PneumaticModel, dynamics: ValveDynamics, **changes: object) -> PneumaticModel:
    params = dataclasses.replace(model.parameters["extend"], valve_dynamics=dynamics, **changes)
    return model.with_parameters(extend=params)


def test_the_block_sits_before_p1_and_starts_at_rest(single_axis: PneumaticModel) -> None:
    model = with_dynamics(single_axis, TYPICAL)
    assert model.model.actuator_actnum[0] == 6 and model.pressure_addresses[0] == 5
    user = model.model.actuator_user[0]
    assert user[activation.USER_VALVE_DYN] == activation.VALVE_DYNAMICS_LINEAR == spool.LAW_LINEAR
    assert activation.VALVE_DYNAMICS_LAG == spool.LAW_LAG
    assert user[activation.USER_VALVE_DYN_ACT] == BLOCK == 2
    both = with_dynamics(single_axis, TYPICAL, leakage=Leakage(seal=1e-12))
    assert both.model.actuator_user[0, activation.USER_VALVE_DYN_ACT] == 4 and both.pressure_addresses[0] == 7
    with Simulator(model, ConstantDuty(1.0)) as sim:
        sim.reset({"extend": 0.05}, {"extend": 250e3})
        assert sim.data.act[BLOCK:BLOCK + 3].tolist() == [0.0, 0.0, 0.0]  # de-energised, exhaust position
        mujoco.mj_forward(sim.model, sim.data)  # a forward pass (sensors, viewer) never moves the spool
        assert sim.data.act[BLOCK:BLOCK + 3].tolist() == [0.0, 0.0, 0.0]
        sim.run(0.007, record=False)  # 5 ms dead, then 2 ms of the 3 ms stroke
        assert sim.data.act[BLOCK] == pytest.approx(2.0 / 3.0, abs=1e-9)
        sim.reset({"extend": 0.05}, {"extend": 250e3})
        assert sim.data.act[BLOCK:BLOCK + 3].tolist() == [0.0, 0.0, 0.0]


def test_arm_keyframes_keep_their_pressures_with_the_block() -> None:
    arm = load_model("mm2_arm")
    grown = arm.with_parameters(**{j: dataclasses.replace(arm.parameters[j], valve_dynamics=TYPICAL)
                                   for j in arm.joints})
    assert grown.model.na == arm.model.na + activation.VALVE_DYNAMICS_SLOTS * len(arm.joints)
    for k in range(arm.model.nkey):
        np.testing.assert_array_equal(grown.model.key_act[k, grown.pressure_addresses],
                                      arm.model.key_act[k, arm.pressure_addresses])


def instant_closed_loop(model: PneumaticModel) -> tuple[np.ndarray, np.ndarray]:
    result = run_step(PwmCascadeController(), "end", 0.025, duration=1.0, model=model)
    return result.recording.signal("position", "extend"), result.recording.signal("pressure", "extend")


def test_neutral_and_an_instant_spool_are_bit_identical_to_the_instant_valve(single_axis: PneumaticModel) -> None:
    """Off (the neutral table) is today's path; on, a stroke of 1e-300 s without dead time gives mean
    openings of exactly 0 or 1, so the blend takes the same rates bit for bit (the block itself aside)."""
    instant = ValveDynamics(opening_time=1e-300, closing_time=1e-300)
    assert instant.active and not ValveDynamics().active
    runs = [instant_closed_loop(m) for m in (single_axis, with_dynamics(single_axis, ValveDynamics()),
                                             with_dynamics(single_axis, instant))]
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert np.array_equal(a, b)


def _arm_with_edges(edges: str) -> PneumaticModel:
    arm = load_model("mm2_arm")
    return arm.with_parameters(**{j: dataclasses.replace(arm.parameters[j], pwm_edges=edges) for j in arm.joints})


def _with_instant_spools(arm: PneumaticModel) -> PneumaticModel:
    instant = ValveDynamics(opening_time=1e-300, closing_time=1e-300)
    return arm.with_parameters(**{j: dataclasses.replace(arm.parameters[j], valve_dynamics=instant)
                                  for j in arm.joints})


@pytest.mark.slow
def test_an_instant_spool_on_every_arm_joint_is_bit_identical_with_step_edges() -> None:
    arm = _arm_with_edges("step")
    assert_identical_open_loop_runs(arm, _with_instant_spools(arm))


@pytest.mark.slow
def test_an_instant_spool_on_every_arm_joint_agrees_to_rounding_with_exact_edges() -> None:
    # With exact edges the spool integrates its opening segment by segment in seconds, and
    # open_fraction sums the open windows in carrier phase: the same fraction, rounded differently
    # (measured 5e-13 relative after 0.5 s of random duties), so not bit for bit.
    arm = load_model("mm2_arm")
    assert all(p.pwm_edges == "exact" for p in arm.parameters.values())
    runs = []
    for model in (arm, _with_instant_spools(arm)):
        with Simulator(model, ConstantDuty(random_seed=11)) as sim:
            sim.reset()
            sim.run(0.5, record=False)
            runs.append((sim.data.qpos.copy(), sim.chamber_pressures(), sim.air_consumed()))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-15)


def held(model: PneumaticModel, dynamics: ValveDynamics, **changes: object) -> PneumaticModel:
    """Friction far above the piston force: the piston stays where it is."""
    return with_dynamics(model, dynamics, coulomb_friction=5000.0, stiction_friction=5000.0, **changes)


def test_a_pulse_shorter_than_the_dead_time_passes_no_air(single_axis: PneumaticModel) -> None:
    """4 ms pulses against a 5 ms dead time: the run is the valve that never opens, bit for bit; 6 ms pulses fill."""
    model = held(single_axis, TYPICAL)
    results = {}
    for duty in (0.0, 0.2, 0.3):
        with Simulator(model, ConstantDuty(duty)) as sim:
            sim.reset({"extend": 0.1}, {"extend": 150e3})
            sim.run(0.2, record=False)
            results[duty] = (sim.chamber_pressures()[0], sim.data.act[activation.NET_MASS], sim.data.act[BLOCK])
    assert results[0.2] == results[0.0]
    assert results[0.2][2] == 0.0  # the spool never left the exhaust position
    assert results[0.3][1] > results[0.0][1] + 1e-6  # 1 ms of stroke per period lets air in


def kernel_rates(params: object, act: np.ndarray, duty: float, timestep: float = 1e-4) -> np.ndarray:
    dyn, gain, bias = pack_parameters(params, 1.0, params.atmospheric_pressure, params.supply_temperature)
    out = np.full(act.shape, np.nan)
    actuator_derivatives(dyn, gain, bias, act, 0.05, 0.0, duty, 0.0, out, timestep=timestep, user=pack_user(params))
    return out


def test_a_valve_held_part_open_blends_its_port_flows(extend_parameters: object) -> None:
    """At opening x (here moving slowly: a 1 s stroke) the chamber takes x F_fill - (1 - x) F_exhaust:
    dp/dt = n R T1 (x F - (1 - x) E) / V at rest, F and E the open ports' flows (eq 4)."""
    params = dataclasses.replace(extend_parameters, valve_dynamics=ValveDynamics(opening_time=1.0, closing_time=1.0))
    p1, x, dt = 250e3, 0.4, 1e-4
    act = np.array([0.0, 0.0, x, 1.0, 0.0, p1])  # moving towards the fill position
    rates = kernel_rates(params, act, 1.0, dt)
    mean = x + 0.5 * dt / 1.0  # the stroke's mean over the step
    t1 = params.supply_temperature * (p1 / params.atmospheric_pressure) ** (
        (params.polytropic_exponent - 1) / params.polytropic_exponent)
    flow = dict(zip(("fill", "exhaust"), (
        params.valve.flows(1.0, True, params.supply_pressure, params.supply_temperature, p1, t1,
                           params.atmospheric_pressure, params.supply_temperature, params.heat_capacity_ratio,
                           params.gas_constant)[0],
        params.valve.flows(0.0, False, params.supply_pressure, params.supply_temperature, p1, t1,
                           params.atmospheric_pressure, params.supply_temperature, params.heat_capacity_ratio,
                           params.gas_constant)[1]), strict=True))
    volume = params.dead_volume + params.controlled_displacement * 0.05
    mdot = mean * flow["fill"] - (1 - mean) * flow["exhaust"]
    expected = params.polytropic_exponent * params.gas_constant * t1 * mdot / volume
    assert rates[-1] == pytest.approx(expected, rel=1e-12)
    assert rates[activation.NET_MASS] == pytest.approx(mdot, rel=1e-12)
    assert rates[activation.SUPPLY_MASS] == pytest.approx(mean * flow["fill"], rel=1e-12)
    assert rates[BLOCK] == pytest.approx(1.0, rel=1e-9)  # the spool's speed, 1/stroke


def test_a_leaking_closed_port_fills_a_plugged_chamber_at_the_derived_rate(single_axis: PneumaticModel) -> None:
    """Valve in its exhaust position, exhaust plugged: only the closed fill port's share eps passes,
    dp/dt = n R T1(p) eps F(ps, p) / V with the piston held (solved by scipy)."""
    eps = 0.1
    base = single_axis.parameters["extend"]
    valve = dataclasses.replace(base.valve, exhaust_area=0.0)
    model = held(single_axis, ValveDynamics(closed_leakage=eps), valve=valve)
    params = model.parameters["extend"]
    p0, duration, x = 120e3, 0.3, 0.1
    volume = params.dead_volume + params.controlled_displacement * x
    n, r = params.polytropic_exponent, params.gas_constant

    def rate(_: float, p: np.ndarray) -> list[float]:
        t1 = params.supply_temperature * (p[0] / p0) ** ((n - 1) / n)
        fill, _ = params.valve.flows(1.0, True, params.supply_pressure, params.supply_temperature, p[0], t1,
                                     params.atmospheric_pressure, params.supply_temperature,
                                     params.heat_capacity_ratio, r)
        return [n * r * t1 * eps * fill / volume]

    expected = solve_ivp(rate, (0.0, duration), [p0], rtol=1e-10, atol=1e-6).y[0, -1]
    with Simulator(model, ConstantDuty(0.0), timestep=2.5e-5) as sim:
        sim.reset({"extend": x}, {"extend": p0})
        sim.run(duration, record=False)
        assert abs(sim.data.qpos[0] - x) < 1e-6
        p1 = sim.chamber_pressures()[0]
    assert p1 - p0 > 0.2 * (expected - p0) and p1 > p0 + 20e3  # a real rise
    assert p1 == pytest.approx(expected, rel=1e-4)


def mass_residual(model: PneumaticModel, timestep: float) -> float:
    with Simulator(model, PwmCascadeController(), timestep=timestep) as sim:
        sim.reset({"extend": 0.0})
        m0 = chamber_mass(model, sim.data)
        sim.reference.position[0] = 0.05
        sim.run(2.0, record=False)
        change = chamber_mass(model, sim.data) - m0
        return float(abs(sim.data.act[activation.NET_MASS] - change) / abs(change))


def test_mass_balance_with_valve_dynamics_converges_with_the_step(single_axis: PneumaticModel) -> None:
    model = with_dynamics(single_axis, dataclasses.replace(TYPICAL, closed_leakage=0.01))
    residuals = [mass_residual(model, dt) for dt in (1e-4, 5e-5, 2.5e-5)]
    assert residuals[0] <= 1e-2
    # First-order integration: the residual falls at least in proportion to the step.
    assert residuals[1] <= residuals[0] / 2 * 1.05
    assert residuals[2] <= residuals[1] / 2 * 1.05


def test_halving_the_step_converges_the_closed_loop(single_axis: PneumaticModel) -> None:
    model = with_dynamics(single_axis, TYPICAL)
    runs = {dt: run_step(PwmCascadeController(), "end", 0.025, duration=1.0, model=model, timestep=dt)
            for dt in (1e-4, 5e-5, 2.5e-5)}
    x = {dt: r.recording.signal("position", "extend") for dt, r in runs.items()}
    coarse = np.max(np.abs(x[1e-4] - x[2.5e-5]))
    fine = np.max(np.abs(x[5e-5] - x[2.5e-5]))
    assert coarse < 2e-3 and fine < coarse  # within 2 mm of a 25 mm step, and closer at the finer step


def test_native_python_and_compiled_loops_agree(single_axis: PneumaticModel) -> None:
    model = with_dynamics(single_axis, dataclasses.replace(TYPICAL, law="lag", closed_leakage=0.01),
                          pwm_edges="exact")
    runs = [run_step(PwmCascadeController(), "end", 0.025, duration=0.3, model=model, native=native)
            for native in (True, False)]
    native, python = (r.recording.columns() for r in runs)
    for key in native:
        assert np.array_equal(native[key], python[key], equal_nan=True), key
    with Simulator(with_dynamics(single_axis, TYPICAL), PwmCascadeController()) as sim:
        recordings = []
        for compiled in (True, False):
            sim.reset({"extend": 0.0}, reference={"extend": 0.02})
            recordings.append(sim.run(0.3, compiled=compiled).columns())
    for key in recordings[0]:
        assert np.array_equal(recordings[0][key], recordings[1][key], equal_nan=True), key


def test_rk4_is_refused(single_axis: PneumaticModel) -> None:
    with pytest.raises(ParameterError, match=r"ActuatorParameters\[extend\].valve_dynamics.*rk4"):
        Simulator(with_dynamics(single_axis, TYPICAL), PwmCascadeController(), integrator="rk4")
    for integrator in ("euler", "implicit", "implicitfast"):
        Simulator(with_dynamics(single_axis, TYPICAL), PwmCascadeController(), integrator=integrator).close()


def test_bad_values_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"ValveDynamics.closed_leakage = 1.0: must be in \[0, 1\)"):
        ValveDynamics(closed_leakage=1.0)
    with pytest.raises(ParameterError, match=r"ValveDynamics.opening_dead_time = -0.001"):
        ValveDynamics(opening_dead_time=-1e-3)
    with pytest.raises(ParameterError, match=r"ValveDynamics.law = 'parabolic'"):
        ValveDynamics(law="parabolic")


def test_the_stiffness_check_covers_a_leaking_closed_port(single_axis: PneumaticModel) -> None:
    """A part-open spool is never stiffer than fully open; a closed port's leak adds eps of its rate."""
    params = single_axis.parameters["extend"]
    volume = params.dead_volume
    tight = stiffness_limit(params, volume, "euler")
    moving = stiffness_limit(dataclasses.replace(params, valve_dynamics=TYPICAL), volume, "euler")
    assert moving == tight
    eps = 0.5
    leaky = stiffness_limit(dataclasses.replace(params, valve_dynamics=ValveDynamics(closed_leakage=eps)),
                            volume, "euler")
    other = stiffness_limit(dataclasses.replace(params, valve=dataclasses.replace(
        params.valve, **{f"{'fill' if tight.port == 'exhaust' else 'exhaust'}_area": 0.0})), volume, "euler")
    assert leaky.port == tight.port
    lone = {p: stiffness_limit(dataclasses.replace(params, valve=dataclasses.replace(
        params.valve, **{f"{q}_area": 0.0})), volume, "euler").rate
            for p, q in (("fill", "exhaust"), ("exhaust", "fill"))}
    assert other.rate == lone[tight.port]
    shut = "exhaust" if tight.port == "fill" else "fill"
    assert leaky.rate == pytest.approx(lone[tight.port] + eps * lone[shut], rel=1e-12)
    assert leaky.max_timestep < tight.max_timestep
    big = with_dynamics(single_axis, ValveDynamics(closed_leakage=0.9))
    limit = stiffness_limit(big.parameters["extend"], volume, "euler").max_timestep
    between = 0.5 * (limit + tight.max_timestep)  # passes the tight valve, not the leaking one
    check_timestep(single_axis, single_axis.model, between, "euler")
    with pytest.raises(ParameterError, match=r"too large .*closed_leakage = 0.9"):
        check_timestep(big, big.model, between, "euler")


def test_energy_model_with_valve_dynamics_balances_mass(tmp_path: Path) -> None:
    from test_bridge import energy_model_folder

    base = load_model(energy_model_folder(tmp_path))
    model = base.with_parameters(extend=dataclasses.replace(
        base.parameters["extend"], valve_dynamics=dataclasses.replace(TYPICAL, closed_leakage=0.01),
        leakage=Leakage(seal=1e-12)))
    assert model.model.actuator_user[0, activation.USER_VALVE_DYN_ACT] == 5 and model.pressure_addresses[0] == 8
    params = model.parameters["extend"]
    with Simulator(model, ConstantDuty(random_seed=4), timestep=2.5e-5) as sim:
        sim.reset({"extend": 0.05}, {"extend": 200e3})

        def mass() -> float:
            volume = params.dead_volume + params.controlled_displacement * sim.data.qpos[0]
            return float(sim.data.act[8] * volume / (params.gas_constant * sim.data.act[activation.TEMPERATURE]))

        m0 = mass()
        sim.run(0.4, record=False)
        change = mass() - m0
        assert abs(sim.data.act[activation.NET_MASS] - change) <= 1e-3 * abs(change)
        assert 0.0 <= sim.data.act[5] <= 1.0


def test_a_gym_environment_runs_with_valve_dynamics(tmp_path: Path) -> None:
    from pneumarm.adapters.gym_env import PneumaticArmEnv

    source = load_model("single_axis").folder
    folder = tmp_path / "single_axis"
    folder.mkdir()
    (folder / "single_axis.xml").write_text((source / "single_axis.xml").read_text())
    toml = (source / "pneumatics.toml").read_text()
    table = ("[actuators.extend.valve_dynamics]\nopening_dead_time = 5e-3\nclosing_dead_time = 5e-3\n"
             "opening_time = 3e-3\nclosing_time = 3e-3\n\n[actuators.extend.valve]")
    (folder / "pneumatics.toml").write_text(toml.replace("[actuators.extend.valve]", table, 1))
    CallbackDispatcher.acquire()
    try:
        env = PneumaticArmEnv(str(folder), episode_duration=0.2)
        try:
            for _ in range(2):
                env.reset(seed=1)
                spool_state = env._sim.data.act[BLOCK:BLOCK + 3].tolist()
                assert spool_state == [0.0, 0.0, 0.0]
                for _ in range(5):
                    env.step(np.ones(1, dtype=np.float32))
                assert env._sim.data.act[BLOCK] == 1.0  # fully open after 100 ms at full duty
        finally:
            env.close()
    finally:
        CallbackDispatcher.release()
