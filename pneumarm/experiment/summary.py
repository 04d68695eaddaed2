"""What ``summary.json`` holds of a run (format: ``docs/run-format.md``).

:func:`run_summary` gives how the run ended, its samples and times, the air and valve switches
per joint, the shared supplies' pressure minimum and air (:func:`supply_report`), the judged
moves and faults (:mod:`pneumarm.experiment.judging`) and MuJoCo's
warnings; :func:`grip_report` the commanded and achieved force of each grip step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pneumarm.experiment.judging import fault_report, move_report
from pneumarm.experiment.motion_model import model_reference
from pneumarm.experiment.result import RunResult
from pneumarm.model.loader import PneumaticModel
from pneumarm.motion.trajectory import Trajectory
from pneumarm.simulation.recording import UNITS, Recording
from pneumarm.simulation.runfolder import RUN_FORMAT, RUN_VERSION, TIMESERIES
from pneumarm.simulation.valve_life import SWITCH_WINDOW, life_hours

__all__ = ["chamber2_report", "grip_report", "run_summary", "shortest_life", "supply_report", "valve_report"]


def run_summary(result: RunResult, wall: float) -> dict[str, Any]:
    """The summary of ``result`` whose simulation loop took ``wall`` [s] of wall time.

    :func:`pneumarm.experiment.run.run_motion` adds ``time_scaled``, ``grips``, ``contacts`` and
    ``check``; :func:`pneumarm.experiment.run.write_summary` the ``files``.
    """
    rec, model = result.recording, result.model
    simulated = rec.end_time - rec.start_time
    first = rec.signal_at("air_mass", 0) if rec.size else np.zeros(len(model.joints))
    last = rec.signal_at("air_mass", -1) if rec.size else first
    air = {j: float(last[i] - first[i]) for i, j in enumerate(model.joints)}
    chamber2 = chamber2_report(rec)
    return {
        "format": RUN_FORMAT, "version": RUN_VERSION,
        "model": model_reference(model.folder),
        "motion": Path(result.motion.source).stem if result.motion.source else "",
        "description": result.motion.description,
        "joints": list(model.joints), "units": UNITS,
        "status": rec.status, "failure": rec.failure,
        "interrupted": rec.status == "interrupted",  # kept for readers of version 1
        "timeseries": TIMESERIES, "samples": rec.size, "record_period_s": rec.record_period,
        "simulated_time_s": simulated, "wall_time_s": wall,  # the simulation loop, not start-up
        "real_time_factor": simulated / wall if wall > 0 else None,
        "air_consumed_kg": air, "air_consumed_total_kg": sum(air.values()),
        "valve_switches": {j: int(n) for j, n in zip(model.joints, rec.switches)},
        "valves": valve_report(rec, model),
        "supplies": supply_report(rec, model, result.supply_air, air),
        **({"chamber2": chamber2} if chamber2 else {}),  # a paper-circuit summary is unchanged
        # Windowed: a streamed recording is read a move's window at a time, not held whole.
        "moves": move_report(rec.windowed(), result.trajectory, model, result.motion),  # type: ignore[arg-type]
        "faults": fault_report(rec, result.faults, model),
        "mujoco_warnings": list(result.warnings),
    }


def chamber2_report(rec: Recording) -> dict[str, dict[str, Any]]:
    """Chamber 2's pressure of each joint whose circuit gives it a state: ``{joint: {...}}`` (empty: none).

    Per joint its ``circuit`` and, over the samples, ``min_pressure_Pa``, ``mean_pressure_Pa``
    and ``max_pressure_Pa`` (null without samples). Read a block at a time (memory stays flat).
    """
    report: dict[str, dict[str, Any]] = {}
    for joint, circuit in rec.circuits.items():
        name = f"{joint}.pressure2"
        low, high, total = np.inf, -np.inf, 0.0
        for _, block in rec.blocks([name]):
            values = block[name]
            if len(values):
                low, high = min(low, float(values.min())), max(high, float(values.max()))
                total += float(values.sum())
        samples = rec.size > 0
        report[joint] = {"circuit": circuit, "min_pressure_Pa": low if samples else None,
                         "mean_pressure_Pa": total / rec.size if samples else None,
                         "max_pressure_Pa": high if samples else None}
    return report


def supply_report(rec: Recording, model: PneumaticModel, supply_air: dict[str, dict[str, float]],
                  air: dict[str, float]) -> dict[str, dict[str, Any]]:
    """Each shared supply with members: ``{name: {...}}`` (empty for a model on fixed supplies).

    Per supply: ``members``, its ``volume_m3``, ``set_pressure_Pa`` and ``flow_limit_kg_s``, the
    reservoir pressure's ``min_pressure_Pa`` over the recorded samples and its time
    ``min_pressure_t_s``, ``sag_Pa`` = set point - minimum, the air ``delivered_kg`` by its
    regulator and ``drawn_kg`` by its members (``supply_air``), and ``members_air_kg``, the sum
    of the members' air meters (``air``, both chambers' of a two-pressure joint; less than drawn
    by what the paper circuit's chamber-2 accumulators relieved to atmosphere, equal for joints
    whose chamber 2 has a pressure of its own: they have no accumulator).
    """
    out: dict[str, dict[str, Any]] = {}
    for name in model.reservoirs:
        members = list(model.supply_members(name))
        supply = model.supplies[name]
        entry: dict[str, Any] = {"members": members, "volume_m3": supply.volume,
                                 "set_pressure_Pa": supply.set_pressure, "flow_limit_kg_s": supply.flow_limit}
        pressure = np.asarray(rec.signal("supply", members[0])) if rec.size else np.zeros(0)
        if len(pressure):
            k = int(np.argmin(pressure))
            entry.update(min_pressure_Pa=float(pressure[k]), min_pressure_t_s=float(rec.time_index()[k]),
                         sag_Pa=supply.set_pressure - float(pressure[k]))
        else:
            entry.update(min_pressure_Pa=None, min_pressure_t_s=None, sag_Pa=None)
        entry.update({**supply_air.get(name, {"delivered_kg": None, "drawn_kg": None}),
                      "members_air_kg": sum(air[j] for j in members)})
        out[name] = entry
    return out


def valve_report(rec: Recording, model: PneumaticModel) -> dict[str, dict[str, dict[str, Any]]]:
    """Wear of each valve: ``{joint: {valve name: {...}}}`` (today one valve per joint, ``"valve"``).

    Per valve: ``switches``, ``mean_switch_rate_per_s`` and ``peak_switch_rate_per_s`` (the most
    switches in any :data:`~pneumarm.simulation.valve_life.SWITCH_WINDOW` [s] window) [1/s],
    ``rated_cycles`` and ``life_h``, the operating hours until the rated life at the mean rate
    (one cycle = two switches; None for a valve that never switched).
    """
    duration = rec.end_time - rec.start_time
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for i, joint in enumerate(rec.joints):
        rated = float(model.parameters[joint].valve.rated_cycles) if joint in model.parameters else None
        named = {key.split(".", 1)[1]: value for key, value in rec.valve_switches.items()
                 if key.split(".", 1)[0] == joint}
        if named:  # a circuit with several valves (or a servo spool) on this joint
            params = model.parameters[joint]
            out[joint] = {}
            for name, (switches, peak) in named.items():
                valve = params.chamber2_valve if name.startswith("chamber2") else params.valve
                rated = float(valve.rated_cycles)
                life = life_hours(switches, duration, rated)
                out[joint][name] = {
                    "switches": switches, "mean_switch_rate_per_s": switches / duration if duration > 0 else 0.0,
                    "peak_switch_rate_per_s": peak, "peak_window_s": SWITCH_WINDOW,
                    "rated_cycles": rated, "life_h": life if np.isfinite(life) else None}
            continue
        switches = int(rec.switches[i])
        life = life_hours(switches, duration, rated) if rated is not None else float("inf")
        out[joint] = {"valve": {
            "switches": switches, "mean_switch_rate_per_s": switches / duration if duration > 0 else 0.0,
            "peak_switch_rate_per_s": float(rec.peak_switch_rate[i]), "peak_window_s": SWITCH_WINDOW,
            "rated_cycles": rated, "life_h": life if np.isfinite(life) else None}}
    return out


def shortest_life(valves: dict[str, dict[str, dict[str, Any]]]) -> tuple[str, float] | None:
    """``("<joint>.<valve>", hours)`` of the valve of ``valves`` (:func:`valve_report`) that wears out first."""
    lives = [(f"{joint}.{name}", float(report["life_h"])) for joint, named in valves.items()
             for name, report in named.items() if report.get("life_h") is not None]
    return min(lives, key=lambda item: item[1]) if lives else None


def grip_report(rec: Recording, trajectory: Trajectory, model: PneumaticModel) -> list[dict[str, Any]]:
    """Per grip step: commanded and achieved grip force [N] and finger opening [m].

    The achieved force is eq 5 from the gripper's chamber pressure at the end of the step.
    """
    if model.gripper is None or not rec.size:
        return []
    joint = model.gripper
    prm = model.parameters[joint]
    t = rec.time_index()
    out = []
    for seg in trajectory.segments:
        if seg.kind != "grip":
            continue
        k = min(t.searchsorted(seg.t_end - 1e-12), rec.size - 1)
        # One sample read, not whole columns (the recording may be a long streamed run).
        column = rec.joints.index(joint)
        pressure = float(rec.signal_at("pressure", k)[column])
        force = prm.piston_force(pressure)
        out.append({"step": seg.number, "label": seg.label, "commanded_N": seg.grip_force,
                    "achieved_N": force, "opening_m": float(rec.signal_at("position", k)[column])})
    return out


