"""Headless runs of scripted motions: simulate, then write time series, summary and plots.

``run_motion("pick_and_place", out="runs/demo")`` (or ``pneumarm run pick_and_place``) writes:

- ``timeseries.npz`` and ``timeseries.csv``: per control sample, ``time`` [s] and for every
  pneumatic joint ``<joint>.command``, ``.position``, ``.velocity``, ``.pressure``, ``.duty``,
  ``.valve`` and ``.air_mass`` (units: :data:`pneumarm.recording.UNITS`); the NPZ also holds
  ``qpos`` (full MuJoCo state per sample, for replays), ``model`` and ``joints``;
- ``summary.json``: per move and joint the target, the position reached, the error, the settling
  time after the move and the overshoot; per joint the air consumed [kg] and valve switches; the
  simulated and wall time and the real-time factor; the scripted faults with the position errors
  they caused (``faults``) and MuJoCo's warning messages (``mujoco_warnings``);
- ``positions.png``, ``pressures.png``, ``duties.png``, ``air.png`` (see :mod:`pneumarm.plots`).

An interrupted run (Ctrl-C) writes the same files for the part simulated, flagged
``"interrupted": true``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import signal
import sys
import threading
import time as wallclock
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pneumarm import _validate as v
from pneumarm.control import MODE_FORCE, MODE_VENT, Controller, Reference
from pneumarm.errors import ParameterError
from pneumarm.health import PRESSURE_TOLERANCE
from pneumarm.metrics import step_metrics
from pneumarm.models import PneumaticModel, available_models, load_model, models_root
from pneumarm.motion import Motion, MotionError, load_motion
from pneumarm.recording import UNITS, Recording
from pneumarm.sensors import SensorSettings
from pneumarm.simulator import Observer, Simulator
from pneumarm.trajectory import Trajectory

__all__ = ["MotionReference", "RunResult", "RunSettings", "available_motions", "find_motion", "run_motion",
           "write_results"]

SETTLE_BAND = {"slide": 0.5e-3, "hinge": math.radians(0.2)}
"""Accuracy bands of the arm's positioning spec: 0.5 mm (prismatic), 0.2 deg (revolute)."""
REST_BAND = {"slide": 0.05e-3, "hinge": math.radians(0.02)}
"""The load counts as at rest once it stays within this band of its final position."""


def available_motions() -> dict[str, Path]:
    """Shipped motions by name (``models/<model>/motions/<name>.toml``); names are unique."""
    return {p.stem: p for p in sorted(models_root().glob("*/motions/*.toml"))}


def find_motion(motion: str | Path) -> Path:
    """Resolve a motion given as a file path or a shipped motion's name.

    Raises:
        ParameterError: naming the available motions if there is no such motion.
    """
    path = Path(motion)
    if path.is_file():
        return path
    shipped = available_motions()
    if str(motion) in shipped:
        return shipped[str(motion)]
    raise ParameterError(f"motion = {str(motion)!r}: must be a motion file or one of {sorted(shipped)}")


@dataclass(frozen=True, kw_only=True)
class RunSettings:
    """Simulation settings of a run (the ``--set`` targets besides model parameters).

    Attributes:
        control_period: Controller period in [s].
        timestep: Physics step in [s] (None: the model's).
        integrator: MuJoCo integrator name (None: the model's).
        settle_time: Extra simulated time after the motion's last step in [s].
        sensors: A/D and noise settings.
        native: Compiled actuator callbacks.
        pressure_tolerance: Allowed chamber-pressure excursion beyond [p_atm, p_supply] before the
            health monitor stops the run, as a fraction of p_supply - p_atm [-].
    """

    control_period: float = 1e-3
    timestep: float | None = None
    integrator: str | None = None
    settle_time: float = 0.0
    sensors: SensorSettings = dataclasses.field(default_factory=SensorSettings)
    native: bool = True
    pressure_tolerance: float = PRESSURE_TOLERANCE

    def __post_init__(self) -> None:
        v.non_negative("RunSettings", "settle_time", self.settle_time)
        v.in_range("RunSettings", "pressure_tolerance", self.pressure_tolerance, 0.0, 1.0, low_open=True)


@dataclass
class RunResult:
    """A finished (or interrupted) run."""

    motion: Motion
    model: PneumaticModel
    trajectory: Trajectory
    recording: Recording
    summary: dict[str, Any]
    out: Path | None
    faults: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """The scripted faults as applied (``Simulator.fault_events``)."""
    warnings: list[str] = dataclasses.field(default_factory=list)
    """MuJoCo's warning messages during the run (``Simulator.warnings``)."""

    def _repr_html_(self) -> str:
        """The run's replay as an embedded self-contained 3-D scene (Jupyter shows it inline)."""
        from pneumarm.viewer import RecordedRun

        return RecordedRun.from_recording(self.recording, self.summary, self.out)._repr_html_()


def read_motion_model(path: Path) -> str:
    """The ``model`` named by a motion file (read before the full validation needs the model)."""
    try:
        with path.open("rb") as stream:
            model = tomllib.load(stream).get("model")
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise MotionError(f"{path}: {error}") from None
    if not isinstance(model, str):
        raise MotionError(f"{path}: model = {model!r}: must be one of {available_models()}")
    return model


class MotionReference:
    """Fills a :class:`Reference` from a trajectory (and the gripper's grip/release commands)."""

    def __init__(self, trajectory: Trajectory, joints: tuple[str, ...], gripper: str | None) -> None:
        if trajectory.joints != joints:
            raise ParameterError(f"trajectory joints {trajectory.joints} must equal {joints}")
        self.trajectory = trajectory
        self.gripper = joints.index(gripper) if gripper in joints else -1

    def __call__(self, t: float, ref: Reference) -> None:
        self.trajectory.sample_into(t, ref.position, ref.velocity, ref.acceleration)
        if self.gripper >= 0:
            mode, force = self.trajectory.gripper_command(t)
            ref.mode[self.gripper] = MODE_FORCE if mode == "grip" else MODE_VENT
            # The gripper joint is the finger opening: a grip force acts towards negative travel.
            ref.force[self.gripper] = -force


def _move_report(rec: Recording, trajectory: Trajectory, model: PneumaticModel) -> list[dict[str, Any]]:
    t = rec.times
    moves = []
    segments = trajectory.segments
    for number, seg in enumerate(segments):
        if seg.kind != "move":
            continue
        joints = {}
        for joint in seg.moved:
            if joint not in model.joints:
                continue
            # A joint's move is judged when its next move starts, or a grip or release changes its
            # load (or the motion ends): it holds the target meanwhile, whatever the others do.
            until = next((s.t_start for s in segments[number + 1:]
                          if joint in s.moved or s.kind in ("grip", "release")), trajectory.duration)
            window = (t >= seg.t_start - 1e-12) & (t <= until + 1e-12)
            if window.sum() < 2:
                continue
            kind = model.joint_kinds[model.joints.index(joint)]
            x = rec.signal("position", joint)[window]
            tail = min(0.3, 0.5 * (until - seg.t_end)) if until > seg.t_end else 0.05
            m = step_metrics(t[window], x, seg.t_start, seg.start[joint], seg.targets[joint],
                             window=max(tail, 0.01), settle_floor=SETTLE_BAND[kind],
                             settle_fraction=0.0, rest_band=REST_BAND[kind])
            reached = float(x[-1])
            joints[joint] = {
                "target": seg.targets[joint], "reached": reached, "error": seg.targets[joint] - reached,
                "unit": "m" if kind == "slide" else "rad",
                "settle_after_move_s": m.settle_s - seg.duration if not math.isnan(m.settle_s) else None,
                "rest_after_move_s": m.rest_s - seg.duration if not math.isnan(m.rest_s) else None,
                "overshoot_pct": m.overshoot_pct if not math.isnan(m.overshoot_pct) else None,
                "judged_at_s": float(t[window][-1]),
            }
        moves.append({"step": seg.number, "label": seg.label, "t_start_s": seg.t_start,
                      "t_end_s": seg.t_end, "joints": joints})
    return moves


def _summary(result: RunResult, wall: float) -> dict[str, Any]:
    rec, model = result.recording, result.model
    simulated = float(rec.times[-1] - rec.times[0] + _sample_period(rec)) if rec.size else 0.0
    air = {j: float(rec.signal("air_mass", j)[-1] - rec.signal("air_mass", j)[0]) if rec.size else 0.0
           for j in model.joints}
    return {
        "format": "pneumarm-run", "version": 1,
        "model": model.name, "motion": Path(result.motion.source).stem, "description": result.motion.description,
        "joints": list(model.joints), "units": UNITS,
        "interrupted": rec.interrupted,
        "simulated_time_s": simulated, "wall_time_s": wall,  # the simulation loop, not start-up
        "real_time_factor": simulated / wall if wall > 0 else None,
        "air_consumed_kg": air, "air_consumed_total_kg": sum(air.values()),
        "valve_switches": {j: int(n) for j, n in zip(model.joints, rec.switches)},
        "moves": _move_report(rec, result.trajectory, model),
        "faults": _fault_report(rec, result.faults, model),
        "mujoco_warnings": list(result.warnings),
    }


def _fault_report(rec: Recording, faults: list[dict[str, Any]], model: PneumaticModel) -> list[dict[str, Any]]:
    """Each applied fault with the position errors x_d - x it leads to.

    Per joint, from the fault until the next fault on the same joint (or the end): the largest
    |error| and the error at the end, in [m] or [rad].
    """
    t = rec.times
    report = []
    for i, event in enumerate(faults):
        start = float(event["t_s"])  # type: ignore[arg-type]
        end = next((float(later["t_s"]) for later in faults[i + 1:] if later["joint"] == event["joint"]),
                   float(t[-1]) if rec.size else start)
        window = (t >= start - 1e-12) & (t <= end + 1e-12)
        errors = {}
        for joint in model.joints:
            error = (rec.signal("command", joint) - rec.signal("position", joint))[window]
            error = error[np.isfinite(error)]  # no command while a joint is not position-controlled
            if error.size:
                errors[joint] = {"max_abs_error": float(np.max(np.abs(error))), "final_error": float(error[-1])}
        report.append({**event, "until_s": end, "position_errors": errors})
    return report


def _sample_period(rec: Recording) -> float:
    return float(rec.times[1] - rec.times[0]) if rec.size > 1 else 0.0


def _progress(simulated: float, total: float) -> None:
    width = 30
    done = int(width * simulated / total)
    sys.stderr.write(f"\r  [{'#' * done}{'.' * (width - done)}] {simulated:6.2f} / {total:.2f} s simulated")
    sys.stderr.flush()


def run_motion(motion: str | Path, out: str | Path | None = None, *, controller: Controller | None = None,
               model: PneumaticModel | None = None, settings: RunSettings | None = None,
               progress: Callable[[float, float], None] | None = _progress, observer: Observer | None = None,
               plots: bool = True) -> RunResult:
    """Simulate a scripted motion headless and (if ``out``) write its results.

    Args:
        motion: Motion file or shipped motion name.
        out: Output folder (created), or None to keep results in memory only.
        controller: Controller instance (default: the PWM cascade with the model's settings).
        model: A loaded model (default: the one the motion names).
        settings: Simulation settings.
        progress: Called with (simulated, total) [s] about once a second; None for silence.
        observer: Called with the simulator every ~1/30 s of simulated time (live views). If it
            has a ``set_trajectory`` method, that is called with the run's trajectory first (a
            live view then shows where each move is going).
        plots: Write PNG plots.
    """
    from controllers import PwmCascadeController

    path = find_motion(motion)
    settings = settings or RunSettings()
    model = model or load_model(read_motion_model(path))
    parsed = load_motion(path, model.joint_specs(), model.gripper, model_name=model.name)
    controller = controller or PwmCascadeController()
    with Simulator(model, controller, control_period=settings.control_period, timestep=settings.timestep,
                   integrator=settings.integrator, sensors=settings.sensors, native=settings.native,
                   pressure_tolerance=settings.pressure_tolerance) as sim:
        # One control period first, so that compiling (or loading) the loop's kernels is not
        # counted in the timed run; the reset below starts the real run from the keyframe.
        sim.run(settings.control_period)
        sim.reset()
        start = dict(zip(model.joints, (float(x) for x in sim.joint_positions())))
        trajectory = Trajectory(parsed, start)
        source = MotionReference(trajectory, model.joints, model.gripper)
        source(0.0, sim.reference)
        sim.reset(hold_preset=True, reference=dict(zip(model.joints, sim.reference.position)))
        sim.schedule_faults(trajectory.faults)
        duration = trajectory.duration + settings.settle_time
        started = wallclock.perf_counter()
        if observer is not None and callable(getattr(observer, "set_trajectory", None)):
            observer.set_trajectory(trajectory)  # type: ignore[attr-defined]
        recording = sim.run(duration, source, progress=progress, observer=observer)
        wall = wallclock.perf_counter() - started
    if progress is not None:
        sys.stderr.write("\n")
    result = RunResult(motion=parsed, model=model, trajectory=trajectory, recording=recording, summary={},
                       out=Path(out) if out is not None else None, faults=list(sim.fault_events),
                       warnings=list(sim.warnings))
    result.summary = _summary(result, wall)
    if out is not None:
        with _deferred_interrupts():  # a second Ctrl-C must not leave half-written files
            write_results(result, plots=plots)
    return result


@contextlib.contextmanager
def _deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT until the block is done (main thread only), then re-raise it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: received.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


def write_results(result: RunResult, plots: bool = True) -> None:
    """Write the time series, ``summary.json`` and the plots of ``result`` into ``result.out``."""
    assert result.out is not None
    out = result.out
    out.mkdir(parents=True, exist_ok=True)
    rec = result.recording
    rec.save_npz(out / "timeseries.npz", model=result.model.name, joints=np.array(result.model.joints))
    rec.save_csv(out / "timeseries.csv")
    (out / "summary.json").write_text(json.dumps(result.summary, indent=2, allow_nan=False) + "\n")
    if plots and rec.size:
        from pneumarm.plots import plot_run

        plot_run(rec, result.model.joint_kinds, out, title=f"{result.model.name}: {Path(result.motion.source).stem}",
                 moves=result.summary.get("moves"), parameters=result.model.parameters)


