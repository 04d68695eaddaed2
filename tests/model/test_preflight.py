"""Pre-flight checks of parameter relations and strict ``--set`` parsing: refused before any step."""

from __future__ import annotations

import dataclasses
import logging
import math
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pneumarm_controllers import PwmCascadeController

from pneumarm.cli import main
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.experiment import run as run_module
from pneumarm.model.loader import PneumaticModel, available_models, load_model, replace_parameter
from pneumarm.model.preflight import raised_time_constants, stiffness_limit, stroke_volume_range
from pneumarm.motion.script import Motion, hold
from pneumarm.simulation.simulator import INTEGRATORS, Simulator

# The bad inputs of this part of the "honest runs" list, each with the message it must give.
BAD_SETS = [
    (["--set", "extend.dead_volume=1e-8"],
     r"timestep = 0.0001 s: too large for the chamber of joint 'extend' .* dead_volume = 1e-08 m\^3 .* "
     r"largest stable timestep is 4.5\de-06 s"),
    (["--set", "extend.dead_volume=1e-12", "--set", "integrator=rk4"],
     r"timestep = 0.0001 s: too large .* integrator 'rk4'.* largest stable timestep is 9.\d+e-10 s"),
    (["--set", "extend.reference_position=0.5"],
     r"reference_position = 0.5 m: chamber 1 volume .* reaches -0.000376 m\^3 on the joint range \[0, 0.2\] m"),
    (["--set", "extend.supply_pressure=1e9"],
     r"supply_pressure = 1000000000.0 Pa: must be in \(atmospheric_pressure, atmospheric_pressure \+ 1.6e\+06\] = "
     r"\(101300, 1.7013e\+06\] Pa"),
    (["--set", "sensors.seed=abc"], r"--set sensors.seed='abc': must be an integer"),
    (["--set", "sensors.seed=1.7"], r"--set sensors.seed='1.7': must be an integer"),
    (["--set", "controller.friction_feedforward=no"],
     r"--set controller.friction_feedforward='no': must be true or false"),
    (["--controller", "on_off", "--set", "controller.friction_feedforward=false"],
     r"'friction_feedforward' is not an option of controller 'on_off'; its options: dead_band, velocity_lead"),
    (["--set", "controller.velocity_lead=0.1"],
     r"'velocity_lead' is not an option of controller 'pwm_cascade'; its options: bias_feedforward, "
     r"dead_time_compensation, friction_feedforward, inertia_feedforward, model_feedforward"),
    (["--set", "timestep=fast"], r"--set timestep='fast': must be a number"),
    (["--controller", "on_off", "--set", "controller.dead_band=wide"],
     r"controller.dead_band='wide': must be a number"),
]


@pytest.mark.parametrize(("arguments", "message"), BAD_SETS, ids=[" ".join(a[-1:]) for a, _ in BAD_SETS])
def test_cli_refuses_bad_input_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           arguments: list[str], message: str) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path / "out"), *arguments]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pneumarm: error: ") and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert re.search(message, err), err


def test_cli_accepts_strict_values(tmp_path: Path) -> None:
    assert main(["run", "step_25mm", "--out", str(tmp_path), "--set", "sensors.seed=3",
                 "--set", "controller.friction_feedforward=false", "--set", "settle_time=0"]) == 0


@pytest.mark.parametrize(("change", "message"), [
    ({"dead_volume": 1e-8}, r"largest stable timestep is 4.5\de-06 s \(rk4: 9.\d+e-06 s\)"),
    ({"dead_volume": 2e-7}, r"largest stable timestep is 9.1\de-05 s, or integrator = 'rk4' \(stable up to"),
])
def test_api_refuses_a_stiff_chamber(single_axis: PneumaticModel, change: dict[str, float], message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        Simulator(replace_parameter(single_axis, "extend", **change), PwmCascadeController())


def test_api_refuses_a_negative_stroke_volume(single_axis: PneumaticModel) -> None:
    with pytest.raises(ParameterError, match=r"reference_position < 0.02525.*or a dead_volume > 0.000396 m\^3"):
        replace_parameter(single_axis, "extend", reference_position=0.5)


def test_api_refuses_an_implausible_supply(single_axis: PneumaticModel) -> None:
    with pytest.raises(ParameterError, match=r"supply_pressure = 2000000.0 Pa: must be in .* 1.7013e\+06\] Pa"):
        dataclasses.replace(single_axis.parameters["extend"], supply_pressure=2.0e6)


def test_api_refuses_a_regulated_pressure_above_the_supply(single_axis: PneumaticModel) -> None:
    with pytest.raises(ParameterError, match=r"regulated_pressure = 209000.0 Pa: must be in \[atmospheric_pressure, "
                                             r"supply_pressure\] = \[101300, 200000\] Pa"):
        dataclasses.replace(single_axis.parameters["extend"], supply_pressure=2.0e5)


@pytest.mark.parametrize("name", available_models())
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_shipped_models_pass_with_margin(name: str, integrator: str) -> None:
    """The shipped time steps are at least 30x below the stiffness limit (measured: 45x and more)."""
    model = load_model(name)
    for j, joint in enumerate(model.joints):
        v_min, v_max = stroke_volume_range(model.model, int(model.joint_ids[j]), model.parameters[joint],
                                           float(model.gears[j]))
        assert v_min >= 0.5 * model.parameters[joint].dead_volume
        limit = stiffness_limit(model.parameters[joint], v_min, integrator)
        assert limit.max_timestep > 30 * model.model.opt.timestep, joint


def test_the_largest_stable_timestep_runs_healthy(single_axis: PneumaticModel) -> None:
    """Refused at 1e-4 s, the stiff chamber runs clean at the step the message offers."""
    stiff = replace_parameter(single_axis, "extend", dead_volume=1e-8)
    params = stiff.parameters["extend"]
    limit = stiffness_limit(params, params.dead_volume, "euler").max_timestep
    timestep = 1e-3 / math.ceil(1e-3 / limit)  # the next step below the limit that divides 1 ms
    with Simulator(stiff, PwmCascadeController(), timestep=timestep) as sim:
        sim.reset(positions={"extend": 0.0}, reference={"extend": 0.02})
        rec = sim.run(0.2)
    assert rec.size == 200


@st.composite
def _actuator_variant(draw: st.DrawFn) -> dict[str, object]:
    log = lambda low, high: 10.0 ** draw(st.floats(math.log10(low), math.log10(high)))  # noqa: E731
    bore = draw(st.floats(0.010, 0.063))  # cylinder bores of small industrial actuators [m]
    return {
        "controlled_displacement": math.pi / 4 * bore**2,
        # Chamber 2 is the rod side: the bore minus a rod of 30 to 50 % of it.
        "regulated_displacement": math.pi / 4 * bore**2 * (1.0 - draw(st.floats(0.3, 0.5)) ** 2),
        "dead_volume": log(1e-9, 1e-4),
        "reference_position": draw(st.floats(-0.01, 0.03)),
        "supply_pressure": 101.3e3 + (span := draw(st.floats(0.5e5, 8.0e5))),
        "regulated_pressure": 101.3e3 + draw(st.floats(0.2, 0.8)) * span,
        # Valve orifices of 1/2000 to 1/50 of the piston area (the shipped joints: 1/500 to 1/180).
        "fill_area": math.pi / 4 * bore**2 * log(5e-4, 2e-2),
        "exhaust_area": math.pi / 4 * bore**2 * log(5e-4, 2e-2),
        "timestep": draw(st.sampled_from([5e-5, 1e-4, 2e-4])),
        "integrator": draw(st.sampled_from(sorted(INTEGRATORS))),
        "seed": draw(st.integers(0, 2**31)),
    }


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(variant=_actuator_variant())
def test_random_parameters_are_refused_or_run_physically(variant: dict[str, object]) -> None:
    """Random in-range parameters under random valve commands: refused before the run, or a run
    whose state stays finite and whose pressure stays in [p_atm, p_supply] (health tolerance)."""
    base = load_model("single_axis")
    params = base.parameters["extend"]
    try:
        valve = dataclasses.replace(params.valve, fill_area=variant["fill_area"], exhaust_area=variant["exhaust_area"])
        changed = dataclasses.replace(params, valve=valve, **{k: variant[k] for k in (
            "controlled_displacement", "regulated_displacement", "dead_volume", "reference_position",
            "supply_pressure", "regulated_pressure")})
        model = base.with_parameters(extend=changed)
        duties = np.random.default_rng(int(variant["seed"])).uniform(0.0, 1.0, 100)  # type: ignore[call-overload]
        controller = _Scripted(duties)
        sim = Simulator(model, controller, timestep=float(variant["timestep"]),  # type: ignore[arg-type]
                        integrator=str(variant["integrator"]))
    except ParameterError:
        return  # refused before any step
    with sim:
        sim.reset(positions={"extend": 0.1})
        limits = sim.health_limits
        try:
            rec = sim.run(0.1)
        except SimulationError as error:
            if "chamber pressure" not in str(error):
                raise
            # A pressure beyond the tolerance must be the physics, not the integration: the same
            # excursion at a tenth of the step (a piston compressing a chamber its valve cannot vent).
            _assert_physical_excursion(model, duties, variant, sim.health_limits)
            return
    assert rec.size == 100
    assert np.all(np.isfinite(rec.data[: rec.size])) and np.all(np.isfinite(sim.data.act))
    pressure = rec.signal("pressure", "extend")
    assert pressure.min() >= limits.pressure_low[0] and pressure.max() <= limits.pressure_high[0]


def _excursion(model: PneumaticModel, duties: np.ndarray, timestep: float, integrator: str) -> float:
    """Largest pressure excursion beyond [p_atm, p_supply] in a run as a fraction of the span."""
    with Simulator(model, _Scripted(duties), timestep=timestep, integrator=integrator) as sim:
        # Every other check stays on; the pressure is measured here instead.
        sim.health_limits = dataclasses.replace(sim.health_limits, pressure_low=np.array([-np.inf]),
                                                pressure_high=np.array([np.inf]))
        sim.reset(positions={"extend": 0.1})
        pressure = sim.run(0.1).signal("pressure", "extend")
        low, high = sim.health_limits.atmospheric[0], sim.health_limits.supply[0]
    return float(max(low - pressure.min(), pressure.max() - high, 0.0) / (high - low))


def _assert_physical_excursion(model: PneumaticModel, duties: np.ndarray, variant: dict[str, object],
                               limits: object) -> None:
    timestep, integrator = float(variant["timestep"]), str(variant["integrator"])  # type: ignore[arg-type]
    coarse = _excursion(model, duties, timestep, integrator)
    fine = _excursion(model, duties, timestep / 10.0, integrator)
    message = f"excursion {coarse:.3f} of the span at {timestep:g} s against {fine:.3f} at a tenth"
    assert fine > 0.08, message + ": numerical"
    assert abs(coarse - fine) < 0.01 + 0.1 * fine, message


class _Scripted:
    """Replays a fixed sequence of duties, one per control period."""

    name = "scripted"

    def __init__(self, duties: np.ndarray) -> None:
        self.duties = duties
        self.k = 0

    def reset(self, *args: object) -> None:
        self.k = 0

    def compute(self, time: float, reference: object, measurement: object, duty: np.ndarray) -> None:
        duty[:] = self.duties[min(self.k, len(self.duties) - 1)]
        self.k += 1



@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_chatter_factor_of_the_square_root_singularity(integrator: str) -> None:
    """de/dt = -c sign(e) sqrt|e| ends in a two-step chatter of amplitude kappa (h c)^2."""
    from pneumarm.model.preflight import CHATTER_FACTOR

    def rate(e: float) -> float:
        return -math.copysign(math.sqrt(abs(e)), e)  # c = 1

    for h in (0.3, 1.0, 3.0):
        e = 5.0 * h * h
        for _ in range(2000):
            if integrator == "euler":
                e += h * rate(e)
            else:
                k1 = rate(e)
                k2 = rate(e + h / 2 * k1)
                k3 = rate(e + h / 2 * k2)
                e += h / 6 * (k1 + 2 * k2 + 2 * k3 + rate(e + h * k3))
        assert abs(e) == pytest.approx(CHATTER_FACTOR[integrator] * h * h, rel=2e-3)


def test_iso6358_valve_is_checked_by_its_conductance(single_axis: PneumaticModel) -> None:
    from pneumarm.actuator.parameters import Iso6358Valve

    # About the orifice valve's flow: C rho0 sqrt(T0) close to Cd A K.
    valve = Iso6358Valve(fill_conductance=5e-9, fill_critical_ratio=0.4, exhaust_conductance=5e-9,
                         exhaust_critical_ratio=0.4)
    params = dataclasses.replace(single_axis.parameters["extend"], valve=valve)
    shipped = stiffness_limit(params, params.dead_volume, "euler")
    assert shipped.max_timestep > 30 * single_axis.model.opt.timestep
    with pytest.raises(ParameterError, match=r"valve (fill|exhaust)_conductance = 5e-09 m\^3/\(s Pa\)"):
        Simulator(single_axis.with_parameters(extend=dataclasses.replace(params, dead_volume=1e-8)),
                  PwmCascadeController())


def test_no_constraint_is_softened_at_the_shipped_steps() -> None:
    for name in available_models():
        assert raised_time_constants(load_model(name).model) == [], name


def test_a_larger_step_names_the_constraints_mujoco_softens() -> None:
    arm = load_model("mm2_arm").model
    arm.opt.timestep = 1e-3  # 2 dt = 2 ms: above the friction (0.5 ms) and the finger mirror (1 ms)
    notes = raised_time_constants(arm)
    assert len(notes) == 2
    friction, equality = notes
    assert "friction loss" in friction and "(from 0.5 ms) to 2 dt = 2 ms" in friction
    assert all(joint in friction for joint in ("base_yaw", "lift", "extend", "wrist_roll", "gripper"))
    assert "equality" in equality and "gripper_mirror" in equality and "(from 1 ms)" in equality
    arm.opt.timestep = 5e-4  # 1 ms: only the friction loss (0.5 ms) is raised; 1 ms is kept
    notes = raised_time_constants(arm)
    assert len(notes) == 1 and "friction loss" in notes[0]
    arm.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE  # MuJoCo then keeps them as stated
    assert raised_time_constants(arm) == []


def test_the_simulator_reports_the_softened_constraints() -> None:
    with Simulator(load_model("mm2_arm"), PwmCascadeController(), timestep=1e-3) as sim:
        assert len(sim.warnings) == 2 and "friction loss" in sim.warnings[0]


def test_a_process_logs_each_softened_constraint_once(caplog: pytest.LogCaptureFixture,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A study's cases share their model: the warning line comes once per process, every summary keeps it."""
    monkeypatch.setattr(run_module, "_WARNED", set())  # as a fresh process
    motion = Motion(model="mm2_arm", steps=(hold(0.05),))
    results = []
    with caplog.at_level(logging.DEBUG, logger="pneumarm.experiment.run"):
        for _ in range(2):
            results.append(run_module.run_motion(motion, None, settings=run_module.RunSettings(timestep=1e-3),
                                                 progress=None))
    notes = [r for r in caplog.records if "MuJoCo raises the solref" in r.getMessage()]
    assert [r.levelno for r in notes] == [logging.WARNING] * 2 + [logging.DEBUG] * 2  # two constraints
    assert all(len(result.warnings) == 2 for result in results)
