"""The paper's single-axis step protocols (docs/physics.md "Scenario protocols").

- ``end``: the load at rest on the retracted stop (x = 0), p1 = p4, p2 = ps2, integrator at
  zero; the step is commanded at t = 0.
- ``mid``: the load at rest at mid-stroke (x = 0.1 m), p1 at the holding pressure, integrator
  preset to the holding duty; held for 0.5 s, then the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pneumarm import _validate as v
from pneumarm.control.gains import operating_pressure
from pneumarm.control.metrics import StepMetrics, step_metrics
from pneumarm.control.protocol import Controller, Reference
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.native_loop import TimeReference
from pneumarm.simulation.recording import Recording
from pneumarm.simulation.simulator import Simulator

__all__ = ["MID_HOLD", "MID_POSITION", "StepResult", "run_step"]

MID_POSITION = 0.1
"""Mid-stroke position of the single-axis testbed in [m]."""
MID_HOLD = 0.5
"""Hold before the step in the mid protocol in [s]."""


@dataclass(frozen=True)
class StepResult:
    """A step response and its metrics."""

    start: str
    step: float
    step_time: float
    recording: Recording
    metrics: StepMetrics


def run_step(controller: Controller, start: str, step: float, *, duration: float = 2.5,
             model: PneumaticModel | None = None, joint: str = "extend", **simulator_options: Any
             ) -> StepResult:
    """Simulate one step of ``step`` [m] from the ``end`` or ``mid`` protocol.

    Args:
        controller: The controller under test.
        start: "end" or "mid".
        step: Step size in [m] (positive extends).
        duration: Simulated time after the step in [s].
        model: The single-axis model (default: a fresh ``single_axis``).
        joint: The stepped joint.
        **simulator_options: Passed to :class:`Simulator` (timestep, integrator, sensors, ...).
    """
    v.one_of("run_step", "start", start, ("end", "mid"))
    model = model or load_model("single_axis")
    params = model.parameters[joint]
    if start == "end":
        x0, p0, hold, preset = 0.0, params.atmospheric_pressure, 0.0, False
    else:
        x0, p0, hold, preset = MID_POSITION, operating_pressure(params), MID_HOLD, True
    target = x0 + step
    with Simulator(model, controller, **simulator_options) as sim:
        sim.reset({joint: x0}, {joint: p0}, hold_preset=preset)
        index = sim.joints.index(joint)
        step_time = sim.time + hold

        def reference(t: float, ref: Reference) -> None:
            ref.position[index] = target if t >= step_time - 1e-12 else x0

        # The reference reads only t: the compiled closed loop may sample it ahead (native_loop).
        recording = sim.run(hold + duration, TimeReference(reference))
    metrics = step_metrics(recording.times, recording.signal("position", joint), step_time, x0, target,
                           recording.signal("pressure", joint))
    return StepResult(start=start, step=step, step_time=step_time, recording=recording, metrics=metrics)
