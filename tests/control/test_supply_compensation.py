"""The cascade's supply-aware inner loop (``supply_compensation``) on a sagging shared supply."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pneumarm_controllers import PwmCascadeController

from pneumarm.actuator.supply import Supply
from pneumarm.control.protocol import MODE_FORCE, Reference
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.native_loop import TimeReference
from pneumarm.simulation.recording import Recording
from pneumarm.simulation.simulator import Simulator


def _on_reservoir(volume: float, set_pressure: float, flow_limit: float) -> PneumaticModel:
    base = load_model("single_axis")
    extend = dataclasses.replace(base.parameters["extend"], supply="tank")
    return base.with_changes(parameters={"extend": extend}, supplies={"tank": Supply(
        volume=volume, set_pressure=set_pressure, flow_limit=flow_limit)})


def _step(model: PneumaticModel, compensation: bool, compiled: bool) -> tuple[Recording, np.ndarray]:
    controller = PwmCascadeController(saturation_handling=True, supply_compensation=compensation)
    with Simulator(model, controller) as sim:
        sim.reset({"extend": 0.05}, hold_preset=True)

        def reference(t: float, ref: Reference) -> None:
            ref.position[0] = 0.15 if t >= 0.05 - 1e-12 else 0.05

        rec = sim.run(0.5, TimeReference(reference), compiled=compiled)
        return rec, sim.measurement.supply.copy()


def _same(a: Recording, b: Recording) -> bool:
    return all(np.array_equal(a.signal(s, "extend"), b.signal(s, "extend"), equal_nan=True)
               for s in ("position", "pressure", "duty", "supply"))


def test_at_full_supply_the_compensation_changes_nothing() -> None:
    # A reservoir far above ps1 never sags to it: the valve is fed ps1 and the law is the paper's.
    model = _on_reservoir(volume=10.0, set_pressure=6e5, flow_limit=1e-2)
    off, _ = _step(model, False, True)
    on, supply = _step(model, True, True)
    assert _same(off, on)
    assert supply[0] == model.parameters["extend"].supply_pressure


@pytest.mark.parametrize("compiled", [False, True])
def test_a_sagging_supply_is_measured_and_compensated(compiled: bool) -> None:
    ps1 = load_model("single_axis").parameters["extend"].supply_pressure
    model = _on_reservoir(volume=1e-5, set_pressure=ps1, flow_limit=5e-4)
    off, _ = _step(model, False, compiled)
    on, supply = _step(model, True, compiled)
    sagged = np.asarray(on.signal("supply", "extend"))
    assert sagged.min() < 0.9 * ps1 and supply[0] <= ps1
    duty_off, duty_on = np.asarray(off.signal("duty", "extend")), np.asarray(on.signal("duty", "extend"))
    assert not np.array_equal(duty_off, duty_on)
    # Up to the first sample whose duty differs both runs are the same state: there the law alone
    # differs, and only because the supply has sagged.
    first = int(np.argmax(duty_off != duty_on))
    assert np.array_equal(off.signal("pressure", "extend")[:first + 1], on.signal("pressure", "extend")[:first + 1])
    assert sagged[first] < ps1


@pytest.mark.parametrize(("supply", "expected"), [(372e3, "same"), (300e3, "stretched"), (230e3, "stretched"),
                                                  (230e3, "exhausting")])
def test_the_inner_loop_law(supply: float, expected: str) -> None:
    # Force mode: the pressure command is (gear F + F0) / D1 = 250 kPa, the chamber at 240 kPa
    # (exhausting: at 260 kPa).
    model = _on_reservoir(volume=1e-3, set_pressure=6e5, flow_limit=1e-2)
    params = model.parameters["extend"]
    duties = {}
    for compensation in (False, True):
        controller = PwmCascadeController(saturation_handling=True, supply_compensation=compensation)
        with Simulator(model, controller) as sim:
            sim.reset({"extend": 0.1})
            m = sim.measurement
            m.pressure[:] = 260e3 if expected == "exhausting" else 240e3
            m.supply[:] = supply
            ref = Reference.hold(np.array([0.1]))
            ref.mode[:] = MODE_FORCE
            ref.force[:] = params.piston_force(250e3)
            controller.integral[:] = 0.0
            duty = np.zeros(1)
            controller.compute(0.0, ref, m, duty)
            duties[compensation] = float(duty[0])
    band = model.cascades["extend"].pwm_band
    push = -10e3 if expected == "exhausting" else 10e3
    assert duties[False] == pytest.approx(0.5 + push / (2 * band))
    if expected in ("same", "exhausting"):  # the exhaust does not depend on the supply
        assert duties[True] == duties[False]
    else:  # the same push needs ps1 / p_s the open time
        assert duties[True] == pytest.approx(0.5 + push / (2 * band * supply / params.supply_pressure))


def test_the_compiled_loop_equals_the_python_loop_with_compensation() -> None:
    ps1 = load_model("single_axis").parameters["extend"].supply_pressure
    model = _on_reservoir(volume=1e-5, set_pressure=ps1, flow_limit=5e-4)
    python, supply_python = _step(model, True, False)
    native, supply_native = _step(model, True, True)
    assert _same(python, native)
    assert np.array_equal(supply_python, supply_native)
