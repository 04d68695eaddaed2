"""Command line: ``pneumarm {demo,run,list,reproduce,view,replay,sweep}``."""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pneumarm.errors import ControllerError, ParameterError, SimulationError
from pneumarm.experiment.assignments import controller_options, parse_assignments, parse_options
from pneumarm.model.joint_kind import display_unit
from pneumarm.simulation.memory import ARROW_POOL_VARIABLE

if TYPE_CHECKING:  # the commands import what they use when they run (a fast --help)
    from pneumarm.adapters.render import Camera
    from pneumarm.model.loader import PneumaticModel
    from pneumarm.simulation.recording import Recording
    from pneumarm.simulation.runfolder import RunFolder

__all__ = ["controller_options", "main", "parse_assignments"]  # the latter two re-exported for scripts

EXIT_CODES = """exit codes: 0 success, 1 --check failed, 2 bad input, 3 run diverged (or the controller
failed), 128 + signal number when interrupted: 130 Ctrl-C (SIGINT), 143 SIGTERM, 129 SIGHUP"""


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("pneumarm")
    except metadata.PackageNotFoundError:  # a source checkout that was never installed
        return "unknown (not installed)"


def _accuracy_table(summary: dict[str, Any]) -> str:
    rows = [f"{'step':>4} {'joint':<11} {'target':>10} {'reached':>10} {'error':>9} {'tol':>6} {'unit':<4} "
            f"{'settle':>8} {'oversh.':>8} {'pass':>4}"]
    for move in summary["moves"]:
        for joint, r in move["joints"].items():
            scale, unit = display_unit(r["unit"])
            settle = r["settle_s"]
            overshoot = "n/a" if r["overshoot_pct"] is None else f"{r['overshoot_pct']:.1f}%"
            rows.append(f"{move['step']:>4} {joint:<11} {r['target'] * scale:10.3f} {r['reached'] * scale:10.3f} "
                        f"{r['error'] * scale:9.3f} {r['tolerance'] * scale:6.3f} {unit:<4} "
                        f"{'never' if settle is None else f'{settle:.2f} s':>8} {overshoot:>8} "
                        f"{'ok' if r['passed'] else 'FAIL':>4}")
        knocked = [f"{j} {r['peak_deviation'] * display_unit(r['unit'])[0]:.3f} {display_unit(r['unit'])[1]}"
                   for j, r in move.get("disturbance", {}).items()
                   if r["peak_deviation"] > 0.1 * r["tolerance"]]
        if knocked:
            rows.append(f"{'':>4} holding joints knocked by this move (peak): {', '.join(knocked)}")
    for grip in summary.get("grips", []):
        rows.append(f"grip (step {grip['step']}): commanded {grip['commanded_N']:.1f} N, achieved "
                    f"{grip['achieved_N']:.1f} N, opening {grip['opening_m'] * 1e3:.2f} mm")
    for c in summary.get("contacts", []):
        rows.append(f"{'allowed' if c['allowed'] else 'UNEXPECTED'} contact: {c['body1']} ({c['geom1']}) with "
                    f"{c['body2']} ({c['geom2']}) {c['t_start_s']:.3f}-{c['t_end_s']:.3f} s, peak "
                    f"{c['peak_force_N']:.1f} N")
    for scaled in summary.get("time_scaled", []):
        rows.append(f"time-scaled: step {scaled['step']} {scaled['written_s']:.3g} s -> {scaled['scaled_s']:.3g} s "
                    f"({scaled['joint']} {scaled['limit']} limit)")
    rows.append("legend: error = target - reached, judged at the end of the move's settling window (before "
                "the next move or grip change); tol = tolerance; settle = time after the move's end until it "
                "stays within tol ('never': it ends outside); oversh. = overshoot beyond the target in % of "
                "the move ('n/a': move below 10x the noise floor)")
    return "\n".join(rows)


def _worst_errors(summary: dict[str, Any]) -> str:
    worst: dict[str, float] = {}
    units: dict[str, str] = {}
    for move in summary["moves"]:
        for joint, r in move["joints"].items():
            worst[joint] = max(worst.get(joint, 0.0), abs(r["error"]))
            units[joint] = r["unit"]
    parts = [f"{j} {e * display_unit(units[j])[0]:.3f} {display_unit(units[j])[1]}" for j, e in worst.items()]
    return "worst |error| per joint: " + ", ".join(parts)


def _assignments(args: argparse.Namespace, model: PneumaticModel, controller: str) -> list[str]:
    """The ``--params`` files' assignments, then ``--set``'s (which override them)."""
    from pneumarm.experiment.parameter_file import fragment_assignments

    return fragment_assignments(args.params or [], model, controller) + (args.set or [])


def _shortest_life(summary: dict[str, Any]) -> str:
    """" (shortest life: base_yaw.valve 69.4 h)", the valve that wears out first (empty: none switched)."""
    from pneumarm.experiment.summary import shortest_life

    first = shortest_life(summary.get("valves", {}))
    return f" (shortest life: {first[0]} {first[1]:.3g} h)" if first is not None else ""


def _run(args: argparse.Namespace, motion: str) -> int:
    from pneumarm.control.registry import default_controller, make_configured_controller
    from pneumarm.experiment.motion_model import read_motion_model
    from pneumarm.experiment.run import (
        RunSettings,
        find_motion,
        prepare_motion,
        run_motion,
        write_summary,
    )
    from pneumarm.model.loader import load_model
    from pneumarm.simulation.runfolder import RunFolder

    path = find_motion(motion)
    out = Path(args.out)
    RunFolder.check(out, overwrite=args.overwrite)  # at once: loading the model takes a while
    chosen = getattr(args, "model", None)  # --model: the motion on another model with its joints
    model = load_model(chosen if chosen is not None else read_motion_model(path))
    name = args.controller or default_controller(model)  # no --controller: the model's own
    model, run_changes, cascades, options = parse_assignments(_assignments(args, model, name), model, name)
    options.update(parse_options(getattr(args, "controller_option", None) or []))
    if name == "pwm_cascade":
        from pneumarm.experiment.run import cascade_options

        options = {**cascade_options(model), **options}
    controller = make_configured_controller(name, options, cascades, model.cascades)
    _check_circuits(controller, model)  # before the run folder is made
    if args.record_period is not None:
        run_changes["record_period"] = args.record_period
    settings = RunSettings(**run_changes)
    try:
        prepare_motion(path, model, settings, check_model=chosen is None)  # refused before the folder is made
    except ParameterError as error:
        if chosen is None:
            raise
        raise ParameterError(f"--model {chosen}: {error}") from None
    for option in ("still", "video"):
        name = getattr(args, option, None)
        if name is not None and Path(name).name != name:
            raise ParameterError(f"--{option} {name!r}: must be a file name (it is written into the --out folder)")
    if getattr(args, "still", None) or getattr(args, "video", None):
        _picture_options(args, model)  # bad picture options fail before the simulation runs
    with RunFolder.open(out, overwrite=args.overwrite) as folder:
        observer: Any = None  # the live viewer: an observer that is also told the trajectory
        viewer = None
        if getattr(args, "view", False):
            from pneumarm.adapters.viewer import open_live_viewer

            viewer = open_live_viewer(model.folder, speed=args.speed, open_browser=args.open_browser,
                                      motion=path.stem)
            print(f"meshcat viewer: {viewer.url}")
            observer = viewer  # an observer that is also told the trajectory (its ghost shows each move's target)
        # The header of the command's output (stdout), not a log message.
        print(f"running {path.stem} on {model.name} with {controller.name} -> {out}", flush=True)
        failure = None
        try:
            try:
                result = run_motion(path, folder, controller=controller, model=model, settings=settings,
                                    observer=observer, csv=args.csv,
                                    time_scale=True if getattr(args, "time_scale", False) else None,
                                    check_model=chosen is None)
            except SimulationError as error:
                if not hasattr(error, "result"):  # no partial results to show
                    raise
                result, failure = error.result, error
            if viewer is not None and getattr(args, "keep_open", False) and result.recording.status == "ok":
                print(f"motion done; the viewer stays at {viewer.url} until Ctrl-C")
                _wait_for_interrupt()
        finally:
            if viewer is not None:
                viewer.close()
        s = result.summary
        if getattr(args, "still", None) or getattr(args, "video", None):
            _pictures(args, model, result.recording, folder)
            write_summary(folder, s)
    print(_accuracy_table(s))
    print(_worst_errors(s))
    flag = {"ok": "", "interrupted": "  [INTERRUPTED: partial results]",
            "diverged": "  [DIVERGED: partial results]"}[s["status"]]
    print(f"air consumed {s['air_consumed_total_kg'] * 1e3:.2f} g, valve switches "
          f"{sum(s['valve_switches'].values())}{_shortest_life(s)}, simulated {s['simulated_time_s']:.2f} s in "
          f"{s['wall_time_s']:.2f} s ({s['real_time_factor'] or 0.0:.1f}x real time)" + flag)
    print(f"results in {out}/")
    if failure is not None:
        print(f"pneumarm: diverged: {failure}", file=sys.stderr)
        return 3
    if s["status"] == "interrupted":
        return 130
    if getattr(args, "check", False):
        check = s["check"]
        print("check: " + ("passed" if check["passed"] else "FAILED"))
        for item in check["failures"]:
            print(f"  {item}")
        return 0 if check["passed"] else 1
    return 0


def _check_circuits(controller: Any, model: PneumaticModel) -> None:
    """Refuse a controller that writes one duty per joint on a model whose circuits have more valves."""
    from pneumarm.control.protocol import commands_valves

    if commands_valves(controller):
        return
    other = {j: c for j, c in zip(model.joints, model.circuits) if c != "paper"}
    if other:
        name = getattr(controller, "name", type(controller).__name__)
        listed = ", ".join(f"{j} {c!r}" for j, c in other.items())
        default = f"; the model's own is {model.controller!r} (drop --controller)" if model.controller else ""
        raise ParameterError(f"controller {name!r} writes one duty per joint (the paper's circuit), but model "
                             f"{model.name!r} has other valve circuits ({listed}): use a controller that commands "
                             f"every valve (valve_commands = True, docs/controllers.md){default}")


def _pictures(args: argparse.Namespace, model: PneumaticModel, rec: Recording, folder: RunFolder) -> None:
    """The ``--still`` and ``--video`` of a run, with the ``--camera``/``--size`` options, written atomically."""
    from pneumarm.adapters.render import render_still, render_video

    (width, height), camera = _picture_options(args, model)
    if args.still and rec.size:
        folder.write_with(args.still, lambda p: render_still(model.model, rec.qpos[rec.size - 1], p, width, height,
                                                             camera))
    if args.video and rec.size:
        folder.write_with(args.video, lambda p: render_video(model.model, rec.times, rec.qpos[: rec.size], p,
                                                             width=width, height=height, camera=camera))


def _picture_options(args: argparse.Namespace, model: PneumaticModel) -> tuple[tuple[int, int], Camera]:
    """The (width, height) and camera of ``--still``/``--video``, checked before the run starts."""
    import mujoco

    from pneumarm.adapters.framing import CAMERA_PRESETS, resolve_view
    from pneumarm.adapters.render import parse_size

    size = parse_size(args.size)
    camera: str | None = args.camera
    overrides = {"azimuth": args.azimuth, "elevation": args.elevation, "distance": args.distance}
    if camera is not None and camera not in CAMERA_PRESETS:
        if mujoco.mj_name2id(model.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            names = [model.model.camera(i).name for i in range(model.model.ncam)]
            raise ParameterError(f"--camera {camera!r}: must be a preset {sorted(CAMERA_PRESETS)} or one of the "
                                 f"model's cameras {names}")
        if any(v is not None for v in overrides.values()):
            raise ParameterError(f"--camera {camera!r} is a camera of the model: --azimuth, --elevation and "
                                 "--distance apply to the presets only")
        return size, camera
    if camera is None and model.model.ncam > 0 and all(v is None for v in overrides.values()):
        return size, None  # the model's first camera
    return size, resolve_view(camera, **overrides)


def _wait_for_interrupt() -> None:
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass


def _list(args: argparse.Namespace) -> int:
    if args.parameters is not None:
        return _list_parameters(args)
    if args.json or args.set or args.controller or args.params:
        raise ParameterError("--json, --set, --params and --controller go with --parameters MODEL")
    from pneumarm.control.registry import available_controllers
    from pneumarm.experiment.run import available_motions
    from pneumarm.model.loader import available_models

    print("models:      " + ", ".join(available_models()))
    print("motions:")
    for name, path in available_motions().items():
        print(f"  {name:<20} ({path.parent.parent.name})")
    print("controllers: " + ", ".join(available_controllers()))
    from pneumarm.study.studyfile import shipped_studies

    print("studies:     " + ", ".join(shipped_studies()) + "  (pneumarm sweep NAME --out DIR)")
    return 0


def _list_parameters(args: argparse.Namespace) -> int:
    """``pneumarm list --parameters MODEL``: every --set key with unit, value, default and range."""
    import json

    from pneumarm.control.registry import default_controller
    from pneumarm.experiment.parameters import parameter_table, parameters
    from pneumarm.model.loader import load_model

    model = load_model(args.parameters)
    controller = args.controller or default_controller(model)
    model, run, cascades, options = parse_assignments(_assignments(args, model, controller), model, controller)
    found = parameters(model, controller, run=run, cascades=cascades, options=options)
    if args.json:
        print(json.dumps([p.as_dict() for p in found.values()], indent=1))
    else:
        print(parameter_table(found))
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    import logging

    from pneumarm.experiment.reproduce import reproduce

    reproduce(args.out, progress=logging.getLogger("pneumarm.experiment.reproduce").info)  # -q silences it
    return 0


def _replay(args: argparse.Namespace) -> int:
    from pneumarm.adapters.viewer import export_html, replay

    if args.html:
        export_html(args.run_dir, args.html)
        print(f"wrote {args.html}")
        return 0
    replay(args.run_dir, open_browser=args.open_browser, wait=True)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from pneumarm.errors import PneumarmError
    from pneumarm.study import Study, load_study, run_study
    from pneumarm.study.store import StudyFolder
    from pneumarm.study.studyfile import find_study

    StudyFolder(args.out).check()  # a file or an unwritable folder: refused at once, whatever the study
    study_file = find_study(args.targets[0]) if len(args.targets) == 1 else None
    if study_file is not None:
        given = [flag for flag, value in (("--grid", args.grid), ("--random", args.random), ("--samples", args.samples),
                                          ("--seed", args.seed), ("--controller", args.controller),
                                          ("--repeat", args.repeat), ("--set", args.set),
                                          ("--controller-option", args.controller_option)) if value is not None]
        if given:
            raise ParameterError(f"{args.targets[0]}: a study file says what to run; {given} cannot be added to it")
        study = load_study(study_file)
        if args.model is not None:
            study = _study_on_model(study, study_file, args.model)
        if args.params:  # the study on an identified actuator: the files' contents are in the case keys
            import dataclasses

            study = dataclasses.replace(study, params=(*study.params, *_cli_params(args.params)))
    else:
        grid: dict[str, list[str]] = {}
        for item in args.grid or []:
            key, sep, values = item.partition("=")
            if not sep or not values:
                raise ParameterError(f"--grid {item!r}: must be KEY=V1,V2,...")
            grid[key] = values.split(",")
        random: dict[str, tuple[float, float]] = {}
        for item in args.random or []:
            key, sep, bounds = item.partition("=")
            low, colon, high = bounds.partition(":")
            try:
                random[key] = (float(low), float(high))
            except ValueError:
                raise ParameterError(f"--random {item!r}: must be KEY=LOW:HIGH (numbers)") from None
            if not sep or not colon:
                raise ParameterError(f"--random {item!r}: must be KEY=LOW:HIGH")
        study = Study(targets=args.targets, controllers=args.controller.split(",") if args.controller else (),
                      grid=grid, random=random, samples=args.samples or 0, seed=args.seed or 0, repeat=args.repeat or 1,
                      set=args.set or [], params=_cli_params(args.params or []),
                      controller_options=parse_options(args.controller_option or []), model=_cli_model(args.model))
    try:
        quiet = io.StringIO() if args.verbosity < 0 else None  # -q: no progress lines (a line per case)
        run = run_study(study, args.out, workers=args.workers, backend=args.backend, address=args.address,
                        overwrite=args.overwrite, keep_runs=args.keep_runs, plots=not args.no_plots, stream=quiet)
    except KeyboardInterrupt:
        print(f"pneumarm sweep: interrupted; the finished cases are kept in {args.out}/ (rerun to finish)",
              file=sys.stderr)
        raise
    except ParameterError as error:
        raise ParameterError(f"{study_file.name}: {error}" if study_file else str(error)) from None
    except PneumarmError as error:  # not bad input (e.g. worker processes kept dying): the run failed
        print(f"pneumarm: run failed: {error}", file=sys.stderr)
        return 3
    print(f"{run.cases} cases: {run.ran} run now, {run.skipped} already finished, {run.failures} not ok; "
          f"{len(run.table)} rows in {Path(args.out) / 'results.parquet'}")
    return 0


def _cli_model(model: str | None) -> str | None:
    """``--model`` as the study takes it: a folder made absolute (the command's folder, not the study file's)."""
    return str(Path(model).resolve()) if model is not None and Path(model).is_dir() else model


def _cli_params(files: list[str]) -> tuple[str, ...]:
    """``--params`` as the study takes them: absolute (the command's folder, not the study file's)."""
    return tuple(str(Path(f).resolve()) for f in files)


def _study_on_model(study: Any, study_file: Path, model: str) -> Any:
    """The study file's study on ``--model``; refused if the file's ``model`` names another model."""
    import dataclasses

    from pneumarm.model.loader import model_folder
    from pneumarm.study.spec import study_model_folder
    from pneumarm.study.studyfile import declared_model

    declared = declared_model(study_file)
    if declared is not None and (model_folder(model).resolve()
                                 != study_model_folder(declared, study.base).resolve()):
        raise ParameterError(f"{study_file.name}: the study file says model = {declared!r}; --model {model} "
                             "names another: drop --model, or edit (or copy) the study file")
    return dataclasses.replace(study, model=_cli_model(model))


_AFTER = "verbosity_after_command"  # -q/-v given after the subcommand, merged into verbosity


class _Parser(argparse.ArgumentParser):
    """The top-level parser: -q/-v count wherever they stand, before or after the subcommand."""

    def parse_known_args(self, args: Any = None, namespace: Any = None) -> Any:
        parsed, rest = super().parse_known_args(args, namespace)
        if hasattr(parsed, "verbosity") and hasattr(parsed, _AFTER):  # the top level (subcommands lack verbosity)
            after = getattr(parsed, _AFTER)
            delattr(parsed, _AFTER)
            if parsed.verbosity not in (0, after):
                self.error("argument -q/--quiet and -v/--verbose: give one of them")
            parsed.verbosity = after
        return parsed, rest


def _loudness_options(parser: argparse.ArgumentParser, dest: str, default: Any) -> None:
    loudness = parser.add_mutually_exclusive_group()
    loudness.add_argument("-q", "--quiet", action="store_const", const=-1, dest=dest, default=default,
                          help="only warnings and errors on stderr (no progress)")
    loudness.add_argument("-v", "--verbose", action="store_const", const=1, dest=dest, default=default,
                          help="also debug messages on stderr")


def _log_model(args: argparse.Namespace) -> str:
    """``--model``, or the model a pneumarm run folder given as the log names."""
    if args.model is not None:
        return str(args.model)
    summary = Path(args.log) / "summary.json"
    if not summary.is_file():
        raise ParameterError(f"{args.log}: --model is required (only a pneumarm run folder names its model)")
    import json

    model = json.loads(summary.read_text(encoding="utf-8")).get("model")
    if not isinstance(model, str):
        raise ParameterError(f"{summary}: names no model; pass --model")
    return model


def _compare(args: argparse.Namespace) -> int:
    from pneumarm.control.registry import default_controller
    from pneumarm.experiment.comparison import compare_log
    from pneumarm.experiment.measured_log import parse_columns, read_log
    from pneumarm.model.loader import load_model

    name = _log_model(args)
    model = load_model(name)
    chosen = args.controller or default_controller(model)
    model, run_changes, cascades, options = parse_assignments(_assignments(args, model, chosen), model, chosen)
    controller = None
    if args.mode == "closed":
        from pneumarm.control.registry import make_configured_controller

        options.update(parse_options(args.controller_option or []))
        if chosen == "pwm_cascade":
            from pneumarm.experiment.run import cascade_options

            options = {**cascade_options(model), **options}
        controller = make_configured_controller(chosen, options, cascades, model.cascades)
    log = read_log(args.log, model, parse_columns(args.columns or []), max_gap=args.max_gap)
    replay_options = {k: run_changes[k] for k in ("control_period", "timestep", "integrator", "sensors")
                      if k in run_changes}
    result = compare_log(log, model, args.out, mode=args.mode, controller=controller, plots=not args.no_plots,
                         overwrite=args.overwrite, **replay_options)
    for joint, entry in result["joints"].items():
        unit = entry["unit"]
        scale, shown = display_unit(unit)
        x_rms, p_rms = entry[f"position_rms_{unit}"], entry["pressure_rms_pa"]
        print(f"{joint}: position RMS {'n/a' if x_rms is None else f'{x_rms * scale:.3f} {shown}'}, chamber-1 "
              f"pressure RMS {'n/a' if p_rms is None else f'{p_rms / 1e3:.2f} kPa'}, {len(entry['steps'])} step(s)")
    print(f"wrote {Path(args.out) / 'comparison.json'} and {len(result['files']) - 1} plot(s)")
    return 0


def _identify(args: argparse.Namespace) -> int:
    from pneumarm.control.registry import default_controller
    from pneumarm.experiment.measured_log import parse_columns, read_log
    from pneumarm.model.loader import load_model
    from pneumarm.study.identification import IDENTIFICATION_FILE, identify, parse_fit, write_identification

    name = _log_model(args)
    folder = Path(args.out)
    if folder.exists() and not folder.is_dir():
        raise ParameterError(f"output folder {str(folder)!r}: is a file")
    if (folder / IDENTIFICATION_FILE).exists() and not args.overwrite:
        raise ParameterError(f"output folder {str(folder)!r}: holds an earlier {IDENTIFICATION_FILE}; pass "
                             "--overwrite to replace it, or choose another folder")
    base = load_model(name)
    controller = args.controller or default_controller(base)
    fixed = _assignments(args, base, controller)
    model = parse_assignments(fixed, base, controller)[0]
    fit = parse_fit(args.fit, model, controller)
    log = read_log(args.log, model, parse_columns(args.columns or []), max_gap=args.max_gap)
    noise = {k: x for k, x in (("position", args.position_noise), ("pressure", args.pressure_noise)) if x is not None}
    stream = io.StringIO() if args.verbosity < 0 else None
    result = identify(log, name, fit, assignments=fixed, mode=args.mode, controller=controller,
                      controller_options=parse_options(args.controller_option or []), noise=noise,
                      starts=args.starts, seed=args.seed, workers=args.workers, stream=stream)
    files: list[str] = []
    if not args.no_plots:
        from pneumarm.adapters.comparison_plots import plot_identification

        folder.mkdir(parents=True, exist_ok=True)
        files = [p.name for p in plot_identification(log, result.replays["before"], result.replays["after"], model,
                                                     folder)]
    content = write_identification(result, model, folder, files=files)
    width = max(len(k) for k in content["parameters"])
    print(f"{'value':>{width + 14}}  {'95 % interval':^27}  nominal")
    for key, entry in content["parameters"].items():
        lo, hi = entry["ci95"]
        interval = "not determined" if lo is None else f"[{lo:.5g}, {hi:.5g}]"
        print(f"{key:<{width}} {entry['value']:13.6g}  {interval:^27}  {entry['initial']:.6g} {entry['unit']}")
    for label, figures in (("nominal", content["before"]), ("fitted", content["fit"])):
        x_rms, p_rms = figures["position_rms_m"], figures["pressure_rms_pa"]
        print(f"{label}: position RMS {'n/a' if x_rms is None else f'{x_rms * 1e3:.3f} mm'}, chamber-1 pressure RMS "
              f"{'n/a' if p_rms is None else f'{p_rms / 1e3:.2f} kPa'} ({result.replays['after'].mode} replay)")
    for warning in content["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"wrote {folder / IDENTIFICATION_FILE}, {folder / 'identified.toml'} (apply with --params) and "
          f"{len(files)} plot(s); {result.evaluations} replays")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pneumarm", description=__doc__, epilog=EXIT_CODES,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                        help="print the installed version and exit")
    _loudness_options(parser, "verbosity", 0)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=argparse.ArgumentParser)

    def run_options(p: argparse.ArgumentParser, out: str) -> None:
        p.add_argument("--out", default=out, help="output folder (default: %(default)s)")
        p.add_argument("--controller",
                       help="controller: a name (pneumarm list) or an import path package.module:Class (default: "
                            "the model's own, controller = ... in its pneumatics.toml, else pwm_cascade)")
        p.add_argument("--controller-option", action="append", metavar="NAME=VALUE",
                       help="keyword option of the controller's constructor, e.g. dead_band=1e-3")
        p.add_argument("--set", action="append", metavar="PARAM=VALUE",
                       help="override a parameter (SI units), e.g. extend.supply_pressure=4e5")
        p.add_argument("--params", action="append", metavar="FILE.toml",
                       help="apply a pneumatics.toml fragment (e.g. identified.toml) over the model's parameters "
                            "before --set; repeatable, in order (docs/parameters.md)")
        p.add_argument("--model", metavar="MODEL",
                       help="run the motion on this model (a shipped name or a model folder) instead of the one "
                            "it is written for; it needs the joints the motion uses")
        p.add_argument("--video", metavar="FILE.mp4", help="also render an MP4 into the output folder")
        p.add_argument("--still", metavar="FILE.png", help="also render a still of the final pose")
        p.add_argument("--camera", metavar="NAME", help="view of --still/--video: a preset (default, front, back, "
                       "side, top) or a camera of the model (default: the model's first camera, else 'default')")
        p.add_argument("--azimuth", type=float, metavar="DEG", help="camera azimuth [deg] (0 looks along +x)")
        p.add_argument("--elevation", type=float, metavar="DEG", help="camera elevation [deg] (negative: from above)")
        p.add_argument("--distance", type=float, metavar="M", help="camera distance [m] (default: fitted to the scene)")
        p.add_argument("--size", default="640x480", metavar="WxH",
                       help="image size of --still/--video in pixels (default: %(default)s)")
        p.add_argument("--check", action="store_true",
                       help="exit 1 unless every move ends within its tolerance, settles in its window and "
                            "no unexpected contact happens")
        p.add_argument("--time-scale", action="store_true",
                       help="stretch moves beyond the arm's capability to their shortest feasible duration "
                            "(default: refuse them)")
        p.add_argument("--overwrite", action="store_true",
                       help="replace an earlier run in the output folder (its files only)")
        p.add_argument("--csv", action="store_true", help="also write timeseries.csv (large for long runs)")
        p.add_argument("--record-period", type=float, metavar="SECONDS",
                       help="time between recorded samples, a multiple of the control period (default: every "
                            "control period)")

    demo = sub.add_parser("demo", help="run the default pick-and-place headless and print its accuracy")
    run_options(demo, "runs/demo")
    demo.set_defaults(func=lambda a: _run(a, "pick_and_place"))
    run = sub.add_parser("run", help="run a scripted motion headless")
    run.add_argument("motion", help="motion file or shipped motion name (pneumarm list)")
    run_options(run, "runs/latest")
    run.add_argument("--view", action="store_true", help="also show it live in meshcat")
    run.add_argument("--speed", type=float, default=1.0, help="live view speed factor")
    run.add_argument("--open-browser", action="store_true", help="open the viewer's page in the web browser")
    run.set_defaults(func=lambda a: _run(a, a.motion))
    view = sub.add_parser("view", help="simulate a motion and watch it live in meshcat")
    view.add_argument("motion", help="motion file or shipped motion name (pneumarm list)")
    run_options(view, "runs/view")
    view.add_argument("--speed", type=float, default=1.0, help="speed factor against the wall clock")
    view.add_argument("--open-browser", action="store_true", help="open the viewer's page in the web browser")
    view.add_argument("--close", dest="keep_open", action="store_false",
                      help="close the viewer when the motion ends (default: keep it until Ctrl-C)")
    view.set_defaults(func=lambda a: _run(argparse.Namespace(**{**vars(a), "view": True}), a.motion))
    listing = sub.add_parser("list", help="list models, motions and controllers, or a model's parameters")
    listing.add_argument("--parameters", metavar="MODEL",
                         help="print every --set key of MODEL with unit, current value, default and allowed range")
    listing.add_argument("--json", action="store_true", help="with --parameters: a JSON list, for scripts")
    listing.add_argument("--set", action="append", metavar="KEY=VALUE",
                         help="with --parameters: show the values after these overrides")
    listing.add_argument("--params", action="append", metavar="FILE.toml",
                         help="with --parameters: show the values after these parameter files (before --set)")
    listing.add_argument("--controller", help="with --parameters: the controller whose settings are listed "
                                              "(default: the model's own, else pwm_cascade)")
    listing.set_defaults(func=_list)
    rep = sub.add_parser("reproduce", help="reproduce the paper's Figs 4, 6, 7, 8 (single axis)")
    rep.add_argument("--out", default="runs/paper", help="output folder (default: %(default)s)")
    rep.set_defaults(func=_reproduce)
    sweep = sub.add_parser("sweep", help="run a study: sweeps and Monte Carlo over parameters and controllers")
    sweep.add_argument("targets", nargs="+", metavar="TARGET",
                       help="motion name or file, step protocol step:START:SIZE_M, or one study (file or shipped name)")
    sweep.add_argument("--grid", action="append", metavar="KEY=V1,V2,...", help="swept values (Cartesian product)")
    sweep.add_argument("--random", action="append", metavar="KEY=LO:HI", help="uniform draws (Latin hypercube)")
    sweep.add_argument("--samples", type=int, help="number of random draws")
    sweep.add_argument("--seed", type=int, help="seed of the draws and the sensor noise (default 0)")
    sweep.add_argument("--controller", metavar="NAME[,NAME...]",
                       help="controllers (default: each target's model's own, else pwm_cascade)")
    sweep.add_argument("--controller-option", action="append", metavar="NAME=VALUE",
                       help="keyword option of the controllers' constructor")
    sweep.add_argument("--repeat", type=int, help="runs per case with different sensor-noise seeds")
    sweep.add_argument("--set", action="append", metavar="KEY=VALUE", help="fixed for every case (as for run)")
    sweep.add_argument("--params", action="append", metavar="FILE.toml",
                       help="pneumatics.toml fragment applied to every case before --set (as for run); also "
                            "with a study file")
    sweep.add_argument("--model", metavar="MODEL",
                       help="run every target on this model (a shipped name or a model folder; step protocols "
                            "need its pneumatic joint 'extend'); with a study file, only if the file names no "
                            "other model")
    sweep.add_argument("--out", required=True, help="study folder (results.parquet, plots/)")
    sweep.add_argument("--workers", type=int, help="parallel cases (default: every core)")
    sweep.add_argument("--backend", default="local", choices=("local", "ray"),
                       help="where cases run: local processes or a Ray cluster (default: %(default)s)")
    sweep.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    sweep.add_argument("--overwrite", action="store_true", help="discard earlier results in --out")
    sweep.add_argument("--keep-runs", action="store_true", help="keep each case's run folder in --out/runs/")
    sweep.add_argument("--no-plots", action="store_true", help="write no plots")
    sweep.set_defaults(func=_sweep)
    replay_p = sub.add_parser("replay", help="replay a recorded run in meshcat")
    replay_p.add_argument("run_dir", help="folder of a recorded run (the --out of pneumarm run)")
    replay_p.add_argument("--html", help="write a self-contained HTML animation instead")
    replay_p.add_argument("--open-browser", action="store_true", help="open the viewer's page in the web browser")
    replay_p.set_defaults(func=_replay)
    compare = sub.add_parser("compare", help="replay a measured log (or a run folder) through a model and compare",
                             epilog="log format, column mapping and comparison.json: docs/measured-logs.md")
    compare.add_argument("log", help="CSV or Parquet log, or a pneumarm run folder")
    compare.add_argument("--model", help="model name or folder (default: the model a run folder names)")
    compare.add_argument("--set", action="append", metavar="PARAM=VALUE", help="override a parameter (as for run)")
    compare.add_argument("--params", action="append", metavar="FILE.toml",
                         help="pneumatics.toml fragment applied before --set (as for run)")
    compare.add_argument("--controller", help="controller of a closed-loop replay (default: the model's own, "
                                              "else pwm_cascade)")
    compare.add_argument("--controller-option", action="append", metavar="NAME=VALUE",
                         help="keyword option of the controller's constructor")
    compare.add_argument("--mode", default="open", choices=("open", "pressure", "closed"),
                         help="open: the logged duties drive the valves; pressure: as open, with the measured "
                              "position imposed; closed: the logged command drives the controller "
                              "(default: %(default)s)")
    compare.add_argument("--columns", action="append", metavar="NAME=COLUMN[:UNIT]",
                         help="map a column of another name or unit, e.g. time_s=t:ms, p1_pa=P1:bar_gauge")
    compare.add_argument("--max-gap", type=float, default=0.1, metavar="SECONDS",
                         help="longest stretch without a sample accepted (default: %(default)s)")
    compare.add_argument("--out", required=True, help="output folder (comparison.json, plots)")
    compare.add_argument("--no-plots", action="store_true", help="write no plots")
    compare.add_argument("--overwrite", action="store_true", help="replace an earlier comparison in --out")
    compare.set_defaults(func=_compare)
    ident = sub.add_parser("identify", help="fit a model's parameters to a measured log (grey-box least squares)",
                           epilog="method, output files and a walk-through: docs/calibration.md")
    ident.add_argument("log", help="CSV or Parquet log, or a pneumarm run folder")
    ident.add_argument("--model", help="model name or folder (default: the model a run folder names)")
    ident.add_argument("--fit", action="append", required=True, metavar="KEY[=LO:HI][,KEY...]",
                       help="keys to fit (any number-valued --set key), with optional bounds (default: nominal "
                            "/2 to x2); KEY+KEY shares one value, e.g. "
                            "extend.coulomb_friction+extend.stiction_friction")
    ident.add_argument("--set", action="append", metavar="PARAM=VALUE", help="fixed parameter (as for run)")
    ident.add_argument("--params", action="append", metavar="FILE.toml",
                       help="pneumatics.toml fragment applied before --set (as for run)")
    ident.add_argument("--mode", default="pressure,open", metavar="MODE[,MODE...]",
                       help="replay mode of the fit, or stages run in turn, each from the last one's result: "
                            "pressure (measured position imposed; residuals of p1), open, closed (residuals of "
                            "position and p1) (default: %(default)s)")
    ident.add_argument("--controller", help="controller of a closed-loop replay (default: the model's own, "
                                            "else pwm_cascade)")
    ident.add_argument("--controller-option", action="append", metavar="NAME=VALUE",
                       help="keyword option of the controller's constructor")
    ident.add_argument("--columns", action="append", metavar="NAME=COLUMN[:UNIT]",
                       help="map a column of another name or unit, e.g. time_s=t:ms, p1_pa=P1:bar_gauge")
    ident.add_argument("--max-gap", type=float, default=0.1, metavar="SECONDS",
                       help="longest stretch without a sample accepted (default: %(default)s)")
    ident.add_argument("--position-noise", type=float, metavar="M",
                       help="position noise level weighting its residuals [m or rad] (default: estimated from the log)")
    ident.add_argument("--pressure-noise", type=float, metavar="PA",
                       help="pressure noise level weighting its residuals [Pa] (default: estimated from the log)")
    ident.add_argument("--starts", type=int, default=6, help="start points screened (default: %(default)s)")
    ident.add_argument("--seed", type=int, default=0, help="seed of the start points (default: %(default)s)")
    ident.add_argument("--workers", type=int, help="parallel replays (default: every core)")
    ident.add_argument("--out", required=True, help="output folder (identification.json, identified.toml, plots)")
    ident.add_argument("--no-plots", action="store_true", help="write no plots")
    ident.add_argument("--overwrite", action="store_true", help="replace an earlier identification in --out")
    ident.set_defaults(func=_identify)
    for command in sub.choices.values():  # -q/-v after the subcommand too (no default: the top level's stays)
        _loudness_options(command, _AFTER, argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``pneumarm`` command."""
    # Arrow's system allocator unless the user chose one: see pneumarm.simulation.memory.
    os.environ.setdefault(ARROW_POOL_VARIABLE, "system")
    args = build_parser().parse_args(argv)
    from pneumarm.simulation.interrupts import EXIT_INTERRUPTED, exit_code, interrupt_on_signals
    from pneumarm.simulation.progress import configure_logging

    configure_logging(args.verbosity)
    # SIGTERM and SIGHUP (a scheduler, docker stop, a closed terminal) stop a command as Ctrl-C
    # does: the partial run is written, the folder's lock released; exit 128 + the signal.
    with interrupt_on_signals() as received:
        try:
            code = int(args.func(args))
        except ParameterError as error:
            print(f"pneumarm: error: {error}", file=sys.stderr)
            return 2
        except (SimulationError, ControllerError) as error:
            print(f"pneumarm: run failed: {error}", file=sys.stderr)
            return 3
        except KeyboardInterrupt:
            print("pneumarm: interrupted" + _by(received.signal_number), file=sys.stderr)
            code = EXIT_INTERRUPTED
        except BrokenPipeError:
            # The reader went away (`pneumarm list | head`): stop quietly, as cat does. Python
            # would otherwise report the pipe again when it flushes stdout at exit.
            _silence_stdout()
            return 141  # 128 + SIGPIPE, the shell's code for a closed pipe
    return exit_code(received) if code == EXIT_INTERRUPTED else code


def _silence_stdout() -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def _by(signal_number: int | None) -> str:
    import signal

    return "" if signal_number in (None, signal.SIGINT) else f" ({signal.Signals(signal_number).name})"


if __name__ == "__main__":
    sys.exit(main())
