"""Running one study case, in whatever process runs it, and turning the result into table rows.

Each process keeps the models it has loaded (:func:`base_model`) and gives every case a fresh
copy (``mj_copyModel``), so a case never sees what an earlier one changed (time step,
reference state, masses). A case's actuator parameters and body masses are set on that copy
(its actuator rows re-packed, ``mj_setConst`` after masses): no compile, unless a change alters
the compiled layout (leakage switched on or off, another thermal model,
:func:`pneumarm.model.loader.compiled_layout`), which is compiled afresh. Every other key (run
settings, sensors, controller settings and options) never touches the model.

A worker stays warm between cases: for the last few models it ran (equal parameters and
masses), it keeps the loaded motion and its capability check (:func:`run_case` hands them to
``run_motion(reuse=...)``), so the next case on such a model neither reads the motion file nor
checks it again. Results are the same bit for bit as a fresh process's (tested).

Rows: one per move and joint for a motion, one per case for a step protocol; a failed case is
one row with its status and message. Columns are described in ``docs/study-format.md``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pneumarm.errors import ControllerError, ParameterError, PneumarmError, SimulationError
from pneumarm.study.spec import Case
from pneumarm.study.target import STEP_DURATION, STEP_JOINT, Target

__all__ = ["WARM_MODELS", "Prepared", "base_model", "prepare", "run_case", "validate", "validate_target", "warm_state",
           "warm_up"]

_MODELS: dict[str, Any] = {}
_SCALAR = (bool, int, float, str, type(None))
_WARM: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
"""(model fingerprint, what ``run_motion`` keeps for that model), the most recent last."""
WARM_MODELS = 8
"""Models whose motions and capability checks a worker keeps (a grid's cases come interleaved)."""


def base_model(name: str) -> Any:
    """The model ``name`` as loaded once in this process (never handed to a simulator)."""
    from pneumarm.model.loader import load_model

    if name not in _MODELS:
        _MODELS[name] = load_model(name)
    return _MODELS[name]


def _fresh(name: str) -> Any:
    base = base_model(name)
    return dataclasses.replace(base, model=copy.copy(base.model))


@dataclass
class Prepared:
    """A case ready to simulate: its own model copy, controller and run settings."""

    model: Any
    controller: Any
    settings: Any


def prepare(case: Case) -> Prepared:
    """Apply the case's assignments to a fresh model copy and build its controller.

    Raises:
        ParameterError: for an unknown key, a bad value or controller option.
    """
    from pneumarm.control.registry import make_configured_controller
    from pneumarm.experiment.assignments import parse_assignments
    from pneumarm.experiment.run import RunSettings

    model, run, cascades, options = parse_assignments(list(case.assignments), _fresh(case.target.model),
                                                      case.controller, recompile=False)
    options.update(dict(case.controller_options))
    if case.controller == "pwm_cascade":  # the model's shipped cascade options, as `pneumarm run` uses
        from pneumarm.experiment.run import cascade_options

        options = {**cascade_options(model), **options}
    controller = make_configured_controller(case.controller, options, cascades, model.cascades)
    return Prepared(model=model, controller=controller, settings=RunSettings(**run))


def _fingerprint(model: Any) -> tuple[Any, ...]:
    """Everything of a case's model that parse_assignments can change: its parameters and body masses."""
    m = model.model
    return (model.name, str(model.folder), tuple(model.parameters.items()), m.body_mass.tobytes(),
            m.body_inertia.tobytes())


def warm_state(model: Any) -> dict[str, Any]:
    """What this process keeps for runs on ``model`` (a dict for ``run_motion(reuse=...)``)."""
    key = _fingerprint(model)
    for index, (known, kept) in enumerate(_WARM):
        if known == key:
            _WARM.append(_WARM.pop(index))
            return kept
    _WARM.append((key, {}))
    del _WARM[:-WARM_MODELS]
    return _WARM[-1][1]


def _describe(case: Case) -> str:
    swept = ", ".join(f"{k}={v!r}" for k, v in case.parameters)
    return f"case {case.number} ({case.target.label}, {case.controller}{', ' + swept if swept else ''})"


def validate(case: Case) -> None:
    """Check everything about ``case`` that can be checked without simulating it.

    Builds the model, controller and simulator (which checks periods against the time step and
    resets the controller on the plant); the motion itself is checked by :func:`validate_target`.

    Raises:
        ParameterError: naming the case and what is wrong.
    """
    from pneumarm.simulation.simulator import Simulator

    try:
        p = prepare(case)
        s = p.settings
        if case.target.kind == "step":
            if STEP_JOINT not in p.model.joints:
                raise ParameterError(f"target {case.target.label!r}: a step protocol steps the pneumatic joint "
                                     f"{STEP_JOINT!r}; model {case.target.model!r} has none (its pneumatic "
                                     f"joints: {list(p.model.joints)})")
            low, high = p.model.joint_limits(STEP_JOINT)
            x0 = 0.0 if case.target.start == "end" else 0.1
            if not low <= x0 + case.target.size <= high:
                raise ParameterError(f"target {case.target.label!r}: the step ends at {x0 + case.target.size:g} m, "
                                     f"outside the joint range [{low:g}, {high:g}] m")
        with Simulator(p.model, p.controller, control_period=s.control_period, timestep=s.timestep,
                       integrator=s.integrator, sensors=s.sensors, native=s.native):
            pass
    except ParameterError as error:
        raise ParameterError(f"{_describe(case)}: {error}") from None
    except (TypeError, ValueError) as error:  # a value of the wrong type reaching a constructor
        raise ParameterError(f"{_describe(case)}: {error}") from None


def validate_target(target: Target) -> None:
    """Check a motion against its model's joints (once per target: no swept key changes them).

    A target on a model chosen for it (``target.retargeted``) needs only that model's joints,
    limits and gripper; any other must run on the model it is written for.

    Raises:
        MotionError: naming the file, step and field.
    """
    if target.kind != "motion":
        return
    from pneumarm.motion.script import check_motion, load_motion

    model = base_model(target.model)
    if target.motion is not None:
        check_motion(target.motion, model.joint_specs(), model.gripper,
                     model_name=None if target.retargeted else model.name)
        return
    from pneumarm.experiment.motion_model import check_motion_model

    if not target.retargeted:
        check_motion_model(Path(target.path), model)
    load_motion(Path(target.path), model.joint_specs(), model.gripper)


def warm_up(model: str) -> None:
    """Load ``model`` and the loop's compiled kernels in this process (before timed cases)."""
    from pneumarm.control.registry import make_controller
    from pneumarm.simulation.simulator import Simulator

    with Simulator(_fresh(model), make_controller("pwm_cascade")) as sim:
        sim.run(sim.control_period * 2)


def _placement_error(model: Any, qpos: Any) -> float:
    """Distance [m] from the free body ``object`` to the site ``place_target`` at ``qpos`` (NaN if absent)."""
    import mujoco
    import numpy as np

    m = model.model
    if (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object") < 0
            or mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "place_target") < 0):
        return math.nan
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    return float(np.linalg.norm(d.body("object").xpos - d.site("place_target").xpos))


def _cycle_time(moves: list[dict[str, Any]]) -> float:
    """When the last move's joints have all settled [s from the motion start] (NaN if one never does)."""
    end = 0.0
    for move in moves:
        for r in move["joints"].values():
            settle = r.get("settle_after_move_s", r.get("settle_s"))
            if settle is None:
                return math.nan
            end = max(end, move["t_end_s"] + max(float(settle), 0.0))
    return end if moves else math.nan


def _motion_rows(common: dict[str, Any], result: Any) -> list[dict[str, Any]]:
    s = result.summary
    rec = result.recording
    common = {**common, "simulated_time_s": s["simulated_time_s"], "air_consumed_kg": s["air_consumed_total_kg"],
              "valve_switches": int(sum(s["valve_switches"].values())),
              **_valve_columns(s["valves"]),
              # `pneumarm run --check`'s verdict (moves, holding joints, contacts, a finished run).
              "check_passed": bool(s["check"]["passed"]), "check_failures": len(s["check"]["failures"]),
              "placement_error_m": _placement_error(result.model, rec.qpos[rec.size - 1]) if rec.size else math.nan,
              "cycle_time_s": _cycle_time(s["moves"]),
              # The lowest shared-supply pressure of the run (NaN: every joint on a fixed supply).
              "supply_min_pressure_Pa": min((float(r["min_pressure_Pa"]) for r in s.get("supplies", {}).values()
                                             if r.get("min_pressure_Pa") is not None), default=math.nan)}
    rows = []
    for index, move in enumerate(s["moves"], start=1):
        for joint, report in move["joints"].items():
            row = {**common, "move": index, "joint": joint}
            # Contract: a joint's move report is a flat dict of scalars; take every one there is,
            # and the move's own scalars (step, label, times, ...); a name already taken gets "move_".
            for key, value in [*move.items(), *report.items()]:
                if isinstance(value, _SCALAR):
                    row[key if key not in common and key not in ("move", "joint") else f"move_{key}"] = value
            if "settled" not in report:
                row["settled"] = report.get("settle_after_move_s") is not None
            row["joint_air_consumed_kg"] = s["air_consumed_kg"].get(joint)
            row["joint_valve_switches"] = s["valve_switches"].get(joint)
            rows.append(row)
    return rows or [common]


def _valve_columns(valves: dict[str, dict[str, dict[str, Any]]]) -> dict[str, float]:
    """The highest peak switching rate [1/s] and the shortest life [h] (NaN: none switched) over the valves."""
    from pneumarm.experiment.summary import shortest_life

    peaks = [float(r["peak_switch_rate_per_s"]) for named in valves.values() for r in named.values()]
    first = shortest_life(valves)
    return {"peak_switch_rate_per_s": max(peaks, default=0.0), "valve_life_h": first[1] if first else math.nan}


def _step_rows(common: dict[str, Any], case: Case, result: Any, model: Any) -> list[dict[str, Any]]:
    from pneumarm.experiment.summary import valve_report

    rec = result.recording
    metrics = result.metrics.as_dict()
    x0 = 0.0 if case.target.start == "end" else 0.1
    air = rec.signal("air_mass", "extend")
    return [{**common, "simulated_time_s": float(rec.times[-1] - rec.times[0]) if rec.size > 1 else 0.0,
             "air_consumed_kg": float(air[-1] - air[0]) if rec.size else 0.0,
             "valve_switches": int(rec.switches.sum()), **_valve_columns(valve_report(rec, model)),
             "joint": "extend", "start": case.target.start,
             "step_m": case.target.size, "target": x0 + case.target.size, **metrics,
             "settled": not math.isnan(metrics["settle_s"])}]


def _keep_step(result: Any, out: Path, model: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    result.recording.save_npz(out / "timeseries.npz", model=model)
    result.recording.save_csv(out / "timeseries.csv")
    summary = {"format": "pneumarm-step", "start": result.start, "step_m": result.step,
               "step_time_s": result.step_time, "metrics": result.metrics.as_dict()}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def run_case(case: Case, runs: str | None = None) -> list[dict[str, Any]]:
    """Simulate ``case`` and return its table rows (a failure is a row with its status).

    Args:
        case: The case.
        runs: Folder under which to keep the case's run folder (``<runs>/<case key>/``), or None.

    Raises:
        KeyboardInterrupt: if the run was interrupted (an interrupted case is not a result).
    """
    from pneumarm import __version__

    started = time.perf_counter()
    common: dict[str, Any] = {"case_id": case.key, "case": case.number, "motion": case.target.label,
                              "model": case.target.model, "controller": case.controller,
                              **dict(case.parameters), "repeat": case.repeat}
    status, failure, rows, seed = "ok", None, None, case.seed
    result: Any
    try:
        p = prepare(case)
        s = p.settings
        seed = s.sensors.seed
        out = Path(runs) / case.key if runs is not None else None
        if case.target.kind == "step":
            from pneumarm.experiment.scenarios import run_step

            result = run_step(p.controller, case.target.start, case.target.size, model=p.model, joint=STEP_JOINT,
                              duration=STEP_DURATION + s.settle_time, control_period=s.control_period,
                              timestep=s.timestep, integrator=s.integrator, sensors=s.sensors, native=s.native)
            if out is not None:
                _keep_step(result, out, case.target.model)
        else:
            from pneumarm.experiment.run import run_motion

            # A folder already there is what an attempt cut short left (a finished case is never rerun).
            result = run_motion(case.target.runnable, out, controller=p.controller, model=p.model, settings=s,
                                progress=None, plots=out is not None, overwrite=True,
                                check_model=not case.target.retargeted, reuse=warm_state(p.model))
        if result.recording.interrupted:
            raise KeyboardInterrupt
        # A run whose health check failed returns its partial recording flagged "diverged"
        # (run_step does not raise): its metrics would describe half a run.
        if getattr(result.recording, "status", "ok") == "diverged":
            raise SimulationError(str(getattr(result.recording, "failure", None) or "the run diverged"))
        body = dict(common, seed=seed)
        rows = _step_rows(body, case, result, p.model) if case.target.kind == "step" else _motion_rows(body, result)
    except ParameterError as error:
        status, failure = "refused", str(error)
    except (SimulationError, ControllerError) as error:
        status, failure = "diverged", str(error)
    except PneumarmError as error:
        status, failure = "failed", f"{type(error).__name__}: {error}"
    except Exception as error:  # a bug (ours or a user's controller): recorded, and the study goes on
        status, failure = "error", f"{type(error).__name__}: {error}"
    wall = time.perf_counter() - started
    if rows is None:
        rows = [dict(common, seed=seed)]
    for row in rows:
        row.update(status=status, failure=failure, wall_time_s=wall, pneumarm_version=__version__)
    return rows
