"""Headless runs of scripted motions: simulate while streaming the time series, then summarise.

``run_motion("pick_and_place", out="runs/demo")`` (or ``pneumarm run pick_and_place``) writes
(format: ``docs/run-format.md``; read back with :func:`pneumarm.load_run`):

- ``timeseries.parquet``, streamed while the run goes: per sample, ``time`` [s], for every
  pneumatic joint ``<joint>.command``, ``.position``, ``.velocity``, ``.pressure``, ``.duty``,
  ``.valve`` and ``.air_mass`` (units: :data:`pneumarm.simulation.recording.UNITS`) and MuJoCo's full
  ``qpos[i]`` (for replays); ``timeseries.csv`` (the same without qpos) only if asked for;
- ``summary.json``: how the run ended (``status``, ``failure``); per move and joint the target,
  the position reached, the error, the settling time after the move and the overshoot; per joint
  the air consumed [kg] and valve switches; the simulated and wall time and the real-time factor;
  the scripted faults with the position errors they caused (``faults``) and MuJoCo's warning
  messages (``mujoco_warnings``) (:mod:`pneumarm.experiment.summary`; the moves and faults judged by
  :mod:`pneumarm.experiment.judging`);
- ``positions.png``, ``pressures.png``, ``duties.png``, ``air.png`` (see :mod:`pneumarm.adapters.plots`).

An interrupted run (Ctrl-C, or SIGTERM/SIGHUP under the command line) or one that diverged
writes the same files for the part simulated, with ``"status": "interrupted"`` or
``"diverged"`` (and the reason in ``"failure"``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time as wallclock
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pneumarm import _validate as v
from pneumarm.actuator.parameters import CascadeSettings
from pneumarm.control.protocol import Controller
from pneumarm.control.registry import (
    DEFAULT_CONTROLLER,
    controller_settings,
    default_controller,
    make_configured_controller,
    make_controller,
    resolve_controller,
    settings_class,
)
from pneumarm.errors import ParameterError, SimulationError
from pneumarm.experiment.judging import check_run
from pneumarm.experiment.motion_model import check_motion_model, read_motion_model
from pneumarm.experiment.result import RunResult
from pneumarm.experiment.summary import grip_report, run_summary
from pneumarm.model.loader import PneumaticModel, load_model, models_root
from pneumarm.motion.script import FaultStep, Motion, MotionError, check_motion, load_motion
from pneumarm.motion.trajectory import MotionReference, Trajectory
from pneumarm.simulation.contacts import ContactMonitor
from pneumarm.simulation.health import PRESSURE_TOLERANCE
from pneumarm.simulation.interrupts import held
from pneumarm.simulation.progress import ProgressReport
from pneumarm.simulation.recording import SIGNALS, column_names
from pneumarm.simulation.runfolder import SUMMARY, TIMESERIES, RunFolder
from pneumarm.simulation.sensors import SensorSettings
from pneumarm.simulation.simulator import INTEGRATORS, Observer, Simulator, control_periods

__all__ = ["MotionReference", "RunResult", "RunSettings", "available_motions", "cascade_options",
           "expected_output_bytes", "find_motion", "model_controller", "run_motion", "write_results"]


def available_motions() -> dict[str, Path]:
    """Shipped motions by name (``models/<model>/motions/<name>.toml``).

    Raises:
        ParameterError: if two models ship a motion of the same name (a name must say which).
    """
    motions: dict[str, Path] = {}
    for path in sorted(models_root().glob("*/motions/*.toml")):
        if path.stem in motions:
            raise ParameterError(f"motion {path.stem!r} is shipped twice: {motions[path.stem]} and {path}; "
                                 "motion names must be unique across models")
        motions[path.stem] = path
    return motions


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
        record_period: Time between recorded samples in [s], an integer multiple of the control
            period (None: every control period).
    """

    control_period: float = dataclasses.field(default=1e-3, metadata=v.spec(
        "s", "controller period", low=0.0, low_open=True))
    timestep: float | None = dataclasses.field(default=None, metadata=v.spec(
        "s", "physics step (None: the model's)", low=0.0, low_open=True))
    integrator: str | None = dataclasses.field(default=None, metadata=v.spec(
        "-", "MuJoCo integrator (None: the model's)", choices=tuple(INTEGRATORS)))
    settle_time: float = dataclasses.field(default=0.0, metadata=v.spec(
        "s", "extra simulated time after the motion's last step", low=0.0))
    sensors: SensorSettings = dataclasses.field(default_factory=SensorSettings)
    native: bool = dataclasses.field(default=True, metadata=v.spec(
        "-", "compiled actuator callbacks", settable=False))
    pressure_tolerance: float = dataclasses.field(default=PRESSURE_TOLERANCE, metadata=v.spec(
        "-", "chamber-pressure excursion beyond [p_atm, p_supply] that stops the run, per p_supply - p_atm",
        low=0.0, high=1.0, low_open=True))
    record_period: float | None = dataclasses.field(default=None, metadata=v.spec(
        "s", "time between recorded samples, a multiple of control_period (None: every period)",
        low=0.0, low_open=True))

    def __post_init__(self) -> None:
        v.check_declared(self, "RunSettings")
        if self.record_period is not None:
            v.integer_multiple("RunSettings", "record_period", self.record_period, "control_period",
                               self.control_period)




def cascade_options(model: PneumaticModel) -> dict[str, Any]:
    """The PWM cascade options a model ships (``[cascade_options]`` in its pneumatics.toml).

    Raises:
        ParameterError: if the table is not a table of booleans or joint-name lists.
    """
    options = model.extra.get("cascade_options", {})
    if not isinstance(options, dict) or not all(
            isinstance(value, bool) or (isinstance(value, list) and all(isinstance(x, str) for x in value))
            for value in options.values()):
        raise ParameterError(f"{model.folder / 'pneumatics.toml'}: cascade_options = {options!r}: must be a "
                             "table of options of PwmCascadeController (true/false or lists of joint names)")
    return dict(options)


def model_controller(model: PneumaticModel, name: str | None = None) -> Controller:
    """The controller ``name`` (None: the model's default) as a run on ``model`` builds it.

    With the model's per-joint settings of that controller and, for the PWM cascade, the
    options the model ships beyond the paper (``[cascade_options]``, :func:`cascade_options`).

    Raises:
        ParameterError: for an unknown controller or a bad settings table.
    """
    name = name or default_controller(model)
    if name == DEFAULT_CONTROLLER:
        return make_controller(name, **cascade_options(model))
    cls = resolve_controller(name)  # its settings as parse_assignments finds them with no --set
    declared = settings_class(cls) or CascadeSettings
    settings = dict(model.cascades) if declared is CascadeSettings else controller_settings(cls, model)
    return make_configured_controller(name, {}, settings, model.cascades)


def _capable(model: PneumaticModel, motion: Motion, start: dict[str, float], scale: bool
             ) -> tuple[Motion, list[dict[str, Any]]]:
    """Refuse a motion with a move beyond the arm's capability, or stretch it (``scale``)."""
    from pneumarm.motion.capability import assess_motion, time_scaled

    capabilities = assess_motion(model, motion, start)
    infeasible = [c for c in capabilities if not c.feasible]
    if not infeasible:
        return motion, []
    if not scale:
        raise ParameterError(infeasible[0].message(motion.source) + " (stretch it with --time-scale or "
                             "time_scaling = true)")
    scaled = time_scaled(motion, capabilities)
    return scaled, [{"step": c.step, "label": c.label, "joint": c.joint, "limit": c.limit[c.joint],
                     "written_s": c.duration, "scaled_s": c.shortest_duration} for c in infeasible]


_LOG = logging.getLogger("pneumarm.experiment.run")
_WARNED: set[str] = set()
"""The pre-flight warnings this process has logged (a study's worker logs each once)."""
_progress = ProgressReport(_LOG)  # a bar on a terminal, else a log line every 10 %


def run_motion(motion: str | Path | Motion, out: str | Path | RunFolder | None = None, *,
               controller: Controller | None = None, model: PneumaticModel | None = None,
               settings: RunSettings | None = None,
               progress: Callable[[float, float], None] | None = _progress, observer: Observer | None = None,
               plots: bool = True, csv: bool = False, overwrite: bool = False, time_scale: bool | None = None,
               check_capability: bool = True, check_model: bool = True,
               reuse: dict[str, Any] | None = None) -> RunResult:
    """Simulate a scripted motion headless and (if ``out``) write its results.

    With ``out``, the folder is prepared before the simulation starts (see
    :class:`~pneumarm.simulation.runfolder.RunFolder`) and the time series streams into it as the run
    goes, so memory stays flat; without, the samples are kept in memory.

    Args:
        motion: Motion file, shipped motion name, or a :class:`~pneumarm.motion.script.Motion` built in
            Python (validated against the model like a file).
        out: Output folder (created; or a :class:`RunFolder` the caller has opened), or None
            to keep results in memory only.
        controller: Controller instance (default: the model's own, :func:`model_controller`; the
            PWM cascade with the model's settings unless its pneumatics.toml names another).
        model: A loaded model (default: the one the motion names).
        settings: Simulation settings.
        progress: Called with (simulated, total) [s] about once a second; None for silence
            (also of the messages about the files written).
        observer: Called with the simulator every ~1/30 s of simulated time (live views). If it
            has a ``set_trajectory`` method, that is called with the run's trajectory first (a
            live view then shows where each move is going).
        plots: Write PNG plots.
        csv: Also write ``timeseries.csv``.
        overwrite: Replace an earlier run in ``out`` (otherwise such a folder is refused).
        time_scale: Stretch moves the arm cannot make in time to their shortest feasible
            duration (None: the motion's ``time_scaling``); otherwise such a motion is refused.
        check_capability: False runs the motion as written, however far beyond the arm's
            capability (to study saturation).
        check_model: False runs the motion on ``model`` although it is written for another
            model (one with the same joints: its joints, limits and gripper are checked as
            always); True refuses a model other than the one the motion runs on
            (:mod:`pneumarm.experiment.motion_model`).
        reuse: A dict the caller keeps between runs on models with equal parameters, masses
            and scene (a study worker keeps one per such model): the loaded motion and its
            capability check are stored in it and taken from it by the next run that has the
            same motion, settings and start, which then neither reads the file nor repeats the
            check (about 0.1 s of the arm's pick_and_place). None: both afresh.

    Returns:
        The run; ``recording.status`` is "ok" or "interrupted" (Ctrl-C).

    Raises:
        ParameterError: for bad input, a move beyond the arm's capability
            (:mod:`pneumarm.motion.capability`, naming the step, the joint and the shortest feasible
            duration, unless time-scaled), or an output folder that cannot be used; before any
            simulation.
        SimulationError: if the run became physically invalid; the partial results are
            written first (``"status": "diverged"``) and the error carries the
            :class:`RunResult` as ``result``.
    """
    settings = settings or RunSettings()
    if isinstance(motion, Motion):
        model = model or load_model(motion.model)
        parsed = check_motion(motion, model.joint_specs(), model.gripper,
                              model_name=model.name if check_model else None)
        parsed = prepare_motion(parsed, model, settings)
    else:
        path = find_motion(motion)
        model = model or load_model(read_motion_model(path))
        state = path.stat()  # an edited file is read again
        loaded = (str(path.resolve()), state.st_mtime_ns, state.st_size, settings.control_period,
                  settings.settle_time, check_model)
        if reuse is not None and reuse.get("motion_key") == loaded:
            parsed = reuse["motion"]
        else:
            parsed = prepare_motion(path, model, settings, check_model=check_model)
            if reuse is not None:
                reuse.update(motion_key=loaded, motion=parsed)
    controller = controller or model_controller(model)
    folder = out if isinstance(out, RunFolder) else None
    if out is not None and folder is None:
        folder = RunFolder.open(Path(out), overwrite=overwrite)  # type: ignore[arg-type]
    try:
        with Simulator(model, controller, control_period=settings.control_period, timestep=settings.timestep,
                       integrator=settings.integrator, sensors=settings.sensors, native=settings.native,
                       pressure_tolerance=settings.pressure_tolerance) as sim:
            for note in sim.warnings:  # the constraints a large step softens (before any step)
                # Once per process: a study's cases share their model, and each summary keeps its own.
                _LOG.log(logging.DEBUG if note in _WARNED else logging.WARNING, "warning: %s", note)
                _WARNED.add(note)
            # One control period first, so that compiling (or loading) the loop's kernels is not
            # counted in the timed run; the reset below starts the real run from the keyframe.
            sim.run(settings.control_period)
            sim.reset()
            start = dict(zip(model.joints, (float(x) for x in sim.joint_positions())))
            scaled: list[dict[str, Any]] = []
            if check_capability:
                scale = parsed.time_scaling if time_scale is None else time_scale
                assessed = (parsed, start, scale)
                if reuse is not None and reuse.get("capability_key") == assessed:
                    parsed, kept = reuse["capability"]
                    scaled = [dict(item) for item in kept]
                else:
                    parsed, scaled = _capable(model, parsed, start, scale)
                    if reuse is not None:
                        reuse.update(capability_key=assessed, capability=(parsed, [dict(item) for item in scaled]))
            ticks = control_periods(parsed.duration + settings.settle_time, settings.control_period)
            if folder is not None and progress is not None:
                _announce_output(folder, ticks, settings, model, csv)
            trajectory = Trajectory(parsed, start)
            reference = MotionReference(trajectory, model.joints, model.gripper)
            contacts = ContactMonitor(model.model, [j for j in model.joints if j != model.gripper], model.gripper,
                                      parsed.allow_contacts)

            reference(0.0, sim.reference)
            contacts.sample(sim.data)
            sim.reset(hold_preset=True, reference=dict(zip(model.joints, sim.reference.position)))
            sim.schedule_faults(trajectory.faults)
            duration = trajectory.duration + settings.settle_time
            record_to = folder.temporary(TIMESERIES) if folder is not None else None
            if observer is not None and callable(getattr(observer, "set_trajectory", None)):
                observer.set_trajectory(trajectory)  # type: ignore[attr-defined]
            started = wallclock.perf_counter()
            try:
                # The reference and the contact monitor as objects, not a closure: the run then
                # goes through the compiled closed loop (docs/native-loop.md).
                recording = sim.run(duration, reference, contacts=contacts, progress=progress, observer=observer,
                                    record_period=settings.record_period, record_to=record_to)
            except OSError as error:
                raise ParameterError(f"{record_to}: cannot be written: {error.strerror or error}") from None
            wall = wallclock.perf_counter() - started
            ended = float(sim.data.time)
        if isinstance(progress, ProgressReport):
            progress.finish(ended, duration)
        result = RunResult(motion=parsed, model=model, trajectory=trajectory, recording=recording, summary={},
                           out=folder.path if folder is not None else None, faults=list(sim.fault_events),
                           warnings=list(sim.warnings),
                           supply_air={name: {"delivered_kg": delivered, "drawn_kg": sim.air_drawn()[name]}
                                       for name, delivered in sim.air_delivered().items()})

        def summarise() -> None:
            result.summary = run_summary(result, wall)
            result.summary["time_scaled"] = scaled
            result.summary["grips"] = grip_report(recording.windowed(), trajectory, model)  # type: ignore[arg-type]
            result.summary["contacts"] = contacts.events
            result.summary["check"] = check_run(result.summary)
            # The controller that ran: a model's own when none was named (default_controller).
            result.summary["controller"] = getattr(controller, "name", None) or (
                f"{type(controller).__module__}:{type(controller).__qualname__}")

        if folder is not None:
            with held():  # a second Ctrl-C (SIGTERM) must not leave half-written files
                recording.moved_to(folder.commit(TIMESERIES))
                summarise()
                recording.clear_cache()
                write_results(result, plots=plots, csv=csv, folder=folder,
                              say=_say if progress is not None else None)
        else:
            summarise()
    finally:
        if folder is not None and not isinstance(out, RunFolder):
            folder.close()
    if recording.status == "diverged":
        where = f"; partial results in {folder.path}" if folder is not None else ""
        diverged = SimulationError(f"{recording.failure}{where}")
        diverged.result = result  # type: ignore[attr-defined]
        raise diverged
    return result


def prepare_motion(path: Path | Motion, model: PneumaticModel, settings: RunSettings, *,
                   check_model: bool = True) -> Motion:
    """Load and validate a motion file (or check a validated Motion) for a run of ``model``.

    Beyond the file's own validation: every step lasts at least one control period (a shorter
    one would never be seen by the controller) and the run's length is within
    :data:`pneumarm.simulation.simulator.MAX_CONTROL_PERIODS`. With ``check_model`` a file must
    run on ``model`` (:func:`~pneumarm.experiment.motion_model.check_motion_model`); without, it
    may be written for another model with the same joints.

    Raises:
        MotionError: naming the file, the step and the minimum, for a step that is too short;
            naming the joint for a joint ``model`` lacks.
        ParameterError: for a run too long to simulate, naming the maximum.
    """
    if not isinstance(path, Motion) and check_model:
        check_motion_model(path, model)
    motion = path if isinstance(path, Motion) else load_motion(path, model.joint_specs(), model.gripper)
    _check_step_durations(motion, settings.control_period)
    control_periods(motion.duration + settings.settle_time, settings.control_period)
    return motion


def _check_step_durations(motion: Motion, control_period: float) -> None:
    """Refuse a step shorter than the control period: the controller would never see it."""
    for number, step in enumerate(motion.steps, start=1):
        if isinstance(step, FaultStep) and step.duration == 0.0:
            continue  # a fault without a duration takes effect at once (docs/motion-format.md)
        if step.duration < control_period * (1.0 - 1e-9):
            kind = type(step).__name__.removesuffix("Step").lower()
            raise MotionError(f"{motion.source}: step {number} ({kind}): duration = {step.duration:g} s: must be "
                              f">= the control period ({control_period:g} s)")


PARQUET_BYTES_PER_VALUE = 4.0
"""Stored size of one recorded value in ``timeseries.parquet``: 3.8 bytes measured on the arm's
pick_and_place (187 bytes per sample of 49 values); long holds compress better."""
CSV_BYTES_PER_VALUE = 16.0
"""Size of one value in ``timeseries.csv`` (shortest round-trip decimals and a separator):
15.6 bytes measured on the arm's pick_and_place."""


def expected_output_bytes(samples: int, joints: int, nq: int, csv: bool = False) -> dict[str, int]:
    """About how many bytes the time series files of a run of ``samples`` samples take, by file."""
    signal_values = 1 + len(SIGNALS) * joints
    sizes = {TIMESERIES: int(samples * (signal_values + nq) * PARQUET_BYTES_PER_VALUE)}
    if csv:
        sizes["timeseries.csv"] = int(samples * signal_values * CSV_BYTES_PER_VALUE)
    return sizes


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError


def _announce_output(folder: RunFolder, ticks: int, settings: RunSettings, model: PneumaticModel,
                     csv: bool) -> None:
    every = 1 if settings.record_period is None else round(settings.record_period / settings.control_period)
    samples = -(-ticks // every)
    sizes = expected_output_bytes(samples, len(model.joints), model.model.nq, csv)
    parts = ", ".join(f"{name} ~{_size(n)}" for name, n in sizes.items())
    _say(f"expected output: {samples:,} samples, {parts}")
    free = shutil.disk_usage(folder.path).free
    if sum(sizes.values()) > free:
        _say(f"warning: only {_size(free)} free in {folder.path}; the run may fail when the disk is full "
             "(--record-period thins the samples out)")


def _say(message: str) -> None:
    _LOG.info("  %s", message)


def write_results(result: RunResult, plots: bool = True, *, csv: bool = False, folder: RunFolder | None = None,
                  overwrite: bool = False, say: Callable[[str], None] | None = None) -> None:
    """Write the time series (if not already there), plots, CSV and ``summary.json`` of ``result``.

    ``summary.json`` is written last and lists every file of the run. Each file is written
    under a temporary name and renamed into place.

    Args:
        result: The run; its files go to ``folder``, or ``result.out`` if no folder is given.
        plots: Write the PNG plots.
        csv: Write ``timeseries.csv``.
        folder: The open output folder (default: open ``result.out``, refusing an earlier run
            unless ``overwrite``).
        overwrite: See :meth:`RunFolder.open`.
        say: Called with a line of text as each file is written (progress).
    """
    if folder is None:
        if result.out is None:
            raise ParameterError("write_results: result.out is None: give an output folder")
        with RunFolder.open(result.out, overwrite=overwrite) as opened:
            write_results(result, plots, csv=csv, folder=opened, say=say)
        return
    rec, model = result.recording, result.model
    final = folder.path / TIMESERIES
    if rec.path is None or rec.path.resolve() != final.resolve():
        if say:
            say(f"writing {TIMESERIES} ({rec.size:,} samples)")
        folder.write_with(TIMESERIES, lambda path: rec.write(path, model=model.name,
                                                             record_period_s=rec.record_period))
    elif TIMESERIES not in folder.written:
        folder.written.append(TIMESERIES)
    if csv:
        folder.write_with("timeseries.csv", lambda path: _write_csv(final, path, rec.joints, say, rec.circuits))
    if plots and rec.size:
        from pneumarm.adapters.plots import plot_run

        if say:
            say("writing plots")
        scratch = folder.temporary("plots")
        scratch.mkdir(exist_ok=True)
        try:
            title = f"{model.name}: {Path(result.motion.source).stem}"
            for png in plot_run(rec, model.joint_kinds, scratch, title=title, moves=result.summary.get("moves"),
                                parameters=model.parameters):
                png.replace(folder.temporary(png.name))
                folder.commit(png.name)
        except OSError as error:
            raise ParameterError(f"{folder.path}: cannot write the plots: {error.strerror or error}") from None
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    write_summary(folder, result.summary)
    if say:
        say(f"wrote {', '.join(folder.written)}")


def write_summary(folder: RunFolder, summary: dict[str, Any]) -> None:
    """Write ``summary.json`` into ``folder``, listing the files written so far (itself included)."""
    if SUMMARY not in folder.written:
        folder.written.append(SUMMARY)
    summary["files"] = list(folder.written)
    folder.write_text(SUMMARY, json.dumps(summary, indent=2, allow_nan=False) + "\n")


def _write_csv(series: Path, path: Path, joints: tuple[str, ...], say: Callable[[str], None] | None,
               circuits: dict[str, str] | None = None) -> None:
    """Copy the signal (and circuit) columns of the time series file ``series`` to CSV, a row group at a time."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    names = column_names(joints, 0, circuits)
    source = pq.ParquetFile(series)
    total, done, shown = source.metadata.num_rows, 0, -1
    schema = pa.schema([source.schema_arrow.field(name) for name in names])
    with pacsv.CSVWriter(path, schema, write_options=pacsv.WriteOptions(quoting_header="none")) as writer:
        for batch in source.iter_batches(columns=names):
            writer.write_batch(batch)
            done += batch.num_rows
            percent = 100 * done // max(total, 1)
            if say and percent // 10 != shown:
                shown = percent // 10
                say(f"writing timeseries.csv: {percent}% of {total:,} rows")
