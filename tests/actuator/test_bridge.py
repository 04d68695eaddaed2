"""The MuJoCo bridge: chamber invariants inside the simulation, integrators, dispatcher."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from conftest import blocked
from pneumarm_controllers import PwmCascadeController

from pneumarm.actuator.bridge import CallbackDispatcher, actuator_derivatives, pack_parameters
from pneumarm.actuator.parameters import Iso6358Valve
from pneumarm.control.protocol import Measurement, Plant, Reference
from pneumarm.experiment.scenarios import run_step
from pneumarm.model.loader import PneumaticModel, load_model, replace_parameter
from pneumarm.physics import pneumatics as phys
from pneumarm.physics.pwm import valve_is_open
from pneumarm.simulation.simulator import Simulator


class ConstantDuty:
    """Open-loop valve command: a fixed PWM duty (or a seeded random duty per period)."""

    name = "constant_duty"

    def __init__(self, duty: float = 0.5, random_seed: int | None = None) -> None:
        self.value = duty
        self.random_seed = random_seed

    def reset(self, plant: Plant, measurement: Measurement, reference: Reference, hold_preset: bool) -> None:
        self.rng = np.random.default_rng(self.random_seed) if self.random_seed is not None else None

    def compute(self, time: float, reference: Reference, measurement: Measurement, duty: np.ndarray) -> None:
        duty[:] = self.rng.uniform(0.0, 1.0, len(duty)) if self.rng is not None else self.value


def assert_identical_open_loop_runs(first: PneumaticModel, second: PneumaticModel, duration: float = 0.5) -> None:
    """Both models under the same seeded random duties end in the same state, bit for bit.

    For a feature at its neutral value: positions, velocities, chamber pressures and air use.
    """
    runs = []
    for model in (first, second):
        with Simulator(model, ConstantDuty(random_seed=11)) as sim:
            sim.reset()
            sim.run(duration, record=False)
            runs.append((sim.data.qpos.copy(), sim.data.qvel.copy(), sim.chamber_pressures(), sim.air_consumed()))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


def chamber_mass(model: PneumaticModel, data: mujoco.MjData) -> float:
    """m1 = p1 V1 / (R T1) of the single-axis chamber from the simulator state (eq 1-2)."""
    params = model.parameters["extend"]
    p1 = data.act[model.pressure_addresses[0]]
    p_ref, t_ref = model.model.actuator_dynprm[0, 8:10]
    t1 = t_ref * (p1 / p_ref) ** ((params.polytropic_exponent - 1) / params.polytropic_exponent)
    volume = params.dead_volume + params.controlled_displacement * data.qpos[0]
    return p1 * volume / (params.gas_constant * t1)


def mass_residual(timestep: float, integrator: str = "euler") -> float:
    """Relative chamber mass-balance residual over a 2 s closed-loop step response from the end."""
    model = load_model("single_axis")
    with Simulator(model, PwmCascadeController(), timestep=timestep, integrator=integrator) as sim:
        sim.reset({"extend": 0.0})
        m0 = chamber_mass(model, sim.data)
        sim.reference.position[0] = 0.05
        sim.run(2.0, record=False)
        change = chamber_mass(model, sim.data) - m0
        integrated = sim.data.act[0]  # integral of the net valve mass flow into chamber 1
    return abs(integrated - change) / abs(change)


def test_chamber_mass_balance_and_its_convergence() -> None:
    residuals = [mass_residual(dt) for dt in (1e-4, 5e-5, 2.5e-5)]
    assert residuals[0] <= 1e-2
    # First-order integration: the residual falls at least in proportion to the step.
    assert residuals[1] <= residuals[0] / 2 * 1.05
    assert residuals[2] <= residuals[1] / 2 * 1.05


@pytest.mark.parametrize("integrator", ["euler", "rk4", "implicitfast"])
def test_integrators_agree_and_balance_mass(integrator: str) -> None:
    assert mass_residual(1e-4, integrator) <= 1e-2
    result = run_step(PwmCascadeController(), "end", 0.025, duration=1.5, integrator=integrator)
    reference = run_step(PwmCascadeController(), "end", 0.025, duration=1.5, timestep=2.5e-5)
    x, x_ref = result.recording.signal("position", "extend"), reference.recording.signal("position", "extend")
    assert np.max(np.abs(x - x_ref)) < 1.0e-3  # 1 mm during the transient of a 25 mm step
    assert abs(result.metrics.e_ss_m) <= 0.3e-3


def test_pressure_stays_between_exhaust_and_supply(rng: np.random.Generator) -> None:
    model = load_model("single_axis")
    params = model.parameters["extend"]
    with Simulator(model, ConstantDuty(random_seed=7)) as sim:
        for p0 in rng.uniform(params.atmospheric_pressure, params.supply_pressure, 4):
            sim.reset({"extend": float(rng.uniform(0.0, 0.2))}, {"extend": float(p0)})
            rec = sim.run(0.5)
            p = rec.signal("pressure", "extend")
            assert p.min() >= params.atmospheric_pressure * (1 - 1e-6)
            assert p.max() <= params.supply_pressure * (1 + 1e-6)


def test_blocked_valve_with_a_moving_piston_keeps_its_polytrope(single_axis: PneumaticModel) -> None:
    """Plugged ports: the piston oscillates on the air spring while p1 V1^n stays constant."""
    params = single_axis.parameters["extend"]
    model = single_axis.with_parameters(extend=dataclasses.replace(blocked(params), coulomb_friction=2.0,
                                                                   stiction_friction=2.0))
    with Simulator(model, ConstantDuty(0.5), timestep=2.5e-5) as sim:
        # 230 kPa pushes well beyond the friction: the load accelerates out from mid-stroke.
        sim.reset({"extend": 0.1}, {"extend": 230e3})
        rec = sim.run(0.5)
        assert sim.data.act[0] == 0.0  # no mass crossed the plugged ports
    x, p = rec.signal("position", "extend"), rec.signal("pressure", "extend")
    assert np.ptp(x) > 5e-3 and np.ptp(p) > 20e3  # it really moved and compressed
    invariant = p * (params.dead_volume + params.controlled_displacement * x) ** params.polytropic_exponent
    assert np.ptp(invariant) / invariant[0] < 5e-4  # Euler drift: 6.1e-4 at 0.1 ms, 1.5e-4 at 25 us


def test_zero_flow_at_equal_pressure_in_the_actuator_kernel(single_axis: PneumaticModel) -> None:
    params = single_axis.parameters["extend"]
    dyn, gain, bias = pack_parameters(params, 1.0, params.atmospheric_pressure, params.supply_temperature)
    act_dot = np.full(3, np.nan)
    for duty, pressure in ((1.0, params.supply_pressure), (0.0, params.atmospheric_pressure)):
        act = np.array([0.0, 0.0, pressure])
        actuator_derivatives(dyn, gain, bias, act, 0.1, 0.0, duty, 0.0, act_dot)
        assert act_dot[0] == 0.0 and act_dot[2] == 0.0


def test_pwm_duty_average_equals_command_within_one_step(rng: np.random.Generator) -> None:
    dt, period = 1e-4, 0.02
    steps = round(period / dt)
    time = 0.0
    times = []
    for _ in range(10 * steps):  # times accumulated as MuJoCo does
        times.append(time)
        time += dt
    times = np.array(times)
    for duty in np.concatenate([[0.0, 1.0, 0.5, 0.005, 0.9999], rng.uniform(0, 1, 50)]):
        for k in range(10):
            window = times[k * steps:(k + 1) * steps]
            mean = np.mean([valve_is_open(t, duty, period) for t in window])
            assert abs(mean - duty) <= dt / period + 1e-12


def test_halving_the_step_converges() -> None:
    """Open-loop PWM fill and motion from the end: errors against a fine step fall like dt."""
    def trace(dt: float) -> np.ndarray:
        with Simulator(load_model("single_axis"), ConstantDuty(0.6), timestep=dt) as sim:
            sim.reset({"extend": 0.0})
            rec = sim.run(0.3)
        return np.column_stack([rec.signal("position", "extend"), rec.signal("pressure", "extend") / 1e8])

    fine = trace(1.25e-5)
    errors = [np.max(np.abs(trace(dt) - fine)) for dt in (1e-4, 5e-5, 2.5e-5)]
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] <= 0.7 * errors[0] and errors[2] <= 0.7 * errors[1]


def test_native_and_python_callbacks_agree() -> None:
    results = []
    for native in (True, False):
        with Simulator(load_model("single_axis"), PwmCascadeController(), native=native) as sim:
            sim.reset({"extend": 0.0})
            sim.reference.position[0] = 0.02
            rec = sim.run(0.05)
        results.append(np.column_stack([rec.signal("position"), rec.signal("pressure")]))
    np.testing.assert_allclose(results[0], results[1], rtol=1e-12, atol=1e-12)


def test_two_models_stepped_alternately_match_running_alone() -> None:
    def variant() -> PneumaticModel:
        return replace_parameter(load_model("single_axis"), "extend", supply_pressure=5.0e5, pwm_period=0.01)

    def start(model: PneumaticModel, x0: float) -> Simulator:
        sim = Simulator(model, PwmCascadeController())
        sim.reset({"extend": x0})
        sim.reference.position[0] = x0 + 0.03
        return sim

    def tick(sim: Simulator) -> tuple[float, float]:
        sim.step()
        return sim.joint_positions()[0], sim.chamber_pressures()[0]

    alone = []
    for model, x0 in ((load_model("single_axis"), 0.0), (variant(), 0.05)):
        with start(model, x0) as sim:
            alone.append(np.array([tick(sim) for _ in range(500)]))
    with start(load_model("single_axis"), 0.0) as a, start(variant(), 0.05) as b:
        together = np.array([(tick(a), tick(b)) for _ in range(500)])
    np.testing.assert_array_equal(together[:, 0], alone[0])
    np.testing.assert_array_equal(together[:, 1], alone[1])
    assert not np.allclose(alone[0], alone[1])


def test_dispatcher_is_installed_only_while_a_simulator_is_open(single_axis: PneumaticModel) -> None:
    assert mujoco.get_mjcb_act_dyn() is None
    sim = Simulator(single_axis, ConstantDuty())
    inner = Simulator(load_model("single_axis"), ConstantDuty())
    assert mujoco.get_mjcb_act_dyn() is not None
    inner.close()
    assert mujoco.get_mjcb_act_dyn() is not None  # still used by ``sim``
    sim.close()
    assert mujoco.get_mjcb_act_dyn() is None and CallbackDispatcher.users() == 0
    with pytest.raises(RuntimeError, match="not installed"):
        sim.step()


def test_foreign_callback_is_refused(single_axis: PneumaticModel) -> None:
    mujoco.set_mjcb_act_dyn(lambda m, d, i: 0.0)
    try:
        with pytest.raises(ValueError, match="another actuator callback"):
            Simulator(single_axis, ConstantDuty())
    finally:
        mujoco.set_mjcb_act_dyn(None)


def energy_model_folder(tmp_path) -> str:
    """The single-axis model with the first-law energy balance (actdim 4: T1 is a state)."""
    source = load_model("single_axis").folder
    folder = tmp_path / "single_axis"
    folder.mkdir()
    xml = (source / "single_axis.xml").read_text()
    xml = xml.replace('actdim="3"', 'actdim="4"').replace('act="0 0 101300"', 'act="0 0 293.15 101300"')
    (folder / "single_axis.xml").write_text(xml)
    toml = (source / "pneumatics.toml").read_text()
    toml = toml.replace('thermal_model = "polytropic"', 'thermal_model = "energy"\nwall_heat_conductance = 0.3')
    (folder / "pneumatics.toml").write_text(toml)
    return str(folder)


def test_energy_model_balances_mass_and_positions(tmp_path) -> None:
    model = load_model(energy_model_folder(tmp_path))
    params = model.parameters["extend"]
    assert params.thermal_model == "energy" and model.model.actuator_actnum[0] == 4
    with Simulator(model, PwmCascadeController()) as sim:
        sim.reset({"extend": 0.0})
        sim.reference.position[0] = 0.05
        act0 = sim.data.act.copy()

        def mass(act: np.ndarray, x: float) -> float:
            volume = params.dead_volume + params.controlled_displacement * x
            return act[3] * volume / (params.gas_constant * act[2])

        m0 = mass(act0, 0.0)
        sim.run(2.0, record=False)
        change = mass(sim.data.act, sim.data.qpos[0]) - m0
        assert abs(sim.data.act[0] - change) <= 1e-2 * abs(change)
        assert abs(sim.joint_positions()[0] - 0.05) <= 0.3e-3
        assert 250.0 < sim.data.act[2] < 450.0  # gas temperature [K] stays physical


def test_loader_refuses_an_activation_size_that_does_not_fit(single_axis: PneumaticModel) -> None:
    params = dataclasses.replace(single_axis.parameters["extend"], thermal_model="energy")
    with pytest.raises(ValueError, match="actdim = 3: must be 4"):
        single_axis.with_parameters(extend=params)


def test_iso6358_valve_model_runs_in_the_loop(single_axis: PneumaticModel) -> None:
    """A datasheet (C, b) valve equivalent in choked flow to the paper's orifices positions as well."""
    params = single_axis.parameters["extend"]
    orifice = params.valve
    k = phys.flow_constant(params.heat_capacity_ratio, params.gas_constant)
    rho0, t0 = phys.STANDARD_DENSITY, phys.STANDARD_TEMPERATURE

    def conductance(area: float, discharge: tuple[float, float], ratio: float) -> float:
        cd = discharge[0] - discharge[1] * ratio
        return cd * area * k / (rho0 * np.sqrt(t0))  # same choked mass flow as eq 4

    rc = phys.critical_pressure_ratio(params.heat_capacity_ratio)
    valve = Iso6358Valve(fill_conductance=conductance(orifice.fill_area, orifice.fill_discharge, 0.4),
                         fill_critical_ratio=rc,
                         exhaust_conductance=conductance(orifice.exhaust_area, orifice.exhaust_discharge, 0.4),
                         exhaust_critical_ratio=rc)
    model = single_axis.with_parameters(extend=dataclasses.replace(params, valve=valve))
    iso = run_step(PwmCascadeController(), "mid", 0.025, model=model).metrics
    paper = run_step(PwmCascadeController(), "mid", 0.025).metrics
    assert abs(iso.e_ss_m) <= 0.3e-3
    assert iso.rise_s == pytest.approx(paper.rise_s, rel=0.25)


def test_simulator_refuses_to_step_when_the_callbacks_were_removed(single_axis: PneumaticModel) -> None:
    with Simulator(single_axis, ConstantDuty()) as sim:
        mujoco.set_mjcb_act_dyn(None)  # e.g. another library clearing MuJoCo's callbacks
        try:
            with pytest.raises(RuntimeError, match="not installed"):
                sim.step()
            with pytest.raises(RuntimeError, match="not installed"):
                sim.run(0.01)
        finally:
            CallbackDispatcher.release()
            CallbackDispatcher.acquire()  # reinstall for the simulator's own close()
