"""The paper's claim as a study: one pressure (the paper's circuit) against two, over the single axis' stroke.

Lai, Menq & Singh (1990, conclusions and section 3.2.2) vary only chamber 1's pressure and hold
chamber 2 at the regulated ps2, arguing that with two varying pressures the operating pressure
would depend on position and the plant be more nonlinear. For each circuit and each target
across the stroke this runs a step from the retracted end (the home keyframe, q = 0) and reports
the operating pressures at rest (p1, p2 and their mean), the end error, the settling time (last
entry into the 0.5 mm band) and the air drawn. The paper's circuit runs the paper's cascade; the
others the two-pressure cascade (``pneumarm_controllers.two_pressure``).

    python scripts/one_vs_two_pressures.py            # the markdown table of the README
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from pneumarm_controllers import PwmCascadeController, TwoPressureCascadeController

from pneumarm.actuator.parameters import Circuit
from pneumarm.control.protocol import Reference
from pneumarm.model.loader import PneumaticModel, load_model
from pneumarm.simulation.simulator import Simulator

CIRCUITS = ("paper", "two_3way", "closed_center_53", "four_22", "proportional_53")
TARGETS = (0.02, 0.06, 0.10, 0.14, 0.18)
"""Step targets across the 0.2 m stroke [m]."""
DURATION = 2.0
"""Length of each run [s]."""
BAND = 5e-4
"""Settling band [m] (the paper's accuracy on this axis)."""


def model_for(circuit: str) -> PneumaticModel:
    base = load_model("single_axis")
    return base.with_parameters(extend=dataclasses.replace(base.parameters["extend"], circuit=Circuit(kind=circuit)))


def step_run(model: PneumaticModel, circuit: str, target: float) -> dict[str, Any]:
    """One step from q = 0 to ``target`` [m]: end error [m], settling [s], p1, p2 at rest [Pa], air [kg]."""
    controller = PwmCascadeController() if circuit == "paper" else TwoPressureCascadeController()
    with Simulator(model, controller) as sim:  # type: ignore[arg-type]
        reference = Reference.hold(np.array([target]))
        periods = round(DURATION / sim.control_period)
        x = np.empty(periods)
        for k in range(periods):
            sim.step(reference)
            x[k] = sim.joint_positions()[0]
        outside = np.flatnonzero(np.abs(x - target) > BAND)
        settle = (outside[-1] + 1) * sim.control_period if len(outside) else 0.0
        return {"circuit": circuit, "target": target, "error": float(x[-1] - target),
                "settle": settle if len(outside) == 0 or outside[-1] < periods - 1 else float("inf"),
                "p1": float(sim.chamber_pressures()[0]), "p2": float(sim.chamber2_pressures()[0]),
                "air": float(sim.air_consumed()[0])}


def study(circuits: tuple[str, ...] = CIRCUITS, targets: tuple[float, ...] = TARGETS) -> list[dict[str, Any]]:
    rows = []
    for circuit in circuits:
        model = model_for(circuit)
        rows.extend(step_run(model, circuit, target) for target in targets)
    return rows


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per circuit: spread of p1 and of the mean pressure at rest over the stroke, worst error, settling, air."""
    out = []
    for circuit in dict.fromkeys(r["circuit"] for r in rows):
        mine = [r for r in rows if r["circuit"] == circuit]
        p1 = np.array([r["p1"] for r in mine])
        mean = np.array([0.5 * (r["p1"] + r["p2"]) for r in mine])
        out.append({"circuit": circuit, "p1_min": p1.min(), "p1_max": p1.max(),
                    "mean_min": mean.min(), "mean_max": mean.max(),
                    "worst_error": max(abs(r["error"]) for r in mine),
                    "worst_settle": max(r["settle"] for r in mine),
                    "air": sum(r["air"] for r in mine) / len(mine)})
    return out


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| circuit | p1 at rest over the stroke [kPa] | mean (p1 + p2)/2 at rest [kPa] | worst end error [mm] "
             "| worst settling into 0.5 mm [s] | air per step [mg] |",
             "|---|---:|---:|---:|---:|---:|"]
    for s in summary(rows):
        lines.append(f"| `{s['circuit']}` | {s['p1_min'] / 1e3:.0f} - {s['p1_max'] / 1e3:.0f} "
                     f"| {s['mean_min'] / 1e3:.0f} - {s['mean_max'] / 1e3:.0f} | {s['worst_error'] * 1e3:.3f} "
                     f"| {s['worst_settle']:.2f} | {s['air'] * 1e6:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    result = study()
    for r in result:
        print(f"{r['circuit']:18s} x={r['target']:.2f} err={r['error'] * 1e3:+.3f} mm settle={r['settle']:.2f} s "
              f"p1={r['p1'] / 1e3:.0f} p2={r['p2'] / 1e3:.0f} kPa air={r['air'] * 1e6:.0f} mg")
    print(markdown(result))
